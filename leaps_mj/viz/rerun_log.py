"""Logs recorded trajectories to a Rerun recording (.rrd) for replay with `rerun FILE.rrd`."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from leaps_mj.sim.arena import load_arena
from leaps_mj.sim.geometry import Layout
from leaps_mj.sim.rollout import Trajectory

APP_ID = "leaps_mj"
TIMELINE = "step"

WALL_RGB = (90, 90, 100)
OBSTACLE_RGB = (190, 64, 51)
GOAL_RGB = (51, 179, 77)
AGENT_RGB = (38, 89, 217)
RAY_RGB = (230, 170, 20)
RAY_NAMES = ("ahead", "left", "right")
"""The probes' rays, in the order of the trajectory's ``rays`` (BLOCKED_AHEAD, _LEFT, _RIGHT)."""


def log_arena(rec: rr.RecordingStream, layout: Layout, goals: Sequence[tuple[float, float]]):
    """Static shapes: the walls' inner square, obstacles, and the goal regions."""
    rec.log(
        "arena/walls",
        rr.LineStrips2D(
            [
                [
                    (layout.xmin, layout.ymin),
                    (layout.xmax, layout.ymin),
                    (layout.xmax, layout.ymax),
                    (layout.xmin, layout.ymax),
                    (layout.xmin, layout.ymin),
                ]
            ],
            colors=[WALL_RGB],
            radii=[0.004],
        ),
        static=True,
    )
    rec.log(
        "arena/obstacles",
        rr.Boxes2D(
            centers=[(b.cx, b.cy) for b in layout.obstacles],
            half_sizes=[(b.hx, b.hy) for b in layout.obstacles],
            colors=[OBSTACLE_RGB] * len(layout.obstacles),
            labels=["obstacle"] * len(layout.obstacles),
        ),
        static=True,
    )
    g = layout.goal_half_size
    rec.log(
        "arena/goals",
        rr.Boxes2D(
            centers=list(goals),
            half_sizes=[(g, g)] * len(goals),
            colors=[GOAL_RGB] * len(goals),
            labels=[f"goal {x:g},{y:g}" for x, y in goals],
        ),
        static=True,
    )


def log_trajectory(rec: rr.RecordingStream, traj: Trajectory, prefix: str = "episode") -> None:
    """Logs one episode on the ``step`` timeline: agent, heading, trail, the probes' rays with
    their readings, rewards, statements."""
    r = 0.02
    rec.log(f"{prefix}/program", rr.TextDocument(traj.program), static=True)
    # The whole path once (substep poses when recorded); the trail at step i is a prefix of it.
    pieces = [traj.poses[:1, :2]]
    for k in range(traj.steps):
        sub = traj.substeps[k] if traj.substeps is not None else None
        pieces.append(
            np.asarray(sub)[:, :2]
            if sub is not None and len(sub)
            else traj.poses[k + 1 : k + 2, :2]
        )
    path = np.concatenate(pieces)
    ends = np.cumsum([len(p) for p in pieces])
    angles = (traj.arena.layout if traj.arena is not None else load_arena().layout).probe_angles
    total = 0.0
    for i, pose in enumerate(traj.poses):
        rec.set_time(TIMELINE, sequence=i)
        x, y, th = (float(v) for v in pose)
        rec.log(f"{prefix}/agent", rr.Points2D([(x, y)], radii=[r], colors=[AGENT_RGB]))
        rec.log(
            f"{prefix}/heading",
            rr.Arrows2D(
                origins=[(x, y)],
                vectors=[(0.06 * math.cos(th), 0.06 * math.sin(th))],
                colors=[AGENT_RGB],
            ),
        )
        trail = path[: ends[i]]
        if len(trail) > 1:
            rec.log(f"{prefix}/trail", rr.LineStrips2D([trail], colors=[AGENT_RGB], radii=[0.003]))
        if traj.rays is not None:
            _log_rays(rec, prefix, (x, y, th), traj.rays[i], angles)
        if i == 0:
            rec.log(
                f"{prefix}/events",
                rr.TextLog(f"start ({x:.3f}, {y:.3f}, {th:.3f}), goal {traj.goal}", level="INFO"),
            )
            continue
        k = i - 1
        total += float(traj.rewards[k])
        rec.log(f"{prefix}/return", rr.Scalars(total))
        for name, values in traj.reward_parts.items():
            rec.log(f"{prefix}/{name}", rr.Scalars(float(values[k])))
        text = f"step {i}: {traj.statement(k)}"
        if traj.trace is not None and traj.trace[k].because:
            text += "  because " + "; ".join(c.explain() for c in traj.trace[k].because)
        rec.log(f"{prefix}/statement", rr.TextLog(text, level="INFO"))
    if traj.steps:
        level = "INFO" if traj.success else "WARN"
        rec.log(
            f"{prefix}/events",
            rr.TextLog(
                f"{traj.outcome} after {traj.steps} steps, return {traj.episode_return:.3f}",
                level=level,
            ),
        )


def _log_rays(rec: rr.RecordingStream, prefix: str, pose, readings, angles) -> None:
    """The probes' rays (at ``angles`` from the heading) from the agent to what each meets,
    labelled with the distance, and the readings as scalars (a ray that meets nothing is drawn
    as a point and logs none)."""
    x, y, th = pose
    strips, labels = [], []
    for name, a, d in zip(RAY_NAMES, angles, readings, strict=True):
        d = float(d)
        end = (x, y) if math.isinf(d) else (x + d * math.cos(th + a), y + d * math.sin(th + a))
        strips.append([(x, y), end])
        labels.append(f"{name} {'none' if math.isinf(d) else f'{d:.3f}'}")
        if not math.isinf(d):
            rec.log(f"{prefix}/ray_{name}", rr.Scalars(d))
    rec.log(
        f"{prefix}/rays",
        rr.LineStrips2D(strips, colors=[RAY_RGB] * 3, radii=[0.002] * 3, labels=labels),
    )


def write_rrd(
    trajs: Sequence[Trajectory],
    path: str | Path,
    layout: Layout | None = None,
    recording_id: str | None = None,
) -> Path:
    """Writes every episode into one .rrd (``episode_0/...``, ``episode_1/...``); no viewer.
    ``layout`` defaults to the arena the first trajectory ran in.

    The file is written to a temporary name and renamed, so it appears complete or not at all.
    """
    if layout is None:
        first = trajs[0].arena if trajs else None
        layout = first.layout if first is not None else load_arena().layout
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
    try:
        rec.save(str(tmp))
        goals = sorted({tuple(t.goal) for t in trajs} | set(layout.goals))
        log_arena(rec, layout, goals)
        for n, traj in enumerate(trajs):
            log_trajectory(rec, traj, prefix=f"episode_{n}")
        rec.flush()
        rec.disconnect()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return path
