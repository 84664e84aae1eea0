"""Benchmarks the arena env: program execution, env.step with the grid, and the mj_step floor.

Prints, measured in one run:
  - primitives/s of program execution on the env (interpreter + env.primitive, no observation);
  - primitives/s of env.step with the grid observation (random actions);
  - the ratio of program execution time to the bare mj_step calls those primitives integrate:
    every mj_step call made during execution is recorded (its state and nstep) and replayed on
    its own, so the floor is the same physics, contacts included, with nothing around it;
  - the same episodes on the closed-form physics a search scores candidates with
    (``leaps_mj.sim.kinematic.KinematicWorld``), as a ratio of MuJoCo's time (below 1.0:
    faster), and how many of them end differently (none expected); then the same episodes in
    the compiled loop a search runs them in (``leaps_mj.sim.compiled``), its ratio to MuJoCo
    and to the Python loop, and how many of its returns differ from the Python loop's at all
    (none expected: they agree to the bit);
  - what the probes' rangefinders cost a primitive: the same recorded mj_step calls replayed on
    the arena with and without its three rangefinders (a ratio), and the time of one reading of
    the three at a pose the physics has not computed yet (``ArenaEnv.probe_readings``), as a
    share of a primitive's time.

Usage: .venv/bin/python scripts/bench_env.py [--episodes 100] [--rounds 5] [--json]
"""

from __future__ import annotations

import json
import sys
import time

import mujoco
import numpy as np
from machine import describe  # scripts/machine.py

from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, int_in, seed_value
from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim import compiled, primitives
from leaps_mj.sim.arena import PROBE_SENSORS, load_spec
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.kinematic import KinematicWorld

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
    """Time of the recorded mj_step calls alone (the time of the state restores is taken off)."""
    d = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    t0 = time.perf_counter()
    for state, nstep in calls:
        mujoco.mj_setState(model, d, state, spec)
        mujoco.mj_step(model, d, nstep)
    t1 = time.perf_counter()
    for state, _nstep in calls:
        mujoco.mj_setState(model, d, state, spec)
    t2 = time.perf_counter()
    return (t1 - t0) - (t2 - t1)


def run_episodes(
    env: ArenaEnv, program: Program, episodes: int, seed: int, cfg: InterpreterConfig
) -> tuple[float, int]:
    """Runs ``program`` from seeds seed, seed + 1, ...; returns (seconds in run_program,
    primitives). Resets are not timed."""
    seconds, prims = 0.0, 0
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        t0 = time.perf_counter()
        result = run_program(program, env, cfg)
        seconds += time.perf_counter() - t0
        prims += result.steps
    return seconds, prims


def bench_programs(episodes: int, seed: int, mode: str, rounds: int) -> dict[str, float]:
    cfg = InterpreterConfig(mode=mode)
    env = ArenaEnv(obs_mode="vector")
    seconds = bare = 0.0
    prims = substeps = calls = 0
    for _name, program in programs():
        # Record every mj_step call of these episodes (state and nstep), to replay them bare.
        recorder = CallRecorder(env.model)
        real, primitives._mj_step = primitives._mj_step, recorder
        try:
            prims += run_episodes(env, program, episodes, seed, cfg)[1]
        finally:
            primitives._mj_step = real
        # Alternate the two measurements, keeping each one's best: the machine is shared.
        best_run = best_bare = np.inf
        for _ in range(rounds):
            best_run = min(best_run, run_episodes(env, program, episodes, seed, cfg)[0])
            best_bare = min(best_bare, replay_seconds(env.model, recorder.calls))
        seconds, bare = seconds + best_run, bare + best_bare
        substeps += sum(n for _, n in recorder.calls)
        calls += len(recorder.calls)
    return {
        "primitives": prims,
        "substeps": substeps,
        "mj_step_calls": calls,
        "seconds": seconds,
        "primitives_per_s": prims / seconds,
        "us_per_primitive": 1e6 * seconds / prims,
        "bare_mj_step_seconds": bare,
        "ratio_to_bare_mj_step": seconds / bare,
    }


def bench_kinematic(episodes: int, seed: int, mode: str, rounds: int) -> dict[str, float]:
    """The programs' episodes on MuJoCo and on the closed-form physics, alternated, each
    keeping its best time; and the episodes whose primitives, success or crash differ."""
    cfg = InterpreterConfig(mode=mode)
    env = ArenaEnv(obs_mode="vector")
    world = KinematicWorld(env)
    starts = []
    for ep in range(episodes):
        env.reset(seed=seed + ep)
        starts.append((env.goal, env.pose))
    goals = np.array([g for g, _ in starts])
    poses = np.array([p for _, p in starts])
    arena = compiled.arena_of(env)
    compiled.warm_up()
    mj = kin = comp = 0.0
    differ = prims = comp_differ = 0
    for _name, program in programs():
        best_mj = best_kin = best_comp = np.inf
        for _ in range(rounds):
            best_mj = min(best_mj, run_episodes(env, program, episodes, seed, cfg)[0])
            t0 = time.perf_counter()
            for goal, start in starts:
                world.reset(goal, start)
                run_program(program, world, cfg)
            best_kin = min(best_kin, time.perf_counter() - t0)
            t0 = time.perf_counter()  # as a search runs a candidate: compile, then all starts
            rets, _, _ = compiled.run_episodes(
                compiled.compile_program(program), arena, goals, poses, cfg
            )
            best_comp = min(best_comp, time.perf_counter() - t0)
        mj, kin, comp = mj + best_mj, kin + best_kin, comp + best_comp
        for ep, (goal, start) in enumerate(starts):
            env.reset(seed=seed + ep)
            steps = run_program(program, env, cfg).steps
            world.reset(goal, start)
            run_program(program, world, cfg)
            prims += steps
            last = env.last_outcome
            ends = (env.steps, bool(last and last.success), bool(last and last.crashed))
            differ += ends != (world.steps, world.success, world.crashed)
            comp_differ += bool(rets[ep] != world.ret)
    return {
        "primitives": prims,
        "mujoco_seconds": mj,
        "kinematic_seconds": kin,
        "ratio_to_mujoco": kin / mj,
        "episodes_ending_differently": differ,
        "compiled_seconds": comp,
        "compiled_ratio_to_mujoco": comp / mj,
        "compiled_ratio_to_kinematic": comp / kin,
        "compiled_returns_differing": comp_differ,
    }


def bench_sensors(episodes: int, seed: int, rounds: int) -> dict[str, float]:
    """The programs' cyclic episodes' mj_step calls replayed on the arena as it ships and with
    its rangefinders taken out, alternated, each keeping its best; and the probes' reading."""
    cfg = InterpreterConfig(mode="cyclic")
    env = ArenaEnv(obs_mode="vector")
    spec = load_spec()
    for name in PROBE_SENSORS:
        spec.delete(spec.sensor(name))
    bare_model = spec.compile()
    recorder = CallRecorder(env.model)
    real, primitives._mj_step = primitives._mj_step, recorder
    try:
        prims = sum(run_episodes(env, p, episodes, seed, cfg)[1] for _, p in programs())
    finally:
        primitives._mj_step = real
    with_rays = without = np.inf
    for _ in range(rounds):
        with_rays = min(with_rays, replay_seconds(env.model, recorder.calls))
        without = min(without, replay_seconds(bare_model, recorder.calls))
    # a reading at a pose moved since the last step (as after each primitive's last substep)
    poses = np.random.default_rng(seed).uniform((0.05, 0.05, -3.0), (0.35, 0.95, 3.0), (2000, 3))
    reading = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for pose in poses:
            env.data.qpos[:] = pose
            env._sensors_current = False
            env.probe_readings()
        t1 = time.perf_counter()
        for pose in poses:  # the same loop without the reading, taken off
            env.data.qpos[:] = pose
            env._sensors_current = False
        reading = min(reading, (t1 - t0) - (time.perf_counter() - t1))
    us_primitive = 1e6 * with_rays / prims
    us_reading = 1e6 * reading / len(poses)
    return {
        "primitives": prims,
        "mj_step_seconds": with_rays,
        "mj_step_seconds_without_rangefinders": without,
        "mj_step_ratio_to_without": with_rays / without,
        "us_per_reading_of_three": us_reading,
        "reading_share_of_a_primitive": us_reading / us_primitive,
    }


def bench_steps(steps: int, seed: int, rounds: int) -> dict[str, float]:
    env = ArenaEnv(obs_mode="grid")
    rng = np.random.default_rng(seed)
    actions = rng.uniform(env.action_space.low, env.action_space.high, (steps, 2))
    seconds = np.inf
    for _ in range(rounds):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        seconds = min(seconds, time.perf_counter() - t0)
    return {"steps": steps, "seconds": seconds, "steps_per_s": steps / seconds}


def main() -> int:
    parser = Parser(prog="bench_env.py", description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int_in(1), default=100, help="episodes per program")
    parser.add_argument("--steps", type=int_in(1), default=5_000, help="env.step calls (grid obs)")
    parser.add_argument("--rounds", type=int_in(1), default=5, help="repeats; each keeps its best")
    parser.add_argument("--seed", type=seed_value, default=0)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    result = {
        "schema_version": SCHEMA_VERSION,
        "machine": describe(),
        "config": vars(args),
        "mujoco": mujoco.__version__,
        "program_execution_once": bench_programs(args.episodes, args.seed, "once", args.rounds),
        "program_execution_cyclic": bench_programs(args.episodes, args.seed, "cyclic", args.rounds),
        "env_step_grid": bench_steps(args.steps, args.seed, args.rounds),
        "kinematic_cyclic": bench_kinematic(args.episodes, args.seed, "cyclic", args.rounds),
        "rangefinders": bench_sensors(args.episodes, args.seed, args.rounds),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for key in ("program_execution_once", "program_execution_cyclic"):
        r = result[key]
        print(
            f"{key:28s} {r['primitives_per_s']:9.0f} primitives/s  {r['us_per_primitive']:6.1f} us"
            f"/primitive  {r['substeps'] / r['primitives']:5.1f} substeps/primitive in "
            f"{r['mj_step_calls'] / r['primitives']:4.2f} mj_step calls  "
            f"ratio to bare mj_step {r['ratio_to_bare_mj_step']:.2f}"
        )
    r = result["env_step_grid"]
    print(f"{'env_step_grid':28s} {r['steps_per_s']:9.0f} primitives/s (env.step + 16x32x32 obs)")
    r = result["kinematic_cyclic"]
    print(
        f"{'kinematic_cyclic':28s} ratio to MuJoCo {r['ratio_to_mujoco']:.3f} "
        f"({1 / r['ratio_to_mujoco']:.1f}x faster) on the same {r['primitives']} primitives; "
        f"episodes ending differently: {r['episodes_ending_differently']}"
    )
    print(
        f"{'compiled_cyclic':28s} ratio to MuJoCo {r['compiled_ratio_to_mujoco']:.4f} "
        f"({1 / r['compiled_ratio_to_mujoco']:.0f}x faster), to the Python loop "
        f"{r['compiled_ratio_to_kinematic']:.3f} ({1 / r['compiled_ratio_to_kinematic']:.0f}x); "
        f"returns differing from it: {r['compiled_returns_differing']}"
    )
    r = result["rangefinders"]
    print(
        f"{'rangefinders':28s} mj_step with them {r['mj_step_ratio_to_without']:.3f} of without; "
        f"one reading of the three {r['us_per_reading_of_three']:.2f} us "
        f"({100 * r['reading_share_of_a_primitive']:.1f}% of a primitive's mj_step time)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "bench_env.py"))
