"""Commands that compose the stages: ``demo``, ``generalise``, ``validate`` and ``report``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from leaps_mj.cli.args import (
    UsageError,
    add_arena,
    check_writable_dir,
    int_in,
    names,
    out_file,
    positive,
    read_program,
    seed_value,
    workers_value,
)
from leaps_mj.cli.contract import one_line
from leaps_mj.cli.progress import make_bar
from leaps_mj.cli.search import REFINE_ROUNDS, add_cem_sizes
from leaps_mj.dsl.printer import to_text
from leaps_mj.sim.cases import CASES

# --- demo -------------------------------------------------------------------------------------


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out", default="runs/demo", metavar="DIR", help="output folder (default runs/demo)"
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seeds every search (default 0)")
    add_arena(p)
    p.add_argument(
        "--corner-budget",
        type=positive,
        default=None,
        help="CEM's program episodes for each corner's search (default 12000)",
    )
    p.add_argument(
        "--all-budget",
        type=positive,
        default=None,
        help="CEM's program episodes for the all-corner search (default 40000)",
    )
    p.add_argument(
        "--heldout-per-corner",
        type=int_in(1, 100_000),
        default=250,
        help="unseen starts a corner each program is judged on (default 250)",
    )
    add_cem_sizes(p)
    p.add_argument(
        "--refine",
        type=int_in(0, 100),
        default=REFINE_ROUNDS,
        metavar="ROUNDS",
        help=f"refinement rounds after each CEM search, as in search (default {REFINE_ROUNDS}; "
        "0: CEM alone)",
    )
    p.add_argument(
        "--workers", type=workers_value, default=0, help="processes (default: one per core)"
    )
    p.add_argument(
        "--train", action="store_true", help="first train a small VAE and meta-controller"
    )
    p.add_argument("--no-video", action="store_true", help="skip the mp4 and .rrd files")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _demo(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.experiments.demo import (
        DemoConfig,
        QuickTrainConfig,
        check_demo_out,
        finished_searches,
        quick_sources,
        run_demo,
        train_quick,
        write_demo_summary,
    )
    from leaps_mj.sim.variants import BASE
    from leaps_mj.viz.text import demo_lines, demo_table

    out = Path(args.out)
    check_writable_dir(out)
    if args.arena is not None and args.arena.free_goals:
        raise UsageError(
            "leaps-mj demo: --arena: the demo searches goal corners; this arena draws free goals"
        )
    cfg = DemoConfig(seed=args.seed, heldout_per_corner=args.heldout_per_corner)
    cfg = replace(cfg, workers=args.workers, video=not args.no_video, arena=args.arena)
    if args.corner_budget is not None:
        cfg = replace(cfg, corner_budget=args.corner_budget)
    if args.all_budget is not None:
        cfg = replace(cfg, all_budget=args.all_budget)
    if args.iterations is not None:
        cfg = replace(cfg, cem=replace(cfg.cem, iterations=args.iterations))
    if args.population is not None:  # the option's range is the config's own
        cfg = replace(cfg, cem=replace(cfg.cem, population=args.population))
    if args.train_per_corner is not None:
        cfg = replace(cfg, fitness=replace(cfg.fitness, per_corner=args.train_per_corner))
    cfg = replace(cfg, refine=replace(cfg.refine, rounds=args.refine))
    progress = not args.no_progress
    check_demo_out(out, cfg)  # every path it writes, before any work
    if args.train:
        sources = quick_sources(out / "train")
    else:
        from leaps_mj.search.ppo import shipped_meta_controller_path
        from leaps_mj.vae.checkpoint import shipped_weights_path

        sources = {
            "vae": str(shipped_weights_path()),
            "meta_controller": str(shipped_meta_controller_path()),
        }
    finished = finished_searches(out, cfg, sources)  # a search made another way: refused
    # demo.json says the searches' folders beside it are one run's: an earlier run's goes now,
    # and this run's comes only once every search is written.
    (out / "demo.json").unlink(missing_ok=True)
    if args.train:
        print(f"== training a small VAE and meta-controller in {out / 'train'}", flush=True)
        vae, mc, _ = train_quick(out / "train", QuickTrainConfig(seed=args.seed), progress)
    else:
        from leaps_mj.search.ppo import load_meta_controller
        from leaps_mj.vae.checkpoint import load_vae

        vae = load_vae()
        mc = load_meta_controller(None, vae)
    searches = cfg.searches((args.arena or BASE).layout.goals)
    print(demo_lines(cfg, len(searches)), flush=True)
    for name in finished:
        print(f"== {name}: finished by an earlier run of this demo, kept ({out / name})")
    bars: list = []

    def on_search(name, scfg) -> None:
        for b in bars:
            b.close()
        bars[:] = [make_bar(scfg.cem.iterations, name, "it", progress)]

    def on_iteration(rec) -> None:
        bars[0].update(1)
        bars[0].set_postfix(best=f"{rec.best_fitness:.2f}")

    def on_refine(rec) -> None:
        bars[0].set_description(
            f"refine {rec.origin + 1}/{cfg.refine.programs}, round {rec.round + 1}, "
            f"chain {rec.chain + 1}"
        )
        bars[0].set_postfix(best=f"{rec.best:.2f}", candidates=rec.candidates)

    rows, programs = run_demo(
        vae, mc, out, cfg, sources, on_search, on_iteration, on_refine, finished
    )
    for b in bars:
        b.close()
    for r in rows:
        print(f"\n== {r.name}: held-out success {100 * r.success:.1f}%, return {r.mean_return:.2f}")
        print("\n".join("  " + line for line in r.text.splitlines()))
        if r.simplified != r.text:
            print("  simplified:")
            print("\n".join("    " + line for line in r.simplified.splitlines()))
    print()
    print("\n".join(demo_table(rows, cfg.heldout_per_corner)))
    write_demo_summary(out, rows, programs, cfg)
    print(f"\noutputs in {out}/: trajectories.png, demo.json, and per search best.prog, ")
    print("  result.json, cem.png" + ("" if args.no_video else ", best.mp4, best.rrd"))
    return 0


# --- generalise -------------------------------------------------------------------------------


def _add_generalise(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    p.add_argument(
        "--mode",
        choices=("cyclic", "once"),
        default="cyclic",
        help="program semantics (default cyclic)",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--baseline",
        metavar="PPO_ZIP",
        default=None,
        help="neural PPO policy judged beside it (default: the shipped one)",
    )
    g.add_argument("--no-baseline", action="store_true", help="the program alone")
    p.add_argument(
        "--per-case", type=int_in(1, 100_000), default=250, help="episodes per case (default 250)"
    )
    p.add_argument(
        "--seed", type=seed_value, default=0, help="seeds the test layouts and starts (default 0)"
    )
    p.add_argument(
        "--cases",
        type=lambda t: names(t, tuple(CASES)),
        default=tuple(CASES),
        metavar="A,B",
        help=f"cases to run (default all: {','.join(CASES)})",
    )
    p.add_argument(
        "--figure", metavar="PATH", type=out_file(".png"), help="one panel per case (.png)"
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _generalise(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.experiments.generalise import GeneraliseConfig, run_suite, suite_json
    from leaps_mj.search.neural import load_policy, shipped_neural_path
    from leaps_mj.viz.text import generalise_lines

    program = read_program(args.file)
    if args.figure:
        check_writable_dir(Path(args.figure).parent)
    baseline, baseline_name = None, None
    if not args.no_baseline:
        baseline_name = args.baseline or str(shipped_neural_path())
        baseline = load_policy(baseline_name)
    cfg = GeneraliseConfig(
        per_case=args.per_case, seed=args.seed, mode=args.mode, cases=tuple(args.cases)
    )
    bar = make_bar(len(cfg.cases), "generalise", "case", not args.no_progress)

    def on_case(name: str) -> None:
        if bar.n or name != cfg.cases[0]:
            bar.update(1)
        bar.set_postfix(case=name)

    results = run_suite(program, baseline, cfg, on_case)
    bar.update(1)
    bar.close()
    if args.figure:
        from leaps_mj.viz import plots

        label = None
        if baseline is not None:
            label = Path(args.baseline).name if args.baseline else "shipped"
        plots.generalisation(results, args.figure, label, f"{Path(args.file).name}, tested on ...")
    if args.json:
        print(json.dumps(suite_json(results, cfg, to_text(program), baseline_name)))
        return 0
    print("\n".join(generalise_lines(args.file, cfg, results, baseline_name)))
    if args.figure:
        print(f"figure: {args.figure}", file=sys.stderr)
    return 0


# --- validate / report ------------------------------------------------------------------------


def _add_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="sweep directory (resumable)")
    p.add_argument(
        "--preset",
        choices=("quick", "full"),
        default="quick",
        help="quick: 2 x 2 x 2 at tiny sizes (default); full: 5 VAEs x 5 meta-controllers x "
        "10 searches",
    )
    p.add_argument("--vaes", type=int_in(1, 1000), default=None, help="VAEs (the preset's)")
    p.add_argument(
        "--ppos", type=int_in(1, 1000), default=None, help="meta-controllers a VAE (the preset's)"
    )
    p.add_argument(
        "--cems", type=int_in(1, 1000), default=None, help="searches a meta-controller (preset's)"
    )
    p.add_argument(
        "--goal",
        choices=("random", "all"),
        default=None,
        help="random: a corner drawn per search, as the reference did; all: all four",
    )
    p.add_argument("--seed", type=seed_value, default=None, help="the sweep's seed (preset's: 0)")
    p.add_argument(
        "--workers",
        type=int_in(1, 4096),
        default=os.cpu_count() or 1,
        help="units run at once (default: one per core)",
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool (default); ray: a local Ray instance, or a cluster",
    )
    p.add_argument("--address", default=None, help="ray: a running cluster's address")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _validate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.experiments.report import table_md, write_report
    from leaps_mj.experiments.validate import PRESETS, plan, run_sweep

    check_writable_dir(Path(args.out))
    over = {k: getattr(args, k) for k in ("vaes", "ppos", "cems", "goal", "seed")}
    cfg = replace(PRESETS[args.preset], **{k: v for k, v in over.items() if v is not None})
    total = len(plan(cfg))
    if args.backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise UsageError(
                "leaps-mj validate: --backend ray needs Ray: pip install 'leaps_mj[ray]'"
            )
    elif args.address:
        raise UsageError("leaps-mj validate: --address is for --backend ray")
    bar = make_bar(total, "sweep", "unit", not args.no_progress)

    def on_change(done: int, running: int, failed: int, total: int) -> None:
        bar.n = done
        bar.set_postfix(running=running, failed=failed)
        bar.refresh()

    summary = run_sweep(Path(args.out), cfg, args.workers, on_change, args.backend, args.address)
    bar.close()
    table = write_report(Path(args.out))
    print(table_md(table))
    print(f"{summary.done}/{total} units ok, {summary.seconds:.0f}s this run")
    for unit, error in summary.failed:
        print(f"failed: {unit}: {one_line(error, 200)}")
    for unit in summary.skipped:
        print(f"not run (a unit it needs failed): {unit}")
    return 0


def _add_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="a sweep directory (leaps-mj validate --out)")


def _report(args: argparse.Namespace) -> int:
    from leaps_mj.experiments.report import table_md, write_report
    from leaps_mj.experiments.validate import RESULTS

    if not (Path(args.dir) / RESULTS).is_file():
        raise UsageError(f"{args.dir}: no {RESULTS} (run leaps-mj validate --out {args.dir})")
    print(table_md(write_report(Path(args.dir))))
    return 0


COMMANDS = {
    "demo": (
        "the main job on the shipped weights: a search for each goal corner and one for all "
        "four (CEM, then refinement), each program judged on unseen starts, a table and a "
        "figure",
        _add_demo,
        _demo,
    ),
    "validate": (
        "the validation sweep, VAEs x meta-controllers x searches, locally or on Ray; resumes "
        "where it stopped (the quick preset by default)",
        _add_validate,
        _validate,
    ),
    "report": (
        "rebuild a sweep's table and figures from its results.jsonl alone",
        _add_report,
        _report,
    ),
    "generalise": (
        "judge a program, beside the shipped neural PPO policy, on goals, layouts and arenas "
        "it never saw (250 episodes of each of the six cases by default)",
        _add_generalise,
        _generalise,
    ),
}
