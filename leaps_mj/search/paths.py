"""Shortest collision-free path of the disc agent to a goal region, for any box obstacles.

The disc's centre moves in the free space: the floor shrunk by the agent's radius minus every
obstacle grown by it (shapely's buffer, its round corners as polygons that contain the true arcs).
Shortest paths in a polygonal domain bend only at the domain's vertices, so they run on the
visibility graph (networkx) between those vertices; the goal region is a sink joined to every
vertex that sees its nearest point of it. The graph and the distances from each vertex to the
goal are built once per (layout, goal) and cached, so a query costs one visibility sweep from the
start.
"""

from __future__ import annotations

import functools
import math

import networkx as nx
import numpy as np
import shapely

from leaps_mj.sim.freespace import free_space, goal_box
from leaps_mj.sim.geometry import Layout

__all__ = ["free_space", "goal_box", "path_map", "shortest_path_length"]

EPS = 1e-9
"""Slack of the visibility test: a segment along a face of the free space counts as inside."""


class PathMap:
    """The free space of one layout and the visibility graph of its vertices."""

    def __init__(self, layout: Layout):
        self.free = free_space(layout)
        self.inside = self.free.buffer(EPS)
        shapely.prepare(self.inside)
        self.nodes = self._vertices()

    @functools.cached_property
    def graph(self) -> nx.Graph:
        """The visibility graph, built when a path first needs it: whether a start sees the
        goal region (:meth:`clear`, the training draws' blocked test) takes the free space
        alone, ~15x less than the graph of a layout with four boxes."""
        graph = nx.Graph()
        graph.add_nodes_from(range(len(self.nodes)))
        i, j = np.triu_indices(len(self.nodes), k=1)
        seen = self.sees(self.nodes[i], self.nodes[j])
        for a, b in zip(i[seen], j[seen], strict=True):
            graph.add_edge(int(a), int(b), weight=float(np.hypot(*(self.nodes[a] - self.nodes[b]))))
        return graph

    def _vertices(self) -> np.ndarray:
        polys = getattr(self.free, "geoms", [self.free])
        rings = [ring for p in polys for ring in (p.exterior, *p.interiors)]
        pts = np.concatenate([np.asarray(ring.coords)[:-1] for ring in rings]) if rings else []
        return np.unique(np.round(np.asarray(pts, float).reshape(-1, 2), 12), axis=0)

    def sees(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether each segment a[k]-b[k] stays in the free space (touching its faces is fine)."""
        a, b = np.atleast_2d(a), np.atleast_2d(b)
        if len(a) == 0:
            return np.zeros(0, bool)
        lines = shapely.linestrings(np.stack([a, b], axis=1))
        return shapely.covers(self.inside, lines)

    @functools.lru_cache(maxsize=64)  # noqa: B019 - one map per layout, few goals each
    def to_goal(self, box: tuple[float, float, float, float]) -> np.ndarray:
        """Shortest distance from every vertex to the goal box (inf where none)."""
        lo, hi = np.array(box[:2]), np.array(box[2:])
        near = np.clip(self.nodes, lo, hi)
        direct = self.sees(self.nodes, near)
        g = self.graph.copy()
        sink = len(self.nodes)
        for k in np.flatnonzero(direct):
            g.add_edge(int(k), sink, weight=float(np.hypot(*(self.nodes[k] - near[k]))))
        if sink not in g:  # no vertex sees the region: nothing reaches it
            return np.full(len(self.nodes), math.inf)
        dist = nx.single_source_dijkstra_path_length(g, sink, weight="weight")
        return np.array([dist.get(k, math.inf) for k in range(len(self.nodes))])

    @staticmethod
    def _segment(start: tuple[float, float], goal: tuple[float, float], layout: Layout) -> tuple:
        """The goal box, ``start`` and its nearest point of the box."""
        box = goal_box(goal, layout)
        s = np.asarray(start, float)
        return box, s, np.clip(s, box[:2], box[2:])

    def clear(self, start: tuple[float, float], goal: tuple[float, float], layout: Layout) -> bool:
        """Whether the straight segment from ``start`` to its nearest point of the goal region
        stays in the free space: then it is the shortest path (:meth:`shortest` returns its
        length), else every path is longer."""
        _, s, q = self._segment(start, goal, layout)
        return bool(self.sees(s, q)[0])

    def shortest(
        self, start: tuple[float, float], goal: tuple[float, float], layout: Layout
    ) -> float:
        box, s, q = self._segment(start, goal, layout)
        if self.sees(s, q)[0]:
            return float(np.hypot(*(q - s)))
        h = self.to_goal(box)
        ok = self.sees(np.broadcast_to(s, self.nodes.shape), self.nodes) & np.isfinite(h)
        if not ok.any():
            return math.inf
        return float((np.hypot(*(self.nodes[ok] - s).T) + h[ok]).min())


@functools.lru_cache(maxsize=256)
def path_map(layout: Layout) -> PathMap:
    return PathMap(layout)


def shortest_path_length(
    start: tuple[float, float], goal: tuple[float, float], layout: Layout
) -> float:
    """Length of the shortest collision-free path of the disc's centre from ``start`` to the
    goal region of ``goal`` (inf when the obstacles wall it off)."""
    return path_map(layout).shortest(tuple(start[:2]), tuple(goal), layout)
