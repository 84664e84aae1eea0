"""The closed-form primitives against MuJoCo's: same flags, substeps and poses, same episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.sim import starts
from leaps_mj.sim.cases import episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.geometry import Box
from leaps_mj.sim.kinematic import KinematicWorld, geometry, kinematic_motion
from leaps_mj.sim.primitives import score_primitive
from leaps_mj.sim.rollout import rollout
from leaps_mj.sim.variants import build_arena


def kinematic_primitive(layout, pose, move, turn, goal, timestep):
    """The closed-form motion from ``pose`` (x, y, unwrapped yaw), scored as MuJoCo's primitives
    are: the outcome and the unwrapped yaw after it."""
    x0, y0, yaw0 = pose
    x, y, yaw, crashed, bounced, n = kinematic_motion(
        geometry(layout), x0, y0, yaw0, move, turn, timestep
    )
    return score_primitive(layout, x0, y0, x, y, yaw, goal, crashed, bounced, n), yaw


def _arenas():
    # the packaged arena, and a variant with more boxes, one of them touching nothing else
    extra = (Box(0.2, 0.75, 0.05, 0.08), Box(0.8, 0.25, 0.1, 0.04))
    return [None, build_arena(extra_obstacles=extra)]


@pytest.mark.parametrize("which", [0, 1], ids=["base", "three boxes"])
def test_random_primitive_chains_match_mujoco_substep_for_substep(which):
    """Chains of random primitives (so walls are met, slid along, rested on and left, and the
    obstacles hit from every side): after each, the same substeps, flags and pose."""
    env = ArenaEnv(obs_mode="vector", arena=_arenas()[which])
    rng = np.random.default_rng(which)
    met = {"crash": 0, "bounce": 0, "goal": 0}
    for _ in range(150):
        env.reset(seed=int(rng.integers(1 << 31)))
        x, y, yaw = env.pose
        goal = env.goal
        while not env.done:
            move = float(rng.choice([0.0, rng.uniform(0.0, 0.35)]))
            turn = float(rng.uniform(-1.0, 1.0)) if rng.random() < 0.7 else 0.0
            mine, yaw = kinematic_primitive(env.layout, (x, y, yaw), move, turn, goal, 0.01)
            env.primitive(move, turn)
            ref = env.last_outcome
            assert (mine.crashed, mine.bounced, mine.success) == (
                ref.crashed,
                ref.bounced,
                ref.success,
            )
            assert mine.n_substeps == ref.n_substeps
            assert mine.pose == pytest.approx(ref.pose, abs=1e-6)
            assert mine.reward == pytest.approx(ref.reward, abs=1e-5)
            x, y = mine.pose[0], mine.pose[1]
            met["crash"] += ref.crashed
            met["bounce"] += ref.bounced
            met["goal"] += ref.success
    assert min(met.values()) >= 5, met  # every kind of contact was exercised


def test_head_on_crash_stops_where_the_disc_meets_the_obstacle():
    env = ArenaEnv(obs_mode="vector")
    out, _ = kinematic_primitive(env.layout, (0.2033, 0.5, 0.0), 0.3, 0.0, (1.0, 1.0), 0.01)
    assert out.crashed and out.n_substeps == 19
    # the substep that starts inside the contact distance is the one the sensor reports
    assert out.pose[0] == pytest.approx(0.2033 + 18 * 0.01)
    assert env.layout.obstacle_distance(out.pose[0], out.pose[1]) < env.layout.agent_radius


def test_a_wall_met_at_an_angle_is_slid_along():
    env = ArenaEnv(obs_mode="vector")
    out, _ = kinematic_primitive(env.layout, (0.05, 0.3, 0.75 * math.pi), 0.3, 0.0, (1, 1), 0.01)
    assert out.bounced and not out.crashed and out.n_substeps == 30
    assert out.pose[1] == pytest.approx(0.3 + 0.3 * math.sin(0.75 * math.pi))  # all of it
    assert out.pose[0] < env.layout.agent_radius  # resting against the wall


@pytest.mark.parametrize("probes", [False, True], ids=["base", "probes in clutter"])
@pytest.mark.parametrize("mode", ["once", "cyclic"])
def test_program_episodes_match_mujoco(mode, probes):
    """Random grammar programs from random starts: the same outcome and primitives as MuJoCo's
    episode, the return within rounding of the contact solver's residual; also programs that
    read the probes (the rangefinders against the closed-form rays), on a cluttered layout."""
    rng = np.random.default_rng(7 + 10 * probes)
    sampler = ProgramSampler(SamplerConfig(probe_rate=3 / 7 if probes else 0.0))
    arena = episodes("clutter", 1, seed=1)[0].arena.arena() if probes else None
    env = ArenaEnv(obs_mode="vector", arena=arena)
    world = KinematicWorld(env)
    cfg = InterpreterConfig(mode=mode)
    outcomes = set()
    for _ in range(120):
        program = sampler.sample(rng)
        goal = env.layout.goals[int(rng.integers(4))]
        start = starts.sample_start(rng, goal, env.layout)
        ref = rollout(program, env, goal=goal, start=start, mode=mode)
        world.reset(goal, start)
        run_program(program, world, cfg)
        assert (world.steps, world.success, world.crashed) == (ref.steps, ref.success, ref.crashed)
        assert world.ret == pytest.approx(ref.episode_return, abs=1e-4)
        assert (world.x, world.y) == pytest.approx(tuple(ref.poses[-1, :2]), abs=1e-5)
        outcomes.add(ref.outcome)
    assert outcomes == {"goal", "crash", "truncated"}
