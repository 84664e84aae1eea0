"""The probes (BLOCKED_AHEAD, _LEFT, _RIGHT): MuJoCo's rangefinders, the closed form and the
compiled loop read the same distance, and the compiled loop runs probe programs as the closed
form does (MuJoCo against the closed form on probe programs: tests/sim/test_kinematic.py)."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import PROBES, Tok
from leaps_mj.sim import compiled, starts
from leaps_mj.sim.arena import PROBE_SENSORS, WALLS, ArenaFileError, compile_spec, load_spec
from leaps_mj.sim.cases import episodes
from leaps_mj.sim.compiled import arena_of, compile_program, run_episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.kinematic import KinematicWorld
from leaps_mj.sim.rollout import rollout, trace_json
from leaps_mj.sim.variants import build_arena

_KIND = {t: 4 + i for i, t in enumerate(PROBES)}  # the compiled loop's condition kinds


def _arenas(which: str) -> list:
    """The packaged arena, a resized one, or four drawn layouts of a case (random variants)."""
    if which == "base":
        return [None]
    if which == "resized":
        return [build_arena(size=(1.4, 0.8))]
    return [e.arena.arena() for e in episodes(which, 4, seed=3)]


def _free_poses(layout, rng, n):
    """Random poses whose centre lies on the floor, outside every box."""
    out = []
    while len(out) < n:
        x = rng.uniform(layout.xmin, layout.xmax)
        y = rng.uniform(layout.ymin, layout.ymax)
        if layout.obstacle_distance(x, y) > 1e-6:
            out.append((x, y, rng.uniform(-3 * math.pi, 3 * math.pi)))
    return out


@pytest.mark.parametrize("which", ["base", "resized", "extra", "big", "passage", "clutter"])
def test_sensor_closed_form_and_compiled_read_the_same_distance(which):
    for k, built in enumerate(_arenas(which)):
        _check_readings(ArenaEnv(obs_mode="vector", arena=built), np.random.default_rng(k))


def _check_readings(env: ArenaEnv, rng: np.random.Generator) -> None:
    m, d, lay = env.model, env.data, env.layout
    arena = arena_of(env)
    poses = _free_poses(lay, rng, 100)
    poses += [(0.5, 0.05, 0.0), (0.05, 0.05, 0.3), (lay.xmax - 1e-4, 0.5, math.pi)]
    for x, y, yaw in poses:
        d.qpos[:] = (x, y, yaw)
        mujoco.mj_forward(m, d)
        for probe, tok in enumerate(PROBES):
            sensor = float(d.sensor(PROBE_SENSORS[probe]).data[0])
            mine = lay.probe_distance(x, y, yaw, probe)
            fast = compiled._measure(_KIND[tok], x, y, yaw, 0.0, 0.0, arena.boxes, arena.settings)
            assert sensor > 0  # a walled floor: every ray meets a surface
            assert mine == pytest.approx(sensor, abs=1e-9)
            assert fast == pytest.approx(sensor, abs=1e-9)


def test_the_side_rays_are_at_the_stated_angle_and_ahead_is_the_heading():
    lay = ArenaEnv(obs_mode="vector").layout
    assert lay.probe_angles == pytest.approx((0.0, math.radians(30), -math.radians(30)), abs=1e-12)
    # facing the block from the middle of the left half: its face (x = 0.4) is 0.2 ahead
    assert lay.probe_distance(0.2, 0.5, 0.0, 0) == pytest.approx(0.2)
    # heading up from there: the left ray (at 120 degrees) meets the left wall 0.2 / cos 60 away,
    # the right one (at 60 degrees) passes over the block to the top wall, 0.5 / sin 60 away
    assert lay.probe_distance(0.2, 0.5, math.pi / 2, 1) == pytest.approx(0.4)
    assert lay.probe_distance(0.2, 0.5, math.pi / 2, 2) == pytest.approx(
        0.5 / math.sin(math.pi / 3)
    )


def test_the_reading_follows_the_pose_after_each_primitive_and_step():
    """sensordata lags qpos by a substep after mj_step: the env reads the pose it stands at."""
    env = ArenaEnv(obs_mode="vector")
    rng = np.random.default_rng(4)
    for _ in range(10):
        env.reset(seed=int(rng.integers(1 << 31)))
        while not env.done:
            if rng.random() < 0.5:
                env.primitive(float(rng.uniform(0, 0.3)), float(rng.uniform(-1, 1)))
            else:
                env.step(rng.uniform(-1, 1, 2))
            x, y, yaw = env.pose
            for probe in range(3):
                want = env.layout.probe_distance(x, y, yaw, probe)
                assert env.probe_reading(probe) == pytest.approx(want, abs=1e-9)


def test_a_ray_that_meets_nothing_reads_far_and_its_condition_is_false():
    open_side = dataclasses.replace(ArenaEnv(obs_mode="vector").layout, xmax=math.inf)
    assert open_side.probe_distance(0.3, 0.3, 0.0, 0) == math.inf
    assert not (open_side.probe_distance(0.3, 0.3, 0.0, 0) < 0.4)


def test_a_probe_site_off_the_agent_centre_is_refused():
    spec = load_spec()
    spec.site("probe_left").pos = [0.01, 0.0, 0.0]
    with pytest.raises(ArenaFileError, match="probe_left.*agent body's origin"):
        compile_spec(spec, "bent.xml")


def _sampler():
    return ProgramSampler(SamplerConfig(probe_rate=3 / 7))


@pytest.mark.parametrize("mode", ["once", "cyclic"])
def test_probe_programs_give_the_compiled_loop_the_interpreters_episodes(mode):
    env = ArenaEnv(obs_mode="vector", arena=episodes("clutter", 1, seed=2)[0].arena.arena())
    rng = np.random.default_rng(5)
    cfg = InterpreterConfig(mode=mode)
    goals = [env.layout.goals[int(rng.integers(4))] for _ in range(12)]
    sts = [starts.sample_start(rng, g, env.layout) for g in goals]
    world = KinematicWorld(env)
    sampler = _sampler()
    for _ in range(60):
        program = sampler.sample(rng)
        want = []
        for g, s in zip(goals, sts, strict=True):
            world.reset(g, s)
            run_program(program, world, cfg)
            want.append((world.ret, world.success, world.steps))
        rets, wins, steps = run_episodes(
            compile_program(program), arena_of(env), np.array(goals), np.array(sts), cfg
        )
        assert list(zip(rets.tolist(), wins.tolist(), steps.tolist(), strict=True)) == want


def test_a_trajectory_records_each_poses_readings():
    program = parse(
        "WHILE NOT NEAR_GOAL 0.1 DO { IF BLOCKED_AHEAD 0.15 { TURN 0.5 } ELSE { "
        "IF BLOCKED_LEFT 0.2 { TURN -0.3 } ELSE { MOVE 0.1 } } }"
    )
    env = ArenaEnv(obs_mode="vector")
    traj = rollout(program, env, goal=(1.0, 1.0), start=(0.1, 0.5, 0.0))
    assert traj.rays.shape == (traj.poses.shape[0], 3)
    assert traj.rays[0, 0] == pytest.approx(0.3)  # the block's face, 0.3 ahead of the start
    for pose, rays in zip(traj.poses, traj.rays, strict=True):
        want = [env.layout.probe_distance(*pose, probe) for probe in range(3)]
        assert rays == pytest.approx(want, abs=1e-9)


def test_an_arena_without_its_rangefinders_is_refused_naming_what_is_missing():
    spec = load_spec()
    spec.delete(spec.sensor("ray_left"))
    with pytest.raises(ArenaFileError, match="old.xml: missing element the arena needs.*ray_left"):
        compile_spec(spec, "old.xml")
    spec = load_spec()
    spec.sensor("ray_right").objname = "probe_left"
    with pytest.raises(ArenaFileError, match="'ray_right' must be a rangefinder at 'probe_right'"):
        compile_spec(spec, "crossed.xml")


def test_probe_sites_pointing_elsewhere_a_cutoff_or_an_invisible_wall_are_refused():
    spec = load_spec()
    spec.site("probe_left").alt.zaxis = spec.site("probe_right").alt.zaxis  # two to the right
    with pytest.raises(ArenaFileError, match=r"point at 0.0, -30.0, -30.0 degrees"):
        compile_spec(spec, "swapped.xml")
    spec = load_spec()
    spec.sensor("ray_ahead").cutoff = 0.5
    with pytest.raises(ArenaFileError, match="'ray_ahead' must have no cutoff"):
        compile_spec(spec, "cut.xml")
    spec = load_spec()
    spec.geom(WALLS[1]).rgba = [0.5, 0.5, 0.5, 0.0]
    with pytest.raises(ArenaFileError, match=f"'{WALLS[1]}' is invisible"):
        compile_spec(spec, "glass.xml")


def test_a_ray_meeting_nothing_reads_infinite_is_false_and_says_so():
    env = ArenaEnv(obs_mode="vector")
    env.reset(seed=0)
    env.probe_reading(0)  # the sensors at the pose, then a rangefinder that met nothing (-1)
    env.data.sensordata[env.arena.sensor_probes[0]] = -1.0
    assert env.probe_reading(0) == math.inf and env.probe_reading(1) < math.inf
    program = parse("IF BLOCKED_AHEAD 0.3 { TURN 0.5 } ELSE { MOVE 0.1 }")
    result = run_program(program, env, InterpreterConfig(mode="once", explain=True))
    (because,) = result.trace[0].because
    assert not because.outcome and result.trace[0].action.kind is Tok.MOVE
    assert because.explain() == "BLOCKED_AHEAD 0.300: ray hits nothing (false)"
    steps = SimpleNamespace(rewards=[0.0], reward_parts={}, poses=np.zeros((2, 3)))
    assert trace_json(result.trace[0], steps, 0)["because"][0]["value"] is None  # JSON has no inf
