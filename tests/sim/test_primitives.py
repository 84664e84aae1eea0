"""Primitives on MuJoCo: free-space accuracy, no tunneling, walls, recording changing nothing."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from leaps_mj.sim.arena import load_arena
from leaps_mj.sim.geometry import Box
from leaps_mj.sim.primitives import DriveConfig, execute_primitive
from leaps_mj.sim.variants import build_arena

GOAL = (1.0, 1.0)


def _data_at(arena, pose):
    d = arena.make_data()
    d.qpos[:] = pose
    mujoco.mj_forward(arena.model, d)
    return d


def _clear_path(lay, start, end, margin=0.005):
    """Whether the disc stays ``margin`` clear of walls and obstacles along the segment."""
    for s in np.linspace(0.0, 1.0, 50):
        x, y = start[0] + s * (end[0] - start[0]), start[1] + s * (end[1] - start[1])
        r = lay.agent_radius + margin
        if lay.obstacle_distance(x, y) < r or lay.border_distance(x, y) < r:
            return False
    return True


def _ideal(pose, move, turn):
    x, y, th = pose
    th = th + turn
    return (x + move * math.cos(th), y + move * math.sin(th), math.remainder(th, math.tau))


def test_free_space_lands_on_the_ideal_unicycle_pose():
    arena = load_arena()
    lay = arena.layout
    rng = np.random.default_rng(1)
    checked = 0
    while checked < 300:
        pose = (*rng.uniform(0.05, 0.95, 2), rng.uniform(-math.pi, math.pi))
        move, turn = rng.uniform(0.0, 0.35), rng.uniform(-1.0, 1.0)
        ideal = _ideal(pose, move, turn)
        if not _clear_path(lay, pose, ideal):
            continue
        out = execute_primitive(arena, _data_at(arena, pose), move, turn, GOAL)
        assert not (out.crashed or out.bounced)
        assert math.hypot(out.pose[0] - ideal[0], out.pose[1] - ideal[1]) < 1e-3
        assert abs(math.remainder(out.pose[2] - ideal[2], math.tau)) < 1e-3
        assert out.moved == pytest.approx(move, abs=1e-9)
        checked += 1


def test_move_through_the_obstacle_crashes_and_never_tunnels():
    """MOVE 0.35 aimed at the obstacle from every side: it crashes where it meets the surface."""
    arena = load_arena()
    lay = arena.layout
    rng = np.random.default_rng(2)
    for _ in range(150):
        # A start 0.03-0.3 from the surface, aimed at a point of the obstacle.
        while True:
            x, y = rng.uniform(0.05, 0.95, 2)
            if 0.03 <= lay.obstacle_distance(x, y) <= 0.3:
                break
        tx, ty = rng.uniform(0.42, 0.58, 2)
        th = math.atan2(ty - y, tx - x)
        reach = lay.obstacle_distance(x, y) - lay.agent_radius
        out = execute_primitive(arena, _data_at(arena, (x, y, th)), 0.35, 0.0, GOAL)
        if reach > 0.35:
            assert not out.crashed
            continue
        assert out.crashed and not out.success
        ex, ey, _ = out.pose
        # Stopped within one substep (0.01) of first touch, never deeper, never past the centre.
        assert lay.obstacle_distance(ex, ey) > lay.agent_radius - 0.0101
        assert math.hypot(ex - x, ey - y) < math.hypot(tx - x, ty - y)
        assert out.parts["reward/crash"] == -20.0


def test_faster_drive_still_does_not_tunnel():
    """Even 5x faster substeps (0.05 each, 2.5 radii) stop at the obstacle."""
    arena = load_arena()
    out = execute_primitive(
        arena, _data_at(arena, (0.2, 0.5, 0.0)), 0.35, 0.0, GOAL, DriveConfig(speed=5.0)
    )
    assert out.crashed and out.pose[0] < 0.4


def test_wall_stops_a_perpendicular_move():
    arena = load_arena()
    d = _data_at(arena, (0.1, 0.5, math.pi))
    out = execute_primitive(arena, d, 0.3, 0.0, GOAL)
    assert out.bounced and not out.crashed
    assert out.pose[0] == pytest.approx(0.02, abs=0.0101)
    assert out.pose[1] == pytest.approx(0.5, abs=1e-9)
    assert out.n_substeps < 30  # ended when the wall stopped it
    assert not d.qvel.any()  # the agent is left at rest


def test_wall_at_an_angle_makes_the_disc_slide_with_yaw_unchanged():
    arena = load_arena()
    th = math.radians(60)
    out = execute_primitive(arena, _data_at(arena, (0.5, 0.9, th)), 0.3, 0.0, GOAL)
    assert out.bounced
    assert out.pose[2] == pytest.approx(th, abs=1e-12)
    assert out.pose[1] == pytest.approx(0.98, abs=0.0101)  # pressed on the top wall
    # Free travel up to the wall, then the tangential share of the rest.
    to_wall = (0.98 - 0.9) / math.sin(th)
    expect_x = 0.5 + to_wall * math.cos(th) + (0.3 - to_wall) * math.cos(th)
    assert out.pose[0] == pytest.approx(expect_x, abs=0.011)


def test_turn_at_a_wall_and_moving_away_are_not_bounces():
    arena = load_arena()
    d = _data_at(arena, (0.1, 0.5, math.pi))
    assert execute_primitive(arena, d, 0.3, 0.0, GOAL).bounced  # now resting on the wall
    turn = execute_primitive(arena, d, 0.0, 1.0, GOAL)
    assert not turn.bounced and turn.parts["reward/idle"] == -0.1
    away = execute_primitive(arena, d, 0.2, math.pi - 1.0, GOAL)  # heading 0: straight off it
    assert not away.bounced and away.moved == pytest.approx(0.2, abs=1e-6)


def _random_episode(arena, seed, record=False):
    rng = np.random.default_rng(seed)
    lay = arena.layout
    while True:
        x, y = rng.uniform(0.03, 0.97, 2)
        if lay.obstacle_distance(x, y) > 0.03:
            break
    d = _data_at(arena, (x, y, rng.uniform(-math.pi, math.pi)))
    outs = []
    for _ in range(40):
        move, turn = rng.uniform(0.0, 0.35), rng.uniform(-1, 1)
        outs.append(execute_primitive(arena, d, move, turn, GOAL, record=record))
        if outs[-1].crashed:
            break
    return outs


@pytest.mark.parametrize(
    "arena",
    [
        load_arena(),
        build_arena(extra_obstacles=[Box(0.2, 0.8, 0.05, 0.1), Box(0.85, 0.2, 0.1, 0.03)]),
    ],
    ids=["base", "variant"],
)
def test_recording_substeps_changes_nothing(arena):
    """Recorded (every substep its own call) and plain episodes are bit-identical."""
    crashes = bounces = 0
    for seed in range(30):
        plain = _random_episode(arena, seed)
        recorded = _random_episode(arena, seed, record=True)
        assert len(plain) == len(recorded)
        for a, b in zip(plain, recorded, strict=True):
            assert a.substeps is None
            assert a == b._replace(substeps=None)
            assert b.substeps.shape == (b.n_substeps, 3)
            if b.n_substeps:
                assert tuple(b.substeps[-1]) == b.pose
        crashes += plain[-1].crashed
        bounces += sum(o.bounced for o in plain)
    assert crashes >= 5 and bounces >= 20, (crashes, bounces)  # they met walls and obstacles


def test_record_substeps_traces_the_motion():
    arena = load_arena()
    out = execute_primitive(arena, _data_at(arena, (0.2, 0.2, 0.0)), 0.1, 0.5, GOAL, record=True)
    assert out.substeps.shape == (5 + 10, 3)  # TURN 0.5: 5 substeps, MOVE 0.1: 10
    assert np.allclose(out.substeps[4], (0.2, 0.2, 0.5))  # turned first, in place
    steps = np.diff(out.substeps[5:, :2], axis=0)
    assert np.allclose(np.hypot(steps[:, 0], steps[:, 1]), 0.01)
