"""Hypothesis strategies for programs and a kinematic fake world (no MuJoCo) for DSL tests."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.tokens import CONDITIONS, PARAM_RANGES, PROBES, Tok
from leaps_mj.sim.geometry import ray_walls


def param(tok: Tok) -> st.SearchStrategy[float]:
    """Parameters at the printed precision (three decimals), inside the bounds."""
    rng = PARAM_RANGES[tok]
    return st.integers(round(rng.lo * 1000), round(rng.hi * 1000)).map(lambda k: k / 1000)


actions = st.sampled_from([Tok.MOVE, Tok.TURN]).flatmap(
    lambda t: param(t).map(lambda p: Action(t, p))
)
conds = st.sampled_from(sorted(CONDITIONS)).flatmap(
    lambda t: st.tuples(param(t), st.integers(0, 3)).map(lambda pn: Cond(t, pn[0], pn[1]))
)


def _compound(children: st.SearchStrategy) -> st.SearchStrategy:
    block = st.lists(children, max_size=4).map(tuple)
    return st.one_of(
        st.builds(While, conds, block),
        st.builds(If, conds, block, st.none() | block),
    )


stmts = st.recursive(actions, _compound, max_leaves=12)
programs = st.lists(stmts, max_size=6).map(lambda b: Program(tuple(b)))


class FakeWorld:
    """A kinematic unicycle on an open plane with a goal: the interpreter's World, no physics.

    ``obstacle`` is a point whose distance stands in for the obstacle surface; the border is the
    unit square's (nothing stops the agent at it). Episodes end at the goal or after ``limit``.
    """

    def __init__(self, x=0.2, y=0.2, theta=0.0, goal=(0.9, 0.9), limit=50, stop_at_goal=True):
        self.x, self.y, self.theta = x, y, theta
        self.goal = goal
        self.limit = limit
        self.stop_at_goal = stop_at_goal
        self.steps = 0
        self.poses = [(x, y, theta)]
        self.measured: list[Tok] = []

    def measure(self, kind: Tok) -> float:
        self.measured.append(kind)
        gx, gy = self.goal
        if kind == Tok.NEAR_GOAL:
            return math.hypot(gx - self.x, gy - self.y)
        if kind == Tok.FACING_GOAL:
            ang = math.atan2(gy - self.y, gx - self.x) - self.theta
            return abs(math.atan2(math.sin(ang), math.cos(ang)))
        if kind == Tok.NEAR_OBSTACLE:
            return max(0.0, math.hypot(0.5 - self.x, 0.5 - self.y) - 0.1)
        if kind in PROBES:  # a ray to the unit square's sides, ahead and 30 degrees to each side
            a = self.theta + (0.0, math.pi / 6, -math.pi / 6)[PROBES.index(kind)]
            return ray_walls(self.x, self.y, math.cos(a), math.sin(a), 0.0, 1.0, 0.0, 1.0)
        return min(self.x, self.y, 1 - self.x, 1 - self.y)

    def primitive(self, move: float, turn: float) -> bool:
        self.theta = math.atan2(math.sin(self.theta + turn), math.cos(self.theta + turn))
        self.x += move * math.cos(self.theta)
        self.y += move * math.sin(self.theta)
        self.steps += 1
        self.poses.append((self.x, self.y, self.theta))
        at_goal = abs(self.x - self.goal[0]) < 0.1 and abs(self.y - self.goal[1]) < 0.1
        return (self.stop_at_goal and at_goal) or self.steps >= self.limit
