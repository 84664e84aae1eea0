"""Commands on one program: ``check``, ``simplify``, ``run`` and ``eval``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from leaps_mj.cli.args import (
    UsageError,
    add_arena,
    arena_of,
    command_corners,
    floats,
    goals_text,
    int_in,
    out_file,
    pair_text,
    read_program,
    seed_value,
    workers_value,
)
from leaps_mj.dsl.printer import to_text
from leaps_mj.errors import UserError

MODES_HELP = "cyclic: rerun the program from the top when it ends (default); once: run it once"


def add_mode(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("cyclic", "once"), default="cyclic", help=MODES_HELP)


# --- check / simplify ---------------------------------------------------------------------------


def _add_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file (printed form or token form)")


def _check(args: argparse.Namespace) -> int:
    print(to_text(read_program(args.file)))
    return 0


def _add_simplify(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    p.add_argument("--quiet", action="store_true", help="print only the simplified program")


def _simplify(args: argparse.Namespace) -> int:
    from leaps_mj.dsl.simplify import simplify

    result = simplify(read_program(args.file))
    if not args.quiet:
        if result.applied:
            for name, count in result.applied.items():
                print(f"# {name}: {count}", file=sys.stderr)
        else:
            print("# already simple: no rewrite applied", file=sys.stderr)
    print(to_text(result.program))
    return 0


# --- run --------------------------------------------------------------------------------------


def _add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    add_arena(p)
    p.add_argument(
        "--goal",
        type=lambda t: floats(t, 2),
        metavar="X,Y",
        help="goal point (default: a random corner each episode)",
    )
    p.add_argument(
        "--start",
        type=lambda t: floats(t, 3),
        metavar="X,Y,THETA",
        help="start pose (default: random, 30%% of starts near the obstacle)",
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seeds goals and starts (default 0)")
    p.add_argument(
        "--episodes", type=int_in(1, 100_000), default=1, help="episodes to run (default 1)"
    )
    add_mode(p)
    p.add_argument("--explain", action="store_true", help="one line per step: why it ran")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--video",
        metavar="PATH",
        type=out_file(".mp4", ".gif", ".png"),
        help="render to .mp4 or .gif, or the final frame to .png (episode i > 1: PATH_i)",
    )
    p.add_argument(
        "--rrd", metavar="PATH", type=out_file(".rrd"), help="Rerun recording of all episodes"
    )


def _run(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.atomic import refuse_folders, staged
    from leaps_mj.sim.env import ArenaEnv
    from leaps_mj.sim.rollout import rollout
    from leaps_mj.viz import text

    program = read_program(args.file)
    env = ArenaEnv(obs_mode="vector", record_substeps=bool(args.video), arena=arena_of(args))
    _check_pose_options(args, env.layout)
    videos: list[Path] = []
    if args.video:
        base = Path(args.video)
        videos = [
            base if i == 0 else base.with_name(f"{base.stem}_{i + 1}{base.suffix}")
            for i in range(args.episodes)
        ]
    outputs = videos + ([Path(args.rrd)] if args.rrd else [])
    try:
        refuse_folders(outputs)  # PATH_2, PATH_3, ... too, before any episode runs
    except UserError as e:
        raise UsageError(f"leaps-mj run: {e}") from None
    trajs = [
        rollout(
            program,
            env,
            seed=args.seed if i == 0 else None,
            goal=args.goal,
            start=args.start,
            mode=args.mode,
            explain=True,
        )
        for i in range(args.episodes)
    ]
    with staged(outputs) as tmps:  # every video and the .rrd, or none of them
        if args.video:
            from leaps_mj.viz.render import write_still, write_video

            write = write_still if videos[0].suffix.lower() == ".png" else write_video
            for t, tmp in zip(trajs, tmps, strict=False):
                write(t, tmp)
        if args.rrd:
            from leaps_mj.viz.rerun_log import write_rrd

            write_rrd(trajs, tmps[-1], env.layout)
    if args.json:
        print(json.dumps(text.run_document(trajs, args.mode, to_text(program))))
        return 0
    for path in videos:
        print(f"video: {path}", file=sys.stderr)
    if args.rrd:
        print(f"rerun: {args.rrd}  (replay with: rerun {args.rrd})", file=sys.stderr)
    print("\n".join(text.run_lines(trajs, args.mode, to_text(program), args.explain)))
    return 0


def _check_pose_options(args: argparse.Namespace, layout) -> None:
    """--goal and --start checked against the arena before any episode runs."""
    import numpy as np

    from leaps_mj.sim import starts
    from leaps_mj.sim.variants import free_goal_avoiding

    goal = None
    try:
        if args.goal is not None:
            goal = starts.check_goal(args.goal, layout)
    except ValueError as e:
        raise UsageError(f"leaps-mj run: --goal {pair_text(args.goal)}: {e}") from e
    try:
        if args.start is not None:
            far = (math.inf, math.inf)  # a random goal avoids the start's corner
            start = starts.check_start(args.start, goal if goal is not None else far, layout)
            if goal is None:  # a random goal is drawn from those whose region misses the start
                variant = getattr(args, "arena", None)
                if variant is not None and variant.free_goals:
                    free_goal_avoiding(np.random.default_rng(0), layout, start)
                else:
                    starts.sample_goal(np.random.default_rng(0), layout, start)
    except ValueError as e:
        raise UsageError(f"leaps-mj run: --start {pair_text(args.start)}: {e}") from e


# --- eval -------------------------------------------------------------------------------------


def _add_eval(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    add_arena(p)
    p.add_argument(
        "--per-corner",
        type=int_in(1, 100_000),
        default=25,
        help="starts per goal corner (default 25)",
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seeds the starts (default 0)")
    add_mode(p)
    p.add_argument(
        "--workers", type=workers_value, default=0, help="processes (default: automatic)"
    )
    p.add_argument(
        "--goal",
        type=goals_text,
        default="all",
        metavar="X,Y|all",
        help="judge on one goal corner (default all)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")


def _eval(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.search.evaluate import EvalConfig, evaluate
    from leaps_mj.viz.text import eval_header, eval_lines

    program = read_program(args.file)
    goals = command_corners(args)
    try:
        cfg = EvalConfig(
            per_corner=args.per_corner,
            seed=args.seed,
            mode=args.mode,
            workers=args.workers,
            goals=None if args.goal == "all" else goals,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj eval: {e}") from e
    report = evaluate(program, cfg)
    if args.json:
        print(json.dumps(report.to_json()))
        return 0
    print(eval_header(args.file, report, args.goal))
    print("\n".join(eval_lines(report)))
    return 0


COMMANDS = {
    "check": (
        "parse a program file strictly and print it in canonical form; bad text exits 2 with "
        "FILE:LINE:COL",
        _add_check,
        _check,
    ),
    "simplify": (
        "rewrite a program for reading (merge, fold, drop) and print it; the rewrites applied "
        "go to stderr",
        _add_simplify,
        _simplify,
    ),
    "run": (
        "run a program in the arena, one episode by default (cyclic mode): its score, with "
        "--explain why each step ran, and --video / --rrd to watch it",
        _add_run,
        _run,
    ),
    "eval": (
        "judge a program on the same starts for every goal corner (25 a corner by default, "
        "cyclic mode): success, clear and blocked starts, return, path over the shortest",
        _add_eval,
        _eval,
    ),
}
