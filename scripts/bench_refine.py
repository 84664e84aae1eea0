"""Refinement's cost against its result: settings of the stage from one fixed start.

    .venv/bin/python scripts/bench_refine.py            # every setting, (1, 1), ~16 minutes
    .venv/bin/python scripts/bench_refine.py --only default --rounds 1
    .venv/bin/python scripts/bench_refine.py --json

Each setting refines the same program (by default the CEM best of `leaps-mj search --vae
runs/vae_dl/checkpoint.pt --no-ppo --goal 1,1 --seed 0`, the decision-list VAE's goal-seeker) on
the stage's own 256 training starts per corner, then judges the result with the `eval` yardstick
on 250 held-out starts. It prints program episodes, wall time, both as a ratio to the first
setting (the stage's earlier, costlier setting), training fitness and held-out success. Episodes
do not depend on the machine; wall time drifts with it, so compare ratios of one run.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace

from machine import describe  # scripts/machine.py

from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, floats, int_in, workers_value
from leaps_mj.dsl.parser import parse
from leaps_mj.search.evaluate import EvalConfig, evaluate
from leaps_mj.search.fitness import FitnessConfig, Found
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.refine import RefineConfig, refine
from leaps_mj.search.training import training_episodes
from leaps_mj.search.tuning import TuneConfig
from leaps_mj.sim.arena import load_arena

START = "IF FACING_GOAL 1.188 { MOVE 0.332; TURN 0.378 } ELSE { TURN -0.850 }"


def TUNED(evals: int) -> TuneConfig:  # noqa: N802 - reads as a setting
    """The rounds' tuning with another budget."""
    return replace(RefineConfig().round_tuning, evals=evals)


ONE_CHAIN = dict(chains=1, prune_tolerance=-1.0)  # the stage before pruning and chains

SETTINGS = {
    # the stage before its screening heats: 16 starts a corner, then its best 4 of 24 tuned on
    # all 256 starts a corner with 12,000 episodes each (today the untuned finalists are kept in
    # the last comparison too)
    "earlier": dict(
        race=((16, 24),), round_tuning_per_corner=0, round_tuning=TUNED(12_000), **ONE_CHAIN
    ),
    "tune-on-64": dict(race=((16, 24),), **ONE_CHAIN),
    "tune-on-64-3000": dict(race=((16, 24),), round_tuning=TUNED(3_000), **ONE_CHAIN),
    "heats": dict(ONE_CHAIN),
    "tune-on-32-3000": dict(round_tuning_per_corner=32, round_tuning=TUNED(3_000), **ONE_CHAIN),
    "default": {},  # heats, pruning and two chains
}


def run(name: str, start: str, goal: tuple[float, float], rounds: int, workers: int) -> dict:
    cfg = RefineConfig(rounds=rounds, **SETTINGS[name])
    fit = FitnessConfig(per_corner=cfg.per_corner, mode="cyclic", seed=0)
    layout = load_arena().layout
    pairs, arenas = training_episodes(layout, [goal], fit, None)
    program = parse(start)
    t0 = time.perf_counter()
    with FitnessPool(pairs, fit, workers, arenas) as pool:
        r = refine(Found(program, None, None), pool, cfg, seed=0)
    seconds = time.perf_counter() - t0
    held = evaluate(
        r.best.program, EvalConfig(per_corner=250, seed=1_000_000, mode="cyclic", goals=[goal])
    )
    return {
        "setting": name,
        "episodes": r.evaluations,
        "seconds": round(seconds, 1),
        "rounds": len(r.rounds),
        "fitness": round(r.best.score.fitness, 2),
        "heldout_success": held.overall().success_rate,
        "tokens": len(r.best.program),
    }


def main() -> int:
    ap = Parser(prog="bench_refine.py", description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    ap.add_argument("--start", default=START, help="the program refined (one line)")
    ap.add_argument("--goal", type=lambda t: floats(t, 2), default=[1.0, 1.0], metavar="X,Y")
    ap.add_argument("--rounds", type=int_in(1), default=3)
    ap.add_argument("--workers", type=workers_value, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    goal = tuple(args.goal)
    rows = []
    for name in args.only:
        rows.append(run(name, args.start, goal, args.rounds, args.workers))
        base = rows[0]
        row = rows[-1]
        row["episodes_ratio"] = round(row["episodes"] / base["episodes"], 3)
        row["seconds_ratio"] = round(row["seconds"] / base["seconds"], 3)
        if not args.json:
            print(
                f"{name:>16}  {row['episodes']:>8} episodes ({row['episodes_ratio']:.2f}x)  "
                f"{row['seconds']:>7.1f} s ({row['seconds_ratio']:.2f}x)  fitness "
                f"{row['fitness']:.2f}  held-out {row['heldout_success']:.1%}  "
                f"{row['tokens']} tokens",
                flush=True,
            )
    if args.json:
        print(json.dumps({"schema_version": 1, "machine": describe(), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "bench_refine.py"))
