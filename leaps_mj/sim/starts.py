"""Episode starts and goals: sampling from an injected rng, and validation of given ones."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from leaps_mj.sim.geometry import Layout

Pose = tuple[float, float, float]
Goal = tuple[float, float]

NEAR_OBSTACLE_PROB = 0.3
"""Share of episodes that start near the obstacle (docs/task.md, starts)."""
NEAR_RING = (0.08, 0.15)
"""A near start's centre-to-surface distance to the obstacle lies in this ring."""
MIN_OBSTACLE_CLEARANCE = 0.08
"""Every sampled start keeps at least this distance from the obstacle surface: NEAR_OBSTACLE's
smallest threshold, so no program's first move is blind."""


def sample_goal(rng: np.random.Generator, layout: Layout, avoid: Pose | None = None) -> Goal:
    """A goal corner drawn uniformly from ``layout.goals``.

    Args:
        rng: The only source of randomness.
        layout: The arena geometry.
        avoid: A given start: corners whose goal region contains it are left out.
    """
    goals = layout.goals
    if avoid is not None:
        goals = tuple(g for g in goals if not layout.in_goal(avoid[0], avoid[1], g))
        if not goals:
            raise ValueError(f"start {avoid} lies in every goal region")
    return goals[int(rng.integers(len(goals)))]


def sample_start(
    rng: np.random.Generator,
    goal: Goal,
    layout: Layout,
    near_obstacle_prob: float = NEAR_OBSTACLE_PROB,
) -> Pose:
    """A start pose (x, y, theta) drawn from the arena's start distribution.

    theta is uniform in [-pi, pi]. With probability ``near_obstacle_prob`` the centre is uniform
    by area over the ring of centre-to-surface distances NEAR_RING around the obstacles,
    otherwise uniform over the arena; always at least MIN_OBSTACLE_CLEARANCE from every obstacle,
    clear of the walls and outside the goal region. Rejection sampling: the same rng state gives
    the same start, so an evaluation can give every program the same starts (common random
    numbers).
    """
    near = bool(layout.obstacles) and rng.random() < near_obstacle_prob
    r = layout.agent_radius
    lo_x, hi_x, lo_y, hi_y = layout.xmin + r, layout.xmax - r, layout.ymin + r, layout.ymax - r
    if near:
        ring_lo, ring_hi = NEAR_RING
        # Bounding box of every obstacle's ring, clipped to the arena.
        lo_x = max(lo_x, min(b.cx - b.hx for b in layout.obstacles) - ring_hi)
        hi_x = min(hi_x, max(b.cx + b.hx for b in layout.obstacles) + ring_hi)
        lo_y = max(lo_y, min(b.cy - b.hy for b in layout.obstacles) - ring_hi)
        hi_y = min(hi_y, max(b.cy + b.hy for b in layout.obstacles) + ring_hi)
    for _ in range(100_000):
        x = float(rng.uniform(lo_x, hi_x))
        y = float(rng.uniform(lo_y, hi_y))
        dist = layout.obstacle_distance(x, y)
        if dist < MIN_OBSTACLE_CLEARANCE or layout.in_goal(x, y, goal):
            continue
        if near and not (NEAR_RING[0] <= dist <= NEAR_RING[1]):
            continue
        theta = float(rng.uniform(-math.pi, math.pi))
        return (x, y, theta)
    raise RuntimeError("no valid start found in 100000 draws: the arena leaves no free space")


def check_goal(goal: Sequence[float], layout: Layout) -> Goal:
    """Validates a given goal point: two finite numbers inside the arena, not in the obstacle.

    Raises:
        ValueError: Naming the value and what is wrong with it.
    """
    g = _floats(goal, 2, "goal", "[gx, gy]")
    if not layout.in_arena(*g):
        raise ValueError(
            f"goal {g} is outside the arena [{layout.xmin}, {layout.xmax}] x "
            f"[{layout.ymin}, {layout.ymax}]"
        )
    if layout.obstacle_distance(*g) <= 0.0:
        raise ValueError(f"goal {g} is inside {_nearest_obstacle(layout, *g)}")
    return g


def check_start(start: Sequence[float], goal: Goal, layout: Layout) -> Pose:
    """Validates a given start pose; theta is wrapped into [-pi, pi].

    Raises:
        ValueError: When the start is outside the arena, its disc overlaps a wall or an obstacle,
            or its centre lies in the goal region; the message names the value.
    """
    x, y, theta = _floats(start, 3, "start", "[x, y, theta]")
    r = layout.agent_radius
    if not layout.in_arena(x, y):
        raise ValueError(f"start {(x, y, theta)} is outside the arena")
    if layout.border_distance(x, y) < r:
        raise ValueError(
            f"start {(x, y, theta)} is inside a wall: its centre must keep the agent radius {r} "
            f"from the border (distance {layout.border_distance(x, y):.4f})"
        )
    if layout.obstacle_distance(x, y) <= r:
        raise ValueError(
            f"start {(x, y, theta)} is inside {_nearest_obstacle(layout, x, y)}: its centre must "
            f"be more than the agent radius {r} from the obstacle surface "
            f"(distance {layout.obstacle_distance(x, y):.4f})"
        )
    if layout.in_goal(x, y, goal):
        raise ValueError(f"start {(x, y, theta)} is inside the goal region of {goal}")
    return (x, y, math.remainder(theta, math.tau))


def _nearest_obstacle(layout: Layout, x: float, y: float) -> str:
    """The obstacle nearest (x, y), as an arena file names it: ``the obstacle`` when there is
    one, else ``obstacles[k] (centre (cx, cy), size w x h)``."""
    if len(layout.obstacles) == 1:
        return "the obstacle"
    k = min(range(len(layout.obstacles)), key=lambda i: layout.obstacles[i].distance(x, y))
    b = layout.obstacles[k]
    return f"obstacles[{k}] (centre ({b.cx:g}, {b.cy:g}), size {2 * b.hx:g} x {2 * b.hy:g})"


def _floats(values: Sequence[float], n: int, name: str, form: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be {form}, got {values!r}") from err
    if len(out) != n:
        raise ValueError(f"{name} must be {form}, got {values!r}")
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be finite, got {values!r}")
    return out
