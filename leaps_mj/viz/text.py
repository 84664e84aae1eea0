"""Text and JSON views of recorded episodes and evaluations, for people and for machines."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from leaps_mj.dsl.printer import to_text
from leaps_mj.sim.rollout import SCHEMA_VERSION, Trajectory


def _pose(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:.3f}" for v in p) + ")"


def episode_lines(traj: Trajectory, n: int | None = None) -> list[str]:
    """Start, goal, final pose, return, outcome and steps of one episode."""
    head = f"episode {n}: " if n is not None else ""
    goal = ", ".join(f"{v:g}" for v in traj.goal)
    return [
        f"{head}start {_pose(traj.start)}  goal ({goal})",
        f"  final {_pose(traj.final)}  return {traj.episode_return:.3f}  {traj.outcome}"
        f"  steps {traj.steps} ({traj.steps_in_control} in control flow)  end {traj.end}",
    ]


def explain_lines(traj: Trajectory) -> list[str]:
    """One line per step: statement, source line, the conditions that led there, reward parts."""
    if traj.trace is None:
        raise ValueError("the trajectory was recorded without explanation (explain=False)")
    out = []
    for i, rec in enumerate(traj.trace):
        a = rec.action
        text = f"step {i + 1:>2}  line {a.line:>2}  {a.kind.name} {a.param:.3f}"
        if rec.because:
            text += "  because " + "; ".join(c.explain() for c in rec.because)
        parts = [
            f"{k.removeprefix('reward/')} {v[i]:+.2f}"
            for k, v in traj.reward_parts.items()
            if abs(v[i]) >= 0.005
        ]
        text += f"  | reward {traj.rewards[i]:+.2f}" + (f" ({', '.join(parts)})" if parts else "")
        out.append(text)
    return out


def summary(trajs: Sequence[Trajectory]) -> dict[str, float]:
    rets = np.array([t.episode_return for t in trajs], float)
    return {
        "episodes": len(trajs),
        "success_rate": float(np.mean([t.success for t in trajs])) if trajs else 0.0,
        "mean_return": float(rets.mean()) if trajs else 0.0,
        "std_return": float(rets.std()) if trajs else 0.0,
    }


def summary_line(trajs: Sequence[Trajectory]) -> str:
    s = summary(trajs)
    return (
        f"{s['episodes']} episodes: success {100 * s['success_rate']:.1f}%  "
        f"return {s['mean_return']:.3f} +- {s['std_return']:.3f}"
    )


def run_document(trajs: Sequence[Trajectory], mode: str, program: str) -> dict:
    """The ``leaps-mj run --json`` document."""
    return {
        "schema_version": SCHEMA_VERSION,
        "mode": mode,
        "program": program,
        "episodes": [t.to_json() for t in trajs],
        "summary": summary(trajs),
    }


def eval_lines(report) -> list[str]:
    """A table of an EvalReport: per corner and overall, success on clear and blocked starts."""
    head = ("goal", "n", "success", "clear", "blocked", "return", "of bound", "path/shortest")
    widths = (10, 4, 7, 7, 7, 15, 8, 13)
    rows = ["  ".join(f"{h:>{w}}" for h, w in zip(head, widths, strict=True))]

    def pct(v: float | None) -> str:
        return f"{100 * v:.1f}%" if v is not None else "-"

    def row(name: str, s) -> str:
        ratio = f"{s.path_ratio:.3f}" if s.path_ratio is not None else "-"
        return (
            f"{name:>10}  {s.episodes:>4}  {pct(s.success_rate):>7}  {pct(s.clear_success):>7}  "
            f"{pct(s.blocked_success):>7}  {s.mean_return:>7.2f} +- {s.std_return:<5.2f}  "
            f"{s.mean_return_fraction:>8.3f}  {ratio:>13}"
        )

    if not report.free_goals:  # free goals: one goal per episode
        for goal, s in sorted(report.per_corner().items()):
            rows.append(row(f"({goal[0]:g}, {goal[1]:g})", s))
    rows.append(row("overall", report.overall()))
    return rows


def demo_table(rows: Sequence, heldout_per_corner: int) -> list[str]:
    """The demo's table: one row per search (``DemoRow``), held-out figures on unseen starts."""
    head = (
        f"{'search':<14} {'stmts':>5} {'tokens':>6} {'success':>8} {'clear':>7} {'blocked':>8} "
        f"{'return':>7} {'episodes':>9} {'time':>6}"
    )
    lines = [f"held-out: {heldout_per_corner} unseen starts per searched corner", head]

    def pct(v: float | None, width: int) -> str:  # None: no start of that kind
        return f"{'-':>{width}} " if v is None else f"{100 * v:>{width}.1f}%"

    for r in rows:
        lines.append(
            f"{r.name:<14} {r.statements:>5} {r.tokens:>6} {pct(r.success, 7)} "
            f"{pct(r.clear_success, 6)} {pct(r.blocked_success, 7)} "
            f"{r.mean_return:>7.2f} {r.evaluations:>9} {r.seconds:>5.0f}s"
        )
    return lines


def generalise_table(results: Sequence, baseline: str | None) -> list[str]:
    """The generalisation suite's table: one row per case, the program beside the baseline
    (``crashed``: the share of episodes that ended on an obstacle, the rest of the failures ran
    out of steps; ``path``: the median over successful episodes of path length / shortest
    path)."""

    def pct(v: float | None) -> str:
        return "-" if v is None else f"{100 * v:.1f}%"

    def ratio(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    head = f"{'case':<8} {'n':>5}  {'success':>8} {'crashed':>7} {'of bound':>8} {'path':>5}"
    if baseline is not None:
        head += f"  | {'PPO':>7} {'crashed':>7} {'of bound':>8} {'path':>5}"
    lines = [head]
    for r in results:
        p = r.program
        line = (
            f"{r.name:<8} {p.episodes:>5}  {pct(p.success_rate):>8} {pct(p.crash_rate):>7} "
            f"{p.mean_return_fraction:>8.3f} {ratio(p.median_path_ratio):>5}"
        )
        if r.baseline is not None:
            b = r.baseline
            line += (
                f"  | {pct(b.success_rate):>7} {pct(b.crash_rate):>7} "
                f"{b.mean_return_fraction:>8.3f} {ratio(b.median_path_ratio):>5}"
            )
        lines.append(line)
    return lines


def run_lines(trajs: Sequence[Trajectory], mode: str, program: str, explain: bool) -> list[str]:
    """What ``leaps-mj run`` prints: each episode (explained, if asked), a summary of several,
    and the program."""
    out = []
    for i, t in enumerate(trajs):
        out += episode_lines(t, i + 1 if len(trajs) > 1 else None)
        if explain:
            out += ["  " + line for line in explain_lines(t)]
    if len(trajs) > 1:
        out.append(summary_line(trajs))
    out.append(f"program ({mode} mode):")
    return out + ["  " + line for line in program.splitlines()]


def eval_header(source: str, report, goal: str) -> str:
    """The line above ``eval``'s table: what was judged, on what."""
    cfg = report.config
    n = f"{cfg.per_corner} starts per corner"
    if report.free_goals:
        n = f"{4 * cfg.per_corner} episodes, each with its own free goal"
    return (
        f"{source}: {n}, seed {cfg.seed}, {cfg.mode} mode"
        + ("" if goal == "all" else f", goal {goal}")
        + (f", arena {cfg.arena.name or 'variant'}" if cfg.arena is not None else "")
    )


def _indented(text: str, pad: str = "  ") -> list[str]:
    return [pad + line for line in text.splitlines()]


def search_lines(result, doc: dict, out) -> list[str]:
    """What ``leaps-mj search`` prints (``result``: a ``SearchResult``, ``doc``: its
    ``result.json``): the program, its fitness on the training starts, what the refinement did,
    the work it took, the held-out table and the command that reproduces it."""
    cfg = result.config
    best = doc["best"]
    lines = [
        f"program ({cfg.fitness.mode} mode, {best['length']['statements']} statements, "
        f"{best['length']['tokens']} tokens):",
        *_indented(best["text"]),
    ]
    fit = best["fitness"]
    n_fit = result.final_starts or len(result.pairs)
    check = doc["best_mujoco_fitness"]
    lines.append(
        f"training starts ({n_fit}): fitness {fit['fitness']:.2f}, return "
        f"{fit['mean_return']:.2f}, success {100 * fit['success_rate']:.1f}%"
        + (
            f" ({cfg.fitness.physics} physics; MuJoCo's: fitness {check['fitness']:.2f})"
            if check is not None
            else ""
        )
    )
    if result.refined is not None:
        lines += _refine_lines(result)
    lines.append(
        f"{result.evaluations} program episodes, {result.distinct} distinct programs, "
        f"{result.seconds:.1f}s (init: {result.init})"
    )
    if result.heldout is not None:
        hc = cfg.heldout_config()
        lines.append(f"held-out ({hc.per_corner} starts per corner, seed {hc.seed}):")
        lines += ["  " + line for line in eval_lines(result.heldout)]
        lines.append(f"reproduce: {doc['eval_command']}")
    lines.append(f"outputs in {out}/")
    return lines


def _refine_lines(result) -> list[str]:
    cfg, r = result.config, result.refined
    first = "the given program" if cfg.method == "program" else "CEM's best"
    corners = cfg.fitness.train_on == "corners"
    chains = len({x.chain for x in r.rounds})
    rounds = len({(x.chain, x.round) for x in r.rounds if x.round > 0}) + 1
    lines = []
    several = len(result.refinements) > 1
    if several or r.tuned is not None:
        ends = ", ".join(f"{x.best.score.fitness:.2f}" for x in result.refinements)
        chosen = ""
        if r.chosen_on is not None:
            on = ", ".join(
                f"{100 * x.chosen_on.success_rate:.1f}%"
                + (f" -> {100 * x.tuned.score.success_rate:.1f}%" if x.tuned else "")
                for x in result.refinements
            )
            n = cfg.refine.choose_per_corner
            # off the corners, training draws per_corner x 4 episodes from the cases
            where = f"{n} training starts a corner" if corners else f"{4 * n} training episodes"
            chosen = f"; on {where}, success {on}" + (
                " (the fittest there tuned there)" if r.tuned is not None else ""
            )
        lines.append(
            f"refined {len(result.refinements)} program"
            + ("s (CEM's best first, then first-iteration bests)" if several else f" ({first})")
            + f", fitness at the end {ends}{chosen}"
            + (  # which refinement's end was kept, when there was a choice
                ": " + (first if r.origin == 0 else f"start {r.origin + 1}") + " kept"
                if several
                else ""
            )
        )
    lines.append(
        f"refinement: {rounds} rounds on {chains} chains, {r.evaluations} program episodes on "
        f"{r.training_starts} training {'starts' if corners else 'episodes'}, fitness "
        f"{r.start.score.fitness:.2f} -> {r.best.score.fitness:.2f} there"
        + (
            f" (pruned from {len(r.start.program)} to {len(r.pruned.program)} tokens first)"
            if r.pruned is not None and r.pruned is not r.start
            else ""
        )
    )
    return lines


def neural_lines(doc: dict, report) -> list[str]:
    """What ``leaps-mj baseline ppo-neural`` prints: its budget and the held-out table."""
    hc = report.config
    trained = doc["env_steps"] is not None
    return [
        f"ppo-neural: {doc['env_steps'] if trained else 'given'} primitives"
        + (f", trained in {doc['seconds']:.0f}s" if doc["seconds"] else ""),
        f"held-out ({hc.per_corner} starts per corner, seed {hc.seed}):",
        *("  " + line for line in eval_lines(report)),
    ]


def tune_lines(result, cfg, program, judge: str) -> list[str]:
    """What ``leaps-mj tune`` prints: the tuned program, training success before and after, the
    work it took, and ``judge``, the command that judges it on episodes it never saw."""
    b, a = result.before, result.after
    return [
        f"program ({cfg.fitness.mode} mode, {result.parameters} parameters tuned):",
        *_indented(to_text(result.program)),
        f"training episodes ({result.episodes}): success {100 * b.success_rate:.1f}% -> "
        f"{100 * a.success_rate:.1f}%, fitness {b.fitness:.2f} -> {a.fitness:.2f}"
        + ("" if result.program is not program else " (no candidate beat the program as written)"),
        f"{result.evaluations} program episodes, {result.seconds:.1f}s",
        f"judge it on episodes it never saw: {judge}",
    ]


def demo_lines(cfg, searches: int) -> str:
    """The line the demo starts with: what it will run (``cfg``: a ``DemoConfig``)."""
    r = cfg.refine
    return (
        f"== {searches} searches, seed {cfg.seed}: {cfg.corner_budget} program episodes for "
        f"each corner, {cfg.all_budget} for all four"
        + (
            f", then up to {r.rounds} rounds of refinement ({r.programs} programs, "
            f"{r.chains} chains each)"
            if r.rounds
            else " (CEM alone)"
        )
        + f"; each found program judged on {cfg.heldout_per_corner} unseen starts per corner"
    )


def generalise_lines(source: str, cfg, results: Sequence, baseline: str | None) -> list[str]:
    """What ``leaps-mj generalise`` prints: what ran, the cases, and the table."""
    return [
        f"{source}: {cfg.per_case} episodes per case, seed {cfg.seed}, {cfg.mode} mode; "
        f"baseline: {baseline or 'none'}",
        *(f"  {r.name:<8} {r.description}" for r in results),
        *generalise_table(results, baseline),
    ]
