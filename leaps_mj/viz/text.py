"""Text and JSON views of recorded episodes and evaluations, for people and for machines."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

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
