"""What probing with memory wins: a planner that reads only what a program reads.

.venv/bin/python scripts/research/probing_planner.py [--case extra] [--per-case N] [--seed S]

Every program found or written for the language stops near 92% on ``extra``, and a reading of
the free way ahead (``scripts/ahead_reading.py``) takes it to 98.7-100%. This script asks the
question in between: how much of ``extra`` can be won with the language's own four readings if a
policy also remembers them? A program remembers little: only where it is in its own text. This
planner, which is Python and not a program, remembers every reading and every primitive it ran.
It is judged on the same test episodes as ``leaps-mj generalise`` (MuJoCo, 50 primitives). What
it wins is a lower bound on what probing by moving can win with these readings, not an upper one.

What it reads, at each primitive: the four conditions' quantities, each clipped to the range of
its threshold (a program can tell values apart only inside that range): goal distance in
[0.10, 0.45], facing error in [0.30, 1.20] rad, obstacle distance in [0.08, 0.30], wall distance
in [0.08, 0.25]. What it knows besides: its own turns and moves, and the disc's radius.

How it plans (on a 0.02 grid in the frame of its start pose, which dead reckoning keeps):

- The goal: the grid points that every goal reading so far allows (distance and facing error
  from the pose where each was read).
- Free space: a reading ``d`` of the obstacle distance (or the wall's) says that nothing lies
  within ``d`` of where it was read. A MOVE is taken only if the disc it sweeps stays inside the
  union of these discs, so the planner never crashes while it knows where it is.
- Obstacles: each reading ``d`` under 0.30 says that some obstacle point lies on the circle of
  radius ``d``. The part of that circle outside every free disc is where that point can be. One
  unit of cost is spread over the part, so a part that later readings shrink grows dear.
- The cost-to-go from the goal's points over the grid (Dijkstra), with that cost added and a
  small one for every place already visited. Each primitive takes the certified step (a turn
  and the longest certified MOVE on that heading) that lowers the cost-to-go most per primitive.
- Walls stop or deflect the disc without ending the episode. A step that the wall readings do
  not certify is allowed at a small cost. After it, the planner knows its position only to
  within the step's length, and it widens what it knows by that much.

Its failures are timeouts, never crashes, on the episodes measured
(docs/experiments/generalisation.md, "What memory of the readings wins"). 250 episodes of
``extra`` take some 40 s on 2 cores.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from scipy.ndimage import binary_dilation, maximum_filter
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shared_failures import by_a_wall  # a script beside this one

# the commands' error boundary and argument checks: one line and exit 2 for bad input, 130 on
# Ctrl-C, the traceback for a bug
from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, int_in, seed_value
from leaps_mj.dsl.tokens import PARAM_RANGES, Tok
from leaps_mj.experiments.generalise import EnvCache
from leaps_mj.sim.cases import CASES, episodes
from leaps_mj.sim.env import MOVE_MAX, TURN_MAX

READINGS = (Tok.NEAR_GOAL, Tok.FACING_GOAL, Tok.NEAR_OBSTACLE, Tok.NEAR_BORDER)
RANGES = GOAL, FACE, OBST, WALL = tuple(PARAM_RANGES[t] for t in READINGS)
MOVE_MIN = 0.05
STEPS = (0.35, 0.30, 0.25, 0.20, 0.16, 0.12, 0.09, 0.07, 0.05)
"""The MOVE lengths tried on each heading, longest first."""
RES = 0.02
"""The grid's spacing."""


def read(world) -> tuple[float, float, float, float]:
    """The four readings, each clipped to its condition's threshold range: what a program can
    tell apart."""
    return tuple(
        min(max(world.measure(t), r.lo), r.hi) for t, r in zip(READINGS, RANGES, strict=True)
    )


def wrap(a: float) -> float:
    return math.remainder(a, math.tau)


class Planner:
    """One episode's memory and the choice of each primitive (see the module's docstring).

    Args:
        radius: The disc's radius.
        extent: How far from its start the planner may ever be (the floor's diagonal will do).
        obstacle_cost: The cost-to-go's weight of the obstacles' possible places.
        visit_cost: Its weight of the places already visited.
        wall_risk: The cost of a step the wall readings do not certify.
        keep: Such a step must leave at least this much of the obstacle reading.
        margin: Kept from the edge of the certified discs.
    """

    def __init__(
        self,
        radius: float,
        extent: float,
        obstacle_cost: float = 36.0,
        visit_cost: float = 0.05,
        wall_risk: float = 0.05,
        keep: float = 0.10,
        margin: float = 0.004,
    ):
        self.r, self.margin = radius, margin
        self.obstacle_cost, self.visit_cost, self.wall_risk, self.keep = (
            obstacle_cost,
            visit_cost,
            wall_risk,
            keep,
        )
        half = RES * math.ceil(extent / RES)
        self.n = n = int(round(2 * half / RES)) + 1
        self.half = half
        xs = -half + RES * np.arange(n)
        self.gx, self.gy = np.meshgrid(xs, xs, indexing="ij")
        idx = np.arange(n * n).reshape(n, n)
        ei, ej, ew = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):  # the 8-connected grid
            j0, j1 = max(0, -dj), n - max(0, dj)
            ei.append(idx[: n - di, j0:j1].ravel())
            ej.append(idx[di:, j0 + dj : j1 + dj].ravel())
            ew.append(np.full(ei[-1].size, RES * math.hypot(di, dj)))
        self.ei, self.ej, self.ew = np.concatenate(ei), np.concatenate(ej), np.concatenate(ew)
        self.reset()

    def reset(self) -> None:
        self.x = self.y = self.yaw = 0.0
        self.reads: list[tuple[float, ...]] = []
        """(x, y, goal, facing, obstacle, wall, position error) at every primitive."""
        self.goal_ok = np.ones((self.n, self.n), bool)
        self.pending: tuple[float, float, bool] | None = None
        self.risky = False

    # -- what it knows --------------------------------------------------------------------

    def observe(self, goal: float, facing: float, obstacle: float, wall: float) -> None:
        x, y = self.x, self.y
        self.reads.append((x, y, goal, facing, obstacle, wall, 0.0))
        dx, dy = self.gx - x, self.gy - y
        dist = np.hypot(dx, dy)
        tol = 0.6 * RES  # a goal point is a grid cell: the readings hold within its size
        ok = self.goal_ok & _within(dist, goal, GOAL, tol)
        ang = np.abs(np.remainder(np.arctan2(dy, dx) - self.yaw + math.pi, math.tau) - math.pi)
        ok &= _within(ang, facing, FACE, 0.01 + tol / np.maximum(dist, 1e-3))
        if not ok.any():  # rounding has emptied the set: start it again from this reading
            ok = _within(dist, goal, GOAL, 2.5 * RES)
        self.goal_ok = ok if ok.any() else np.ones_like(ok)

    def reach(self, yaws: np.ndarray, col: int) -> np.ndarray:
        """For each heading, how far the centre can go with the disc inside the free discs of
        column ``col`` of the readings (4: obstacles, 5: walls); -1 where not even here."""
        lo = (OBST if col == 4 else WALL).lo
        discs = np.array([(q[0], q[1], q[col] - q[6]) for q in self.reads if q[col] > lo])
        if discs.size == 0:
            return np.full(len(yaws), -1.0)
        pts = np.arange(0.0, MOVE_MAX + 1e-9, 0.004)
        qx = self.x + pts * np.cos(yaws)[:, None]
        qy = self.y + pts * np.sin(yaws)[:, None]
        d = np.hypot(qx[..., None] - discs[:, 0], qy[..., None] - discs[:, 1])
        bad = ~(d <= discs[:, 2] - self.r - self.margin).any(-1)
        first = np.where(bad.any(-1), bad.argmax(-1), pts.size)
        return np.where(first > 0, pts[np.maximum(first - 1, 0)], -1.0)

    def obstacle_places(self) -> np.ndarray:
        """One unit for each obstacle reading under its top, spread over the grid points where
        the obstacle point it saw can be."""
        dists = [np.hypot(self.gx - q[0], self.gy - q[1]) for q in self.reads]
        free = np.zeros((self.n, self.n), bool)
        for q, dist in zip(self.reads, dists, strict=True):
            if q[4] > OBST.lo:
                free |= dist < q[4] - q[6] - RES / 2
        mass = np.zeros((self.n, self.n))
        for q, dist in zip(self.reads, dists, strict=True):
            if q[4] >= OBST.hi:
                continue
            on = dist < OBST.lo + RES / 2 if q[4] <= OBST.lo else np.abs(dist - q[4]) < 0.75 * RES
            on &= ~free
            if on.any():
                mass[on] += 1.0 / on.sum()
        return mass

    def cost_to_go(self) -> np.ndarray:
        mass = self.obstacle_places()
        grown = maximum_filter(mass, size=2 * int((self.r + 0.03) / RES) + 1)  # the disc's room
        node = (1.0 + self.obstacle_cost * np.minimum(grown, 1.0)).ravel()
        w = self.ew * 0.5 * (node[self.ei] + node[self.ej])
        graph = csr_matrix((w, (self.ei, self.ej)), shape=(node.size, node.size))
        src = np.flatnonzero(self.goal_ok.ravel())
        if src.size > 400:
            src = src[:: src.size // 400 + 1]
        return dijkstra(graph, directed=False, indices=src, min_only=True).reshape(self.n, -1)

    def visits(self) -> np.ndarray:
        v = np.zeros((self.n, self.n))
        for x, y in {(round(q[0], 6), round(q[1], 6)) for q in self.reads}:
            v += np.hypot(self.gx - x, self.gy - y) < 2 * RES
        return v

    # -- what it does ---------------------------------------------------------------------

    def act(self, reading: tuple[float, float, float, float]) -> tuple[float, float]:
        """The next primitive (move, turn) after ``reading`` (from :func:`read`)."""
        self.observe(*reading)
        obstacle = reading[2]
        ctg = self.cost_to_go() + self.visit_cost * self.visits()

        def value(x: float, y: float) -> float:
            i = min(max(int(round((x + self.half) / RES)), 0), self.n - 1)
            j = min(max(int(round((y + self.half) / RES)), 0), self.n - 1)
            return ctg[i, j]

        # Every goal point still possible is one certified move away: go to their middle.
        gi = np.flatnonzero(self.goal_ok.ravel())
        gx, gy = self.gx.ravel()[gi], self.gy.ravel()[gi]
        cx, cy = gx.mean(), gy.mean()
        dist = math.hypot(cx - self.x, cy - self.y)
        if np.hypot(gx - cx, gy - cy).max() < 0.06 and dist < MOVE_MAX:
            yaw = math.atan2(cy - self.y, cx - self.x)
            a = wrap(yaw - self.yaw)
            s = max(dist, MOVE_MIN)
            if self.reach(np.array([yaw]), 4)[0] >= s - 1e-9:
                return (s, a) if abs(a) <= TURN_MAX else (0.0, math.copysign(TURN_MAX, a))

        if self.pending is not None:  # a turn of more than TURN_MAX, on its way
            target, move, risky = self.pending
            a = wrap(target - self.yaw)
            if abs(a) > TURN_MAX:
                return 0.0, math.copysign(TURN_MAX, a)
            self.pending, self.risky = None, risky
            return move, a

        here = value(self.x, self.y)
        turns = np.linspace(-math.pi, math.pi, 73)[:-1]
        if len(self.reads) > 1:
            turns = np.append(turns, wrap(self._back() - self.yaw))
        yaws = self.yaw + turns
        best = None
        for a, obst, wall in zip(turns, self.reach(yaws, 4), self.reach(yaws, 5), strict=True):
            fits = [s for s in STEPS if s <= obst + 1e-12]
            if not fits:
                continue
            safe = [s for s in fits if s <= wall + 1e-12]
            options = [(safe[0], False)] if safe else []
            # A step a wall may deflect: it must end where the obstacle reading is still of use.
            bold = [s for s in fits if wall < s <= obstacle - self.keep + 1e-12]
            if not bold and not safe:
                bold = [s for s in fits if wall < s <= max(obstacle - 0.10, MOVE_MIN) + 1e-12]
            if bold:
                options.append((bold[0], True))
            prims = 1 + math.ceil(abs(a) / TURN_MAX - 1e-9)
            for s, risky in options:
                v = value(self.x + s * math.cos(self.yaw + a), self.y + s * math.sin(self.yaw + a))
                gain = (here - v) / prims - (self.wall_risk if risky else 0.0)
                if best is None or gain > best[0]:
                    best = (gain, a, s, risky)
        if best is None:  # nothing certified: face back the way it came
            a = wrap(self._back() - self.yaw)
            if abs(a) > 1e-6:
                return 0.0, max(-TURN_MAX, min(TURN_MAX, a))
            return MOVE_MIN, 0.0
        _, a, s, risky = best
        if abs(a) > TURN_MAX:
            self.pending = (self.yaw + a, s, risky)
            return 0.0, math.copysign(TURN_MAX, a)
        self.risky = risky
        return s, a

    def _back(self) -> float:
        for q in reversed(self.reads[:-1]):
            if math.hypot(q[0] - self.x, q[1] - self.y) > 1e-6:
                return math.atan2(q[1] - self.y, q[0] - self.x)
        return self.yaw + math.pi

    def moved(self, move: float, turn: float) -> None:
        """Dead reckoning after the primitive (move, turn) ran."""
        self.yaw += turn
        self.x += move * math.cos(self.yaw)
        self.y += move * math.sin(self.yaw)
        if self.risky and move > 0.0:
            # A wall may have stopped or deflected it: the position is now known to within the
            # move's length, and so is where every earlier reading was taken.
            self.reads = [(*q[:6], q[6] + move) for q in self.reads]
            k = math.ceil(move / RES)
            yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
            self.goal_ok = binary_dilation(self.goal_ok, structure=xx**2 + yy**2 <= k * k)
            self.pending = None
        self.risky = False


def _within(value: np.ndarray, reading: float, rng, tol) -> np.ndarray:
    """Where ``value`` agrees with a reading clipped to ``rng``."""
    if reading <= rng.lo:
        return value < rng.lo + tol
    if reading >= rng.hi:
        return value > rng.hi - tol
    return np.abs(value - reading) < tol


def episode(planner: Planner, env, e) -> tuple[bool, bool, int]:
    """Runs the planner on one episode in ``env`` (an ArenaEnv for ``e.arena``): whether it
    reached the goal, whether it crashed, and the primitives it took."""
    env.reset(options={"goal": list(e.goal), "start": list(e.start)})
    planner.reset()
    done = False
    while not done:
        move, turn = planner.act(read(env))
        move = min(max(move, 0.0), MOVE_MAX)
        turn = min(max(turn, -TURN_MAX), TURN_MAX)
        done = env.primitive(move, turn)
        planner.moved(move, turn)
    out = env.last_outcome
    return bool(out.success), bool(out.crashed), env.steps


def main() -> int:
    p = Parser(prog="probing_planner.py", description=__doc__.splitlines()[0])
    p.add_argument("--case", default="extra", choices=list(CASES))
    p.add_argument("--per-case", type=int_in(1, 100_000), default=250, metavar="N")
    p.add_argument("--seed", type=seed_value, default=0)
    args = p.parse_args()
    eps = episodes(args.case, args.per_case, args.seed)
    envs = EnvCache()
    outcomes = []
    for k, e in enumerate(eps, 1):
        env = envs(e.arena)
        layout = env.layout
        extent = math.hypot(layout.xmax - layout.xmin, layout.ymax - layout.ymin) + 0.1
        outcomes.append(episode(Planner(layout.agent_radius, extent), env, e))
        if k % 50 == 0 or k == len(eps):
            print(f"  {k}/{len(eps)} episodes", file=sys.stderr, flush=True)
    won = np.array([o[0] for o in outcomes])
    crashed = np.array([o[1] for o in outcomes])
    steps = np.array([o[2] for o in outcomes])
    print(
        f"{args.case} {len(eps)} (seed {args.seed}): success {won.mean():.1%}, crashes "
        f"{crashed.mean():.1%}, out of primitives {(~won & ~crashed).mean():.1%}; "
        f"median primitives to the goal {np.median(steps[won]) if won.any() else float('nan'):g}"
    )
    near = by_a_wall(eps, 0.06)
    for label, group in (("an obstacle within 0.06 of a wall", near), ("the rest", ~near)):
        if group.any():
            print(f"  {label}: success {won[group].mean():.1%} of {group.sum()}")
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "probing_planner.py"))
