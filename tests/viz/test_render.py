"""Video rendering replays a stored trajectory: frame count, motion, captions, file formats."""

from __future__ import annotations

import math
from dataclasses import replace

import imageio.v3 as iio
import numpy as np
import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout
from leaps_mj.viz.render import (
    TRAIL_TOLERANCE,
    RenderConfig,
    expected_frames,
    frame_poses,
    trails,
    write_still,
    write_video,
)

PROGRAM = parse("TURN 0.4; MOVE 0.3; TURN -0.8; MOVE 0.2")


@pytest.fixture(scope="module")
def traj():
    env = ArenaEnv(obs_mode="vector", record_substeps=True)
    return rollout(PROGRAM, env, start=(0.2, 0.2, 0.0), goal=(1.0, 1.0), explain=True)


def test_frames_follow_the_substeps(traj):
    poses, steps = frame_poses(traj, 8)
    assert len(poses) == 1 + 8 * traj.steps
    assert list(steps[:9]) == [-1] + [0] * 8
    np.testing.assert_allclose(poses[8], traj.poses[1])
    np.testing.assert_allclose(poses[-1], traj.poses[-1])
    # Mid-MOVE frames lie between the MOVE's ends.
    mid = poses[8 + 4]
    assert traj.poses[1][0] < mid[0] < traj.poses[2][0]


def _off_trail(point, trail) -> float:
    a, b = trail[:, 0], trail[:, 1]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", point - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.min(np.linalg.norm(point - (a + t[:, None] * ab), axis=1)))


def test_the_trail_follows_the_path_so_far_with_a_segment_a_straight_step():
    env = ArenaEnv(obs_mode="vector", record_substeps=True)
    # The last MOVE runs into the wall at x = 1: contact stops it and pushes it off its line.
    program = parse("MOVE 0.3; TURN 0.5; MOVE 0.3; TURN -1; MOVE 0.35")
    t = rollout(program, env, start=(0.15, 0.15, 0.0))
    assert t.poses[-1][0] < 0.99
    poses, _ = frame_poses(t, 8)
    drawn = list(trails(poses, 8))
    assert len(drawn) == len(poses) and len(drawn[0]) == 0
    for k in range(1, len(poses)):
        # Every point the agent has passed lies on the trail, and the trail ends where it is.
        for p in poses[: k + 1, :2]:
            assert _off_trail(p, drawn[k]) <= TRAIL_TOLERANCE
        assert np.allclose(drawn[k][-1, 1], poses[k, :2])
    # A straight step is one segment once it is done, a turn adds none, a bent one keeps its own.
    assert [len(drawn[8 * i]) for i in range(5)] == [0, 1, 1, 2, 2]
    assert len(drawn[4]) == 4 and len(drawn[12]) == 1
    assert len(drawn[40]) > 3


def test_mp4_has_the_expected_frames_and_they_move(traj, tmp_path):
    cfg = RenderConfig(size=128, caption_height=24, frames_per_step=4, hold_frames=2)
    path = write_video(traj, tmp_path / "run.mp4", cfg)
    frames = list(iio.imiter(path))
    assert len(frames) == expected_frames(traj, cfg) == 1 + 4 * 4 + 2
    assert frames[0].shape == (128 + 24, 128, 3)
    assert not np.array_equal(frames[0], frames[8])  # the agent moved
    diffs = [
        np.abs(a.astype(int) - b.astype(int)).mean()
        for a, b in zip(frames[:-1], frames[1:], strict=True)
    ]
    assert sum(d > 0.05 for d in diffs) >= 8
    assert not list(tmp_path.glob(".*tmp*"))  # written atomically


def test_gif_and_still(traj, tmp_path):
    cfg = RenderConfig(size=96, caption_height=0, frames_per_step=2, hold_frames=0)
    gif = write_video(traj, tmp_path / "run.gif", cfg)
    assert gif.stat().st_size > 0
    png = write_still(traj, tmp_path / "still.png", cfg)
    img = iio.imread(png)
    assert img.shape == (96, 96, 3)
    with pytest.raises(ValueError, match="must end in .mp4 or .gif"):
        write_video(traj, tmp_path / "run.avi", cfg)


def test_rendering_does_not_touch_the_env(tmp_path):
    """The renderer is handed the env's own arena (its model): it replays the trajectory in data
    of its own and leaves the env's state and model as they were."""
    env = ArenaEnv(obs_mode="vector", record_substeps=True)
    t = rollout(PROGRAM, env, start=(0.2, 0.2, math.pi / 2), goal=(0.0, 1.0))
    data_fields = ("qpos", "qvel", "mocap_pos", "ctrl", "xpos")
    model_fields = ("geom_pos", "geom_rgba", "geom_size", "site_pos", "body_pos")
    before = {f: getattr(env.data, f).copy() for f in data_fields}
    model_before = {f: getattr(env.model, f).copy() for f in model_fields}
    time_before = env.data.time
    cfg = RenderConfig(size=64, frames_per_step=1, hold_frames=0)
    write_video(t, tmp_path / "a.mp4", cfg, arena=env.arena)
    for f in data_fields:
        np.testing.assert_array_equal(getattr(env.data, f), before[f], err_msg=f)
    for f in model_fields:
        np.testing.assert_array_equal(getattr(env.model, f), model_before[f], err_msg=f)
    assert env.data.time == time_before
    # The env goes on exactly as an env that was never rendered from.
    twin = ArenaEnv(obs_mode="vector", record_substeps=True)
    t2 = rollout(PROGRAM, twin, start=(0.2, 0.2, math.pi / 2), goal=(0.0, 1.0))
    again = rollout(PROGRAM, env, start=(0.3, 0.7, 0.0), goal=(1.0, 0.0))
    twin_again = rollout(PROGRAM, twin, start=(0.3, 0.7, 0.0), goal=(1.0, 0.0))
    np.testing.assert_array_equal(t.poses, t2.poses)
    np.testing.assert_array_equal(again.poses, twin_again.poses)


def test_a_step_that_ends_where_it_began_draws_no_empty_segment():
    # Out and back along a line within the trail's tolerance: its own small segments stay.
    poses = np.array([[0.5, 0.5, 0.0], [0.50005, 0.5, 0.0], [0.5, 0.5, 0.0]])
    *_, last = trails(poses, 2)
    assert len(last) == 2 and all(not np.allclose(a, b) for a, b in last)


def test_frames_draw_the_probes_rays_to_what_they_meet():
    """From (0.2, 0.5) facing +x the ray ahead meets the block at x = 0.4: its colour lies on
    the line between, not past the block's face; without rays the same pixels are floor."""
    from leaps_mj.sim.arena import load_arena
    from leaps_mj.viz.render import RAY_RGBA, _Painter

    arena = load_arena()
    cfg = RenderConfig(size=256, caption_height=0)
    pose, empty = np.array([0.2, 0.5, 0.0]), np.empty((0, 2, 2))
    with_rays = _Painter(arena, cfg).frame(pose, (1.0, 1.0), empty, "")
    without = _Painter(arena, replace(cfg, rays=False)).frame(pose, (1.0, 1.0), empty, "")

    def pixel(x: float, y: float) -> np.ndarray:  # the top camera sees 1.1 units, centred
        col = int((x - 0.5) / 1.1 * 256 + 128)
        row = int((0.5 - y) / 1.1 * 256 + 128)
        return with_rays[row, col].astype(int), without[row, col].astype(int)

    ray = (255 * RAY_RGBA[:3]).astype(int)
    on, floor = pixel(0.3, 0.5)
    assert np.abs(on - ray).sum() < np.abs(floor - ray).sum() - 100  # the ray is drawn there
    assert np.array_equal(*pixel(0.3, 0.62))  # off the rays, the frames agree
