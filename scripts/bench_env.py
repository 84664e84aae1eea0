"""Benchmarks the arena env: program execution, env.step with the grid, and the mj_step floor.

Prints, measured in one run:
  - primitives/s of program execution on the env (interpreter + env.primitive, no observation);
  - primitives/s of env.step with the grid observation (random actions);
  - the ratio of program execution time to the bare mj_step calls those primitives integrate:
    every mj_step call made during execution is recorded (its state and nstep) and replayed on
    its own, so the floor is the same physics, contacts included, with nothing around it.

Usage: .venv/bin/python scripts/bench_env.py [--episodes 400] [--seed 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim import primitives
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.primitives import DriveConfig

SCHEMA_VERSION = 1


def programs() -> list[tuple[str, Program]]:
    """Fixed programs of the kinds a search meets: goal seeking, obstacle avoiding, flat, walls."""
    mv, tn = (lambda p: Action(Tok.MOVE, p)), (lambda p: Action(Tok.TURN, p))
    seek = While(
        Cond(Tok.NEAR_GOAL, 0.2, nots=1),
        (
            If(Cond(Tok.FACING_GOAL, 0.3, nots=1), (tn(0.4),)),
            If(Cond(Tok.NEAR_OBSTACLE, 0.12), (tn(1.0), mv(0.1)), (mv(0.2),)),
        ),
    )
    return [
        ("seek_goal", Program((seek,))),
        (
            "reference",
            Program((mv(0.219), While(Cond(Tok.NEAR_GOAL, 0.22, 1), (tn(-0.025), mv(0.218))))),
        ),
        ("flat", Program((mv(0.3), tn(0.7), mv(0.35), tn(-0.4), mv(0.1), tn(1.0), mv(0.25)))),
        (
            "wall_hugger",
            Program((While(Cond(Tok.NEAR_BORDER, 0.08, 1), (mv(0.35),)), tn(0.5), mv(0.3))),
        ),
        ("spin", Program((While(Cond(Tok.FACING_GOAL, 0.3, 1), (tn(0.3),)), mv(0.35)))),
    ]


class CallRecorder:
    """Stands in for mj_step in the primitives module, keeping each call's state and nstep."""

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.calls: list[tuple[np.ndarray, int]] = []

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData, nstep: int = 1) -> None:
        state = np.empty(self.size)
        mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.calls.append((state, nstep))
        mujoco.mj_step(m, d, nstep)


def replay_seconds(model: mujoco.MjModel, calls: list[tuple[np.ndarray, int]]) -> float:
    """Time of the recorded mj_step calls alone (state restores measured and taken off)."""
    d = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    best_step = best_set = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for state, nstep in calls:
            mujoco.mj_setState(model, d, state, spec)
            mujoco.mj_step(model, d, nstep)
        t1 = time.perf_counter()
        for state, _nstep in calls:
            mujoco.mj_setState(model, d, state, spec)
        t2 = time.perf_counter()
        best_step, best_set = min(best_step, t1 - t0), min(best_set, t2 - t1)
    return best_step - best_set


def run_programs(
    env: ArenaEnv, episodes: int, seed: int, cfg: InterpreterConfig
) -> tuple[float, int]:
    """Runs every program from the same starts; returns (seconds in run_program, primitives)."""
    seconds, prims = 0.0, 0
    for _name, program in programs():
        for ep in range(episodes):
            env.reset(seed=seed + ep)
            t0 = time.perf_counter()
            result = run_program(program, env, cfg)
            seconds += time.perf_counter() - t0
            prims += result.steps
    return seconds, prims


def bench_programs(episodes: int, seed: int, batch: bool) -> dict[str, float]:
    cfg = InterpreterConfig(mode="cyclic")
    env = ArenaEnv(obs_mode="vector", drive=DriveConfig(batch_free_space=batch))
    run_programs(env, max(episodes // 10, 1), seed, cfg)  # warm-up
    best = None
    for _ in range(3):
        seconds, prims = run_programs(env, episodes, seed, cfg)
        if best is None or seconds < best[0]:
            best = (seconds, prims)
    seconds, prims = best
    # The same episodes once more with every mj_step call recorded, then replayed bare.
    recorder = CallRecorder(env.model)
    real, primitives._mj_step = primitives._mj_step, recorder
    try:
        run_programs(env, episodes, seed, cfg)
    finally:
        primitives._mj_step = real
    bare = replay_seconds(env.model, recorder.calls)
    substeps = sum(n for _, n in recorder.calls)
    return {
        "primitives": prims,
        "substeps": substeps,
        "mj_step_calls": len(recorder.calls),
        "seconds": seconds,
        "primitives_per_s": prims / seconds,
        "us_per_primitive": 1e6 * seconds / prims,
        "bare_mj_step_seconds": bare,
        "ratio_to_bare_mj_step": seconds / bare,
    }


def bench_steps(steps: int, seed: int) -> dict[str, float]:
    env = ArenaEnv(obs_mode="grid")
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, (steps, 2))
    env.reset(seed=seed)
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - t0
    return {"steps": steps, "seconds": seconds, "steps_per_s": steps / seconds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=400, help="episodes per program")
    parser.add_argument("--steps", type=int, default=20_000, help="env.step calls (grid obs)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    result = {
        "schema_version": SCHEMA_VERSION,
        "config": vars(args),
        "mujoco": mujoco.__version__,
        "program_execution": bench_programs(args.episodes, args.seed, batch=True),
        "program_execution_unbatched": bench_programs(args.episodes, args.seed, batch=False),
        "env_step_grid": bench_steps(args.steps, args.seed),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for key in ("program_execution", "program_execution_unbatched"):
        r = result[key]
        print(
            f"{key:28s} {r['primitives_per_s']:9.0f} primitives/s  {r['us_per_primitive']:6.1f} us"
            f"/primitive  {r['substeps'] / r['primitives']:5.1f} substeps/primitive in "
            f"{r['mj_step_calls'] / r['primitives']:4.2f} mj_step calls  "
            f"ratio to bare mj_step {r['ratio_to_bare_mj_step']:.2f}"
        )
    r = result["env_step_grid"]
    print(f"{'env_step_grid':28s} {r['steps_per_s']:9.0f} primitives/s (env.step + 16x32x32 obs)")


if __name__ == "__main__":
    main()
