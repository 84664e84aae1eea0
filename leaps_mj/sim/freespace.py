"""The plane geometry the disc moves in: its free space and the goal region it can reach."""

from __future__ import annotations

import math

import shapely

from leaps_mj.sim.geometry import Layout

QUAD_SEGS = 8
"""Segments per quarter circle of a grown corner: a path is at most ~1e-4 longer than with true
arcs per grown corner it rounds (the polygon contains the arc; 6e-5 at most over 1,000 starts of
the base arena against the exact one-obstacle path)."""


def goal_box(goal: tuple[float, float], layout: Layout) -> tuple[float, float, float, float]:
    """The goal region as the centre can reach it: clipped one radius in from the walls."""
    r, h = layout.agent_radius, layout.goal_half_size
    return (
        max(goal[0] - h, layout.xmin + r),
        max(goal[1] - h, layout.ymin + r),
        min(goal[0] + h, layout.xmax - r),
        min(goal[1] + h, layout.ymax - r),
    )


def free_space(layout: Layout):
    """Where the disc's centre may be: the floor shrunk by the agent's radius minus every
    obstacle grown by it (a shapely Polygon or MultiPolygon; round corners as polygons that
    contain the arcs)."""
    r = layout.agent_radius
    room = shapely.box(layout.xmin + r, layout.ymin + r, layout.xmax - r, layout.ymax - r)
    grow = r / math.cos(math.pi / (4 * QUAD_SEGS))  # vertices outside: edges touch the arc
    grown = [
        shapely.box(b.cx - b.hx, b.cy - b.hy, b.cx + b.hx, b.cy + b.hy).buffer(
            grow, quad_segs=QUAD_SEGS
        )
        for b in layout.obstacles
    ]
    return room.difference(shapely.union_all(grown)) if grown else room
