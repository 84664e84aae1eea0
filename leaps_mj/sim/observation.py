"""Observations of the arena: the 16 x 32 x 32 grid and the compact vector (docs/task.md)."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from leaps_mj.sim.geometry import Layout, facing_error, goal_distance

GRID_CHANNELS, GRID_SIZE = 16, 32
GRID_SHAPE = (GRID_CHANNELS, GRID_SIZE, GRID_SIZE)  # (channels, height, width)
VECTOR_SIZE = 10
OBS_MODES = ("grid", "vector")

# Scales that bring the distance features into [0, 1] in the base arena (values are clipped).
GOAL_DISTANCE_SCALE = math.sqrt(2.0)
OBSTACLE_DISTANCE_SCALE = 0.6
BORDER_DISTANCE_SCALE = 0.5


def features(
    layout: Layout, pose: tuple[float, float, float], goal: tuple[float, float]
) -> tuple[float, float, float, float]:
    """Channels 6-9: goal distance, goal alignment, obstacle distance, border distance in [0, 1]."""
    x, y, theta = pose
    return (
        min(goal_distance(x, y, goal) / GOAL_DISTANCE_SCALE, 1.0),
        (1.0 + math.cos(facing_error(x, y, theta, goal))) / 2.0,
        min(layout.obstacle_distance(x, y) / OBSTACLE_DISTANCE_SCALE, 1.0),
        min(layout.border_distance(x, y) / BORDER_DISTANCE_SCALE, 1.0),
    )


class ObservationBuilder:
    """Builds observations on demand; nothing is computed unless an observation is asked for.

    Grid cells are marked by their centres: row 0 is the top (y near 1, as the top camera sees
    it), column 0 is x near 0.
    """

    def __init__(self, layout: Layout):
        self.layout = layout
        centres = (np.arange(GRID_SIZE) + 0.5) / GRID_SIZE
        self._cx = layout.xmin + (layout.xmax - layout.xmin) * centres  # (w,)
        self._cy = layout.ymax - (layout.ymax - layout.ymin) * centres  # (h,) row 0 on top
        inside = np.zeros((GRID_SIZE, GRID_SIZE), dtype=bool)
        for b in layout.obstacles:
            inside |= (np.abs(self._cy[:, None] - b.cy) < b.hy) & (
                np.abs(self._cx[None, :] - b.cx) < b.hx
            )
        self._obstacle_plane = inside.astype(np.float32)  # (h, w)
        self._goal_key: tuple[float, float] | None = None
        self._template = np.zeros(GRID_SHAPE, np.float32)  # the goal-dependent static channels
        self._template[5] = self._obstacle_plane

    def goal_plane(self, goal: tuple[float, float]) -> np.ndarray:
        """(h, w) marker of the cells whose centre lies in the goal region."""
        h = self.layout.goal_half_size
        return (
            (np.abs(self._cy[:, None] - goal[1]) < h) & (np.abs(self._cx[None, :] - goal[0]) < h)
        ).astype(np.float32)

    def grid(self, pose: tuple[float, float, float], goal: tuple[float, float]) -> np.ndarray:
        """The (16, 32, 32) float32 grid: planes of x, y, cos theta, sin theta (0-3), goal and
        obstacle markers (4, 5), goal distance, goal alignment, obstacle and border distance
        (6-9, see :func:`features`); 10-15 zero."""
        if goal != self._goal_key:  # the markers are cached per goal
            self._template[4] = self.goal_plane(goal)
            self._goal_key = goal
        x, y, theta = pose
        obs = self._template.copy()
        planes = (_unit(x), _unit(y), math.cos(theta), math.sin(theta))
        for c, value in enumerate(planes):
            obs[c].fill(value)
        for c, value in enumerate(features(self.layout, pose, goal), start=6):
            obs[c].fill(value)
        return obs

    def vector(self, pose: tuple[float, float, float], goal: tuple[float, float]) -> np.ndarray:
        """[x, y, cos theta, sin theta, gx, gy, channels 6-9] as float32."""
        x, y, theta = pose
        return np.array(
            (_unit(x), _unit(y), math.cos(theta), math.sin(theta), goal[0], goal[1])
            + features(self.layout, pose, goal),
            dtype=np.float32,
        )

    def space(self, mode: str) -> spaces.Box:
        """The observation space of ``mode`` ("grid" or "vector")."""
        if mode == "vector":
            low = np.array([0, 0, -1, -1, 0, 0, 0, 0, 0, 0], np.float32)
            return spaces.Box(low, np.ones(VECTOR_SIZE, np.float32), dtype=np.float32)
        if mode == "grid":
            low = np.zeros(GRID_SHAPE, np.float32)
            low[2:4] = -1.0
            high = np.ones(GRID_SHAPE, np.float32)
            return spaces.Box(low, high, dtype=np.float32)
        raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {mode!r}")


def _unit(v: float) -> float:
    # A centre pressed into a wall can sit a hair outside [0, 1]; keep the observation in bounds.
    return min(max(v, 0.0), 1.0)
