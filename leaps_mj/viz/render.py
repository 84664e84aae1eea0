"""Renders a recorded trajectory to frames and video (EGL offscreen, top camera, trail, caption)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from leaps_mj.sim.arena import Arena, load_arena
from leaps_mj.sim.rollout import Trajectory


@dataclass(frozen=True)
class RenderConfig:
    """How a trajectory becomes frames."""

    size: int = 384
    """Side of the square arena view in pixels (even, at most the model's offscreen size)."""
    caption_height: int = 32
    """Pixels of the caption bar under the view (the statement that runs); 0 for none."""
    frames_per_step: int = 8
    """Frames per primitive, taken evenly from its recorded substeps, so motion looks smooth."""
    fps: int = 24
    trail_width: float = 0.005
    """Width of the drawn path in arena units."""
    hold_frames: int = 12
    """Extra copies of the last frame, so the end is visible before the video stops."""
    rays: bool = True
    """Draw the probes' rays, from the agent to what each rangefinder meets."""
    ray_width: float = 0.0025
    """Width of a drawn ray in arena units."""


TRAIL_RGBA = np.array([0.1, 0.3, 0.9, 0.9], np.float32)
RAY_RGBA = np.array([0.95, 0.7, 0.1, 0.8], np.float32)


def frame_poses(traj: Trajectory, frames_per_step: int) -> tuple[np.ndarray, np.ndarray]:
    """Poses to draw, one a frame, and the step each frame belongs to (-1 for the start frame).

    A step contributes ``frames_per_step`` poses sampled evenly from its recorded substeps (the
    last one is the step's end pose); without substeps, poses are interpolated along the
    unicycle's turn-then-move.
    """
    poses = [traj.poses[0]]
    steps = [-1]
    for i in range(traj.steps):
        sub = traj.substeps[i] if traj.substeps is not None else None
        if sub is None or len(sub) == 0:
            a, b = traj.poses[i], traj.poses[i + 1]
            sub = np.linspace(a, b, frames_per_step + 1)[1:]
        idx = np.linspace(0, len(sub) - 1, frames_per_step).round().astype(int)
        picked = np.asarray(sub)[idx]
        picked[-1] = traj.poses[i + 1]
        poses.extend(picked)
        steps.extend([i] * frames_per_step)
    return np.asarray(poses), np.asarray(steps)


TRAIL_TOLERANCE = 1e-4
"""Arena units (~0.03 px at the default size) a step's path may leave its chord and still be drawn
as one segment."""


def trails(poses: np.ndarray, frames_per_step: int) -> Iterator[np.ndarray]:
    """The path drawn at each frame of ``frame_poses``: segments (k x 2 x 2), those that move.

    A finished step whose path is straight (every frame's point within ``TRAIL_TOLERANCE`` of
    the chord from its start to its end) is drawn as that one segment, the step in progress
    frame by frame: a long run draws a few segments a step, not eight, which is most of a frame's
    rendering time (each one is a capsule in the scene).
    """
    ends = poses[:, :2]

    def moving(points: np.ndarray) -> np.ndarray:
        seg = np.stack([points[:-1], points[1:]], axis=1)
        return seg[~np.all(np.isclose(seg[:, 0], seg[:, 1]), axis=1)]

    done = np.empty((0, 2, 2))
    yield done
    f = frames_per_step
    for step in range((len(poses) - 1) // f):
        points = ends[step * f : (step + 1) * f + 1]
        seg = moving(points)
        # Frame j of the step (before its last) draws the step's moving segments among its first j.
        ran = np.cumsum(~np.all(np.isclose(points[:-1], points[1:]), axis=1))
        for j in range(1, f):
            yield np.concatenate([done, seg[: ran[j - 1]]])
        chord = moving(points[[0, -1]])  # empty when the step ends where it began
        if len(chord) and _off_chord(points, points[0], points[-1]) <= TRAIL_TOLERANCE:
            seg = chord
        done = np.concatenate([done, seg])
        yield done


def _off_chord(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Greatest distance of ``points`` from the segment a-b."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-300), 0.0, 1.0)
    return float(np.max(np.linalg.norm(points - (a + t[:, None] * ab), axis=1)))


class _Painter:
    """Holds the renderer and data for one arena; draws one frame per pose."""

    def __init__(self, arena: Arena, cfg: RenderConfig):
        m = arena.model
        size = min(cfg.size, m.vis.global_.offwidth, m.vis.global_.offheight) // 2 * 2
        self.arena = arena
        self.cfg = cfg
        self.data = arena.make_data()
        self.renderer = mujoco.Renderer(m, size, size)
        self.option = arena.scene_option()
        self.font = ImageFont.load_default(size=max(10, cfg.caption_height // 2))

    def close(self) -> None:
        self.renderer.close()

    def _segment(self, a, b, z: float, width: float, rgba: np.ndarray) -> None:
        """A capsule from a to b at height z added to the scene (none once it is full)."""
        scene = self.renderer.scene
        if scene.ngeom >= scene.maxgeom:
            return
        g = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            g, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba
        )
        mujoco.mjv_connector(
            g,
            mujoco.mjtGeom.mjGEOM_CAPSULE,
            width,
            np.array([a[0], a[1], z]),
            np.array([b[0], b[1], z]),
        )
        scene.ngeom += 1

    def frame(self, pose: np.ndarray, goal: tuple[float, float], trail: np.ndarray, caption: str):
        """Draws the arena at ``pose`` with the path so far: ``trail`` holds its segments (k x 2
        x 2, start and end points), degenerate ones already left out."""
        d = self.data
        d.qpos[:3] = pose
        d.mocap_pos[self.arena.goal_mocap, :2] = goal
        mujoco.mj_forward(self.arena.model, d)  # the rangefinders too, at this pose
        self.renderer.update_scene(d, camera=self.arena.camera, scene_option=self.option)
        z = 0.05  # above the walls, so the trail is never hidden
        for a, b in trail:
            self._segment(a, b, z, self.cfg.trail_width, TRAIL_RGBA)
        if self.cfg.rays:
            x, y, th = (float(v) for v in pose)
            rays = zip(self.arena.sensor_probes, self.arena.layout.probe_angles, strict=True)
            for adr, angle in rays:
                reach = float(d.sensordata[adr])
                if reach > 0.0:  # -1: the ray meets nothing
                    end = (x + reach * np.cos(th + angle), y + reach * np.sin(th + angle))
                    self._segment((x, y), end, z, self.cfg.ray_width, RAY_RGBA)
        view = self.renderer.render()
        if self.cfg.caption_height <= 0:
            return view
        h = self.cfg.caption_height // 2 * 2
        img = Image.new("RGB", (view.shape[1], view.shape[0] + h), (20, 20, 24))
        img.paste(Image.fromarray(view), (0, 0))
        ImageDraw.Draw(img).text(
            (8, view.shape[0] + h // 4), caption, fill=(240, 240, 240), font=self.font
        )
        return np.asarray(img)


def _caption(traj: Trajectory, step: int) -> str:
    if step < 0:
        return f"start  ({traj.start[0]:.2f}, {traj.start[1]:.2f})  goal {traj.goal}"
    text = f"step {step + 1}  {traj.statement(step)}"
    if step == traj.steps - 1:
        text += "  -> " + traj.outcome
    return text


def render_frames(
    traj: Trajectory, cfg: RenderConfig | None = None, arena: Arena | None = None
) -> Iterator[np.ndarray]:
    """Yields RGB frames (uint8, H x W x 3) replaying ``traj``; the env is not involved.
    ``arena`` defaults to the one the trajectory ran in."""
    cfg = cfg or RenderConfig()
    if arena is None:
        arena = traj.arena.arena() if traj.arena is not None else load_arena()
    painter = _Painter(arena, cfg)
    try:
        poses, steps = frame_poses(traj, cfg.frames_per_step)
        frame = None
        for trail, pose, step in zip(trails(poses, cfg.frames_per_step), poses, steps, strict=True):
            frame = painter.frame(pose, traj.goal, trail, _caption(traj, int(step)))
            yield frame
        for _ in range(cfg.hold_frames if frame is not None else 0):
            yield frame
    finally:
        painter.close()


def expected_frames(traj: Trajectory, cfg: RenderConfig | None = None) -> int:
    cfg = cfg or RenderConfig()
    return 1 + traj.steps * cfg.frames_per_step + cfg.hold_frames


def write_video(
    traj: Trajectory, path: str | Path, cfg: RenderConfig | None = None, arena: Arena | None = None
) -> Path:
    """Writes ``traj`` as .mp4 (libx264 via imageio-ffmpeg) or .gif; returns the path.

    The file appears complete or not at all: frames go to a temporary file that is renamed.
    """
    import imageio.v2 as imageio

    cfg = cfg or RenderConfig()
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"{path}: video must end in .mp4 or .gif, not {suffix or 'nothing'!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{suffix}")
    frames = render_frames(traj, cfg, arena)
    try:
        if suffix == ".mp4":
            writer = imageio.get_writer(
                tmp,
                fps=cfg.fps,
                codec="libx264",
                macro_block_size=1,
                quality=7,
                pixelformat="yuv420p",
            )
        else:
            writer = imageio.get_writer(tmp, mode="I", duration=1000 / cfg.fps, loop=0)
        try:
            for f in frames:
                writer.append_data(f)
        finally:
            writer.close()
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)
    return path


def write_still(
    traj: Trajectory, path: str | Path, cfg: RenderConfig | None = None, arena: Arena | None = None
) -> Path:
    """Writes the last frame of ``traj`` (the whole path drawn) as a PNG."""
    cfg = cfg or RenderConfig()
    *_, last = render_frames(traj, replace(cfg, hold_frames=0), arena)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    try:
        Image.fromarray(last).save(tmp, format="PNG")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(path)
    return path
