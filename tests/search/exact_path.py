"""The exact shortest path around ONE convex obstacle: the test oracle of leaps_mj.search.paths
(a tangent, a stretch of boundary sampled densely by arc length, a straight leg)."""

from __future__ import annotations

import math

import numpy as np


class RoundedBox:
    """An axis-aligned box grown by a radius (corners rounded): the obstacle in the disc's C-space.

    The boundary is sampled densely by arc length; paths built on it are exact up to O(h^2) in the
    sample spacing h (below 1e-7 at the default density), which is far below what a trajectory's
    length can resolve.
    """

    def __init__(self, lo: tuple[float, float], hi: tuple[float, float], radius: float, n=4096):
        self.lo = np.asarray(lo, float)
        self.hi = np.asarray(hi, float)
        self.radius = radius
        w, h = self.hi - self.lo
        perimeter = 2 * (w + h) + 2 * math.pi * radius
        s = np.arange(n) * (perimeter / n)
        self.points, self.normals = self._boundary(s)
        self.spacing = perimeter / n
        self.perimeter = perimeter

    def _boundary(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boundary points and outward normals at arc length s, counter-clockwise from the
        bottom of the right face."""
        (x0, y0), (x1, y1), r = self.lo, self.hi, self.radius
        w, h = x1 - x0, y1 - y0
        q = math.pi * r / 2
        # Pieces in order: right edge, top-right arc, top edge, top-left arc, left edge, ...
        pieces = [
            ("edge", (x1 + r, y0), (0.0, 1.0), h, (1.0, 0.0)),
            ("arc", (x1, y1), 0.0, q, None),
            ("edge", (x1, y1 + r), (-1.0, 0.0), w, (0.0, 1.0)),
            ("arc", (x0, y1), math.pi / 2, q, None),
            ("edge", (x0 - r, y1), (0.0, -1.0), h, (-1.0, 0.0)),
            ("arc", (x0, y0), math.pi, q, None),
            ("edge", (x0, y0 - r), (1.0, 0.0), w, (0.0, -1.0)),
            ("arc", (x1, y0), 1.5 * math.pi, q, None),
        ]
        pts = np.zeros((len(s), 2))
        nrm = np.zeros((len(s), 2))
        start = 0.0
        for kind, origin, a, length, normal in pieces:
            m = (s >= start) & (s < start + length)
            t = s[m] - start
            if kind == "edge":
                pts[m] = np.asarray(origin) + np.outer(t, a)
                nrm[m] = normal
            else:
                ang = a + t / r
                nrm[m] = np.stack([np.cos(ang), np.sin(ang)], axis=1)
                pts[m] = np.asarray(origin) + r * nrm[m]
            start += length
        return pts, nrm

    def segment_clear(self, p: np.ndarray, q: np.ndarray) -> bool:
        """True when the segment p-q stays out of the rounded box's interior (touching is fine)."""

        # Distance from the segment point at t to the core box is convex in t: golden section.
        def dist(t: float) -> float:
            x = p + t * (q - p)
            d = np.maximum(np.maximum(self.lo - x, x - self.hi), 0.0)
            return float(np.hypot(*d))

        a, b = 0.0, 1.0
        g = (math.sqrt(5) - 1) / 2
        for _ in range(80):
            c, d = b - g * (b - a), a + g * (b - a)
            if dist(c) < dist(d):
                b = d
            else:
                a = c
        return min(dist(a), dist(0.0), dist(1.0)) >= self.radius - 1e-9


def box_nearest(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Nearest points of the box [lo, hi] to the points x (n, 2)."""
    return np.clip(x, lo, hi)


def shortest_path_to_box(
    start: tuple[float, float],
    goal_lo: tuple[float, float],
    goal_hi: tuple[float, float],
    obstacle: RoundedBox,
) -> float:
    """Length of the shortest path from ``start`` to the box [goal_lo, goal_hi] around ``obstacle``.

    Around a convex obstacle the shortest path is straight, or a tangent from the start, a stretch
    of boundary, and a straight leg from the leaving point to its nearest point of the goal box.
    A boundary point P sees a point Q without crossing the obstacle iff (Q - P) . n(P) >= 0.
    """
    s = np.asarray(start, float)
    glo, ghi = np.asarray(goal_lo, float), np.asarray(goal_hi, float)
    q0 = box_nearest(s[None], glo, ghi)[0]
    if obstacle.segment_clear(s, q0):
        return float(np.hypot(*(q0 - s)))
    pts, nrm = obstacle.points, obstacle.normals
    # Points that see the start form one arc of the boundary; the taut path enters at one of its
    # two ends (the tangent points) and leaves at a point that sees its nearest goal point.
    entry_ok = np.einsum("ij,ij->i", s - pts, nrm) >= 0.0
    q = box_nearest(pts, glo, ghi)
    exit_ok = np.einsum("ij,ij->i", q - pts, nrm) >= 0.0
    exit_cost = np.where(exit_ok, np.hypot(*(q - pts).T), np.inf)
    best = np.inf
    for direction in (1, -1):  # counter-clockwise, clockwise
        ahead = np.roll(entry_ok, -direction)
        ends = np.flatnonzero(entry_ok & ~ahead)  # visible, next one along is not: the tangent
        if len(ends) == 0:
            continue
        b = int(ends[0])
        order = (b + direction * np.arange(len(pts))) % len(pts)
        walk = np.arange(len(pts)) * obstacle.spacing
        total = float(np.hypot(*(s - pts[b]))) + walk + exit_cost[order]
        best = min(best, float(total.min()))
    return best
