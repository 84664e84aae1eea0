"""The arena's plane geometry: obstacle boxes, the layout of walls and goals, and distances."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Box:
    """An axis-aligned obstacle in the plane: centre (cx, cy), half-sizes (hx, hy)."""

    cx: float
    cy: float
    hx: float
    hy: float

    def distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the box's surface; 0 inside."""
        dx = abs(x - self.cx) - self.hx
        dy = abs(y - self.cy) - self.hy
        if dx <= 0.0 and dy <= 0.0:
            return 0.0
        return math.hypot(max(dx, 0.0), max(dy, 0.0))


@dataclass(frozen=True)
class Layout:
    """The arena's geometry in the plane, as the compiled model holds it (arena.xml is the source).

    Attributes:
        xmin, xmax, ymin, ymax: The walls' inner faces (the unit square in the base arena).
        obstacles: The obstacle boxes (geoms of the ``obstacles`` body).
        goals: The goal corners (sites of the ``goals`` body), drawn from when no goal is fixed.
        goal_half_size: Half-size of a goal region: reached when abs(x - gx) and abs(y - gy) are
            both below it.
        agent_radius: Radius of the agent's disc.
        probe_angles: The probes' rays (ahead, left, right) as angles from the heading (rad),
            read from the rangefinders' sites.
    """

    xmin: float
    xmax: float
    ymin: float
    ymax: float
    obstacles: tuple[Box, ...]
    goals: tuple[tuple[float, float], ...]
    goal_half_size: float
    agent_radius: float
    probe_angles: tuple[float, float, float]

    def obstacle_distance(self, x: float, y: float) -> float:
        """Distance from (x, y) to the nearest obstacle surface; 0 inside one (NEAR_OBSTACLE)."""
        return min((b.distance(x, y) for b in self.obstacles), default=math.inf)

    def border_distance(self, x: float, y: float) -> float:
        """Perpendicular distance from (x, y) to the nearest wall face (NEAR_BORDER)."""
        return max(min(x - self.xmin, self.xmax - x, y - self.ymin, self.ymax - y), 0.0)

    def in_goal(self, x: float, y: float, goal: tuple[float, float]) -> bool:
        """Whether (x, y) lies in the goal region around ``goal``."""
        h = self.goal_half_size
        return abs(x - goal[0]) < h and abs(y - goal[1]) < h

    def in_arena(self, x: float, y: float) -> bool:
        return self.xmin <= x <= self.xmax and self.ymin <= y <= self.ymax

    def probe_distance(self, x: float, y: float, yaw: float, probe: int) -> float:
        """Distance from (x, y) along probe ``probe``'s ray (0 ahead, 1 left, 2 right, at
        ``probe_angles`` from the heading ``yaw``) to the first wall or obstacle surface; inf
        when it meets none (BLOCKED_AHEAD, _LEFT, _RIGHT). MuJoCo's rangefinder to ~1e-15."""
        a = yaw + self.probe_angles[probe]
        ux, uy = math.cos(a), math.sin(a)
        best = ray_walls(x, y, ux, uy, self.xmin, self.xmax, self.ymin, self.ymax)
        for b in self.obstacles:
            t = ray_box(x, y, ux, uy, (b.cx, b.cy, b.hx, b.hy))
            if t < best:
                best = t
        return best


def goal_distance(x: float, y: float, goal: tuple[float, float]) -> float:
    """Euclidean distance from the centre to the goal point (NEAR_GOAL)."""
    return math.hypot(goal[0] - x, goal[1] - y)


def facing_error(x: float, y: float, theta: float, goal: tuple[float, float]) -> float:
    """Absolute angle in [0, pi] between the heading and the direction to the goal (FACING_GOAL)."""
    return abs(math.remainder(math.atan2(goal[1] - y, goal[0] - x) - theta, math.tau))


RAY_MIN = 1e-15
"""A ray component smaller than this meets no face across it (MuJoCo's mjMINVAL)."""


def ray_box(px: float, py: float, ux: float, uy: float, box: tuple) -> float:
    """Distance along the unit ray (ux, uy) from (px, py) to the surface of the box (cx, cy,
    hx, hy); inf when it misses. MuJoCo's ray_box in the plane, operation for operation: each
    face the ray can cross, the crossing kept when it lies within the face."""
    cx, cy, hx, hy = box
    lx, ly = px - cx, py - cy
    best = math.inf
    for p, v, h, q, w, k in ((lx, ux, hx, ly, uy, hy), (ly, uy, hy, lx, ux, hx)):
        if abs(v) > RAY_MIN:
            for side in (-1.0, 1.0):
                sol = (side * h - p) / v
                if sol >= 0.0 and abs(q + sol * w) <= k and sol < best:
                    best = sol
    return best


def ray_walls(
    px: float, py: float, ux: float, uy: float, xmin: float, xmax: float, ymin: float, ymax: float
) -> float:
    """Distance along the unit ray (ux, uy) from (px, py), inside the walls, to their inner
    faces; inf for a ray along no axis it could meet (none, inside four walls)."""
    best = math.inf
    if ux > RAY_MIN:
        best = (xmax - px) / ux
    elif ux < -RAY_MIN:
        best = (xmin - px) / ux
    if uy > RAY_MIN:
        t = (ymax - py) / uy
        if t < best:
            best = t
    elif uy < -RAY_MIN:
        t = (ymin - py) / uy
        if t < best:
            best = t
    return best
