"""The arena's primitives in closed form: MuJoCo's substep rules without MuJoCo, for search.

The arena is built so that its physics has simple rules (see ``assets/arena.xml``): Euler steps
integrate the commanded joint velocities exactly in free space; a contact exists once the disc
overlaps a wall or an obstacle (the centre nearer than the agent's radius) and removes the
velocity component into it within that substep, with no push back; the contact sensors report
the contacts found at the pose a substep starts from. ``kinematic_motion`` applies those
rules substep by substep where a contact is present and jumps over the substeps between
contacts in one step (the first contact is found by a ray against each wall and each obstacle
grown by the radius), so a primitive costs a few microseconds of Python instead of tens of
``mj_step`` calls.

It is a model of MuJoCo's result, not MuJoCo's: positions agree to ~1e-8 (the solver's
residual, float rounding), so an episode can part from MuJoCo's only where a condition's value
or a contact test lands that close to its threshold. ``tests/sim/test_kinematic.py`` measures
how often episodes part on random programs. The search may score candidates with it
(``FitnessConfig.physics``); every figure a user is shown (``eval``, held-out judgement, videos)
comes from MuJoCo.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

from leaps_mj.dsl.tokens import PROBES, Tok
from leaps_mj.sim.env import MOVE_MAX, TURN_MAX, ArenaEnv
from leaps_mj.sim.geometry import Layout, facing_error, goal_distance
from leaps_mj.sim.primitives import DRIVE, DriveConfig, reward_terms

_INF = math.inf
_PROBE = {t: i for i, t in enumerate(PROBES)}


class Geometry(NamedTuple):
    """A layout as the closed-form physics reads it: wall faces moved in by the agent's radius
    (where the centre starts to touch them) and boxes as (cx, cy, hx, hy)."""

    r: float
    xlo: float
    xhi: float
    ylo: float
    yhi: float
    boxes: tuple[tuple[float, float, float, float], ...]


@functools.lru_cache(maxsize=64)
def geometry(layout: Layout) -> Geometry:
    r = layout.agent_radius
    return Geometry(
        r,
        layout.xmin + r,
        layout.xmax - r,
        layout.ymin + r,
        layout.ymax - r,
        tuple((b.cx, b.cy, b.hx, b.hy) for b in layout.obstacles),
    )


def _box_contact_time(
    px: float, py: float, vx: float, vy: float, box: tuple[float, float, float, float], r: float
) -> float:
    """Smallest t >= 0 at which (px, py) + t (vx, vy) comes within ``r`` of the box; inf if
    it never does. The start is assumed farther than ``r`` from the box."""
    cx, cy, hx, hy = box
    tmin, tmax = 0.0, _INF
    for p, v, c, e in ((px, vx, cx, hx + r), (py, vy, cy, hy + r)):
        if v == 0.0:
            if abs(p - c) > e:
                return _INF
            continue
        t1, t2 = (c - e - p) / v, (c + e - p) / v
        if t1 > t2:
            t1, t2 = t2, t1
        if t1 > tmin:
            tmin = t1
        if t2 < tmax:
            tmax = t2
        if tmin > tmax:
            return _INF
    qx, qy = px + tmin * vx, py + tmin * vy
    if abs(qx - cx) <= hx or abs(qy - cy) <= hy:
        return tmin  # enters the grown box through a face
    # Enters a corner square of the grown box: the rounded corner is a circle of radius r.
    fx = px - (cx + math.copysign(hx, qx - cx))
    fy = py - (cy + math.copysign(hy, qy - cy))
    a = vx * vx + vy * vy
    half_b = fx * vx + fy * vy
    disc = half_b * half_b - a * (fx * fx + fy * fy - r * r)
    if disc < 0.0:
        return _INF
    t = (-half_b - math.sqrt(disc)) / a
    return t if tmin <= t <= tmax else _INF


def _contacts(g: Geometry, x: float, y: float) -> tuple[list[tuple[float, float]], bool]:
    """Unit normals (pointing into the arena's free space) of the contacts at (x, y), and
    whether one of them is an obstacle's."""
    r = g.r
    hit = False
    normals: list[tuple[float, float]] = []
    for cx, cy, hx, hy in g.boxes:
        dx, dy = x - cx, y - cy
        ox, oy = abs(dx) - hx, abs(dy) - hy
        if ox >= r or oy >= r:
            continue
        if ox <= 0.0 and oy <= 0.0:  # centre inside the box: push out along the nearer face
            hit = True
            if ox > oy:
                normals.append((math.copysign(1.0, dx), 0.0))
            else:
                normals.append((0.0, math.copysign(1.0, dy)))
            continue
        nx = math.copysign(ox, dx) if ox > 0.0 else 0.0
        ny = math.copysign(oy, dy) if oy > 0.0 else 0.0
        d = math.hypot(nx, ny)
        if d < r:
            hit = True
            normals.append((nx / d, ny / d))
    if x < g.xlo:
        normals.append((1.0, 0.0))
    if x > g.xhi:
        normals.append((-1.0, 0.0))
    if y < g.ylo:
        normals.append((0.0, 1.0))
    if y > g.yhi:
        normals.append((0.0, -1.0))
    return normals, hit


def _free_steps(g: Geometry, x: float, y: float, sx: float, sy: float) -> float:
    """Substeps of displacement (sx, sy) after which the disc first meets a wall it is not
    touching now or an obstacle (it touches none now): a real number, inf if never."""
    t = _INF
    if sx < 0.0:
        if x >= g.xlo:
            t = (x - g.xlo) / -sx
    elif sx > 0.0 and x <= g.xhi:
        t = (g.xhi - x) / sx
    if sy < 0.0:
        if y >= g.ylo and (y - g.ylo) / -sy < t:
            t = (y - g.ylo) / -sy
    elif sy > 0.0 and y <= g.yhi and (g.yhi - y) / sy < t:
        t = (g.yhi - y) / sy
    r = g.r
    for box in g.boxes:  # none touches now: that would have been a crash
        tb = _box_contact_time(x, y, sx, sy, box, r)
        if tb < t:
            t = tb
    return t


def kinematic_motion(
    g: Geometry,
    x: float,
    y: float,
    yaw: float,
    move: float,
    turn: float,
    timestep: float,
    drive: DriveConfig = DRIVE,
) -> tuple[float, float, float, bool, bool, int]:
    """Turns by ``turn`` rad, then moves ``move`` forward, by the arena's substep rules, from
    (x, y, unwrapped yaw) in ``g`` (:func:`geometry` of a layout): the pose after it (yaw
    unwrapped, as MuJoCo's ``qpos`` keeps it), whether it crashed, whether a wall bounced it,
    and the substeps it took."""
    dt = timestep
    n = 0
    crashed = bounced = False
    if turn != 0.0:
        k = math.ceil(abs(turn) / (drive.turn_rate * dt))
        w = turn / (k * dt)
        for _ in range(k):
            yaw += w * dt
        n += k

    if move > 0.0:
        ux, uy = math.cos(yaw), math.sin(yaw)
        k = math.ceil(move / (drive.speed * dt))
        v = move / (k * dt)
        cvx, cvy = v * ux, v * uy
        vx, vy = cvx, cvy
        tol = drive.stop_fraction * v
        left = k
        while left > 0:
            normals, hit = _contacts(g, x, y)
            if normals and (hit or any(vx * nx + vy * ny < 0.0 for nx, ny in normals)):
                # A contact that changes the velocity: one substep, then the sensor's checks.
                for nx, ny in normals:
                    vn = vx * nx + vy * ny
                    if vn < 0.0:
                        vx, vy = vx - vn * nx, vy - vn * ny
                x, y = x + vx * dt, y + vy * dt
                left -= 1
                n += 1
                if hit:
                    crashed = True
                    break
                if abs(vx - cvx) + abs(vy - cvy) > tol:
                    bounced = True
                if vx * ux + vy * uy <= tol:
                    break
                continue
            # No contact changes the velocity here (a wall it rests on or slides along, if any,
            # gives the same sensor checks as at the substep that made it slide): fly on to the
            # substep that starts at a new contact.
            sx, sy = vx * dt, vy * dt
            free = _free_steps(g, x, y, sx, sy)
            j = left if free >= left else math.floor(free) + 1
            x, y = x + j * sx, y + j * sy
            left -= j
            n += j

    return x, y, yaw, crashed, bounced, n


class KinematicWorld:
    """The interpreter's ``World`` for one episode at a time by :func:`kinematic_motion`,
    keeping only what a fitness needs (return, success, primitives): no Trajectory, no
    MuJoCo data. Same clipping, limits, conditions and reward as ``ArenaEnv``."""

    def __init__(self, env: ArenaEnv):
        self.layout = env.layout
        self.geometry = geometry(env.layout)
        self.timestep = env.arena.timestep
        self.drive, self.reward = env.config.drive, env.config.reward
        self.max_steps = env.config.max_steps

    def reset(self, goal: tuple[float, float], start: tuple[float, float, float]) -> None:
        self.goal = goal
        self.x, self.y, self.yaw = start
        self.ret, self.steps, self.success, self.crashed = 0.0, 0, False, False

    def measure(self, kind: Tok) -> float:
        """As ``ArenaEnv.measure``."""
        if kind is Tok.FACING_GOAL:
            return facing_error(self.x, self.y, self.yaw, self.goal)
        if kind is Tok.NEAR_OBSTACLE:
            return self.layout.obstacle_distance(self.x, self.y)
        if kind is Tok.NEAR_GOAL:
            return goal_distance(self.x, self.y, self.goal)
        if kind is Tok.NEAR_BORDER:
            return self.layout.border_distance(self.x, self.y)
        if kind in _PROBE:
            return self.layout.probe_distance(self.x, self.y, self.yaw, _PROBE[kind])
        raise ValueError(f"{kind!r} is not a condition token")

    def primitive(self, move: float, turn: float) -> bool:
        x0, y0 = self.x, self.y
        move = MOVE_MAX if move > MOVE_MAX else 0.0 if move < 0.0 else move
        turn = TURN_MAX if turn > TURN_MAX else -TURN_MAX if turn < -TURN_MAX else turn
        x, y, self.yaw, crashed, bounced, _ = kinematic_motion(
            self.geometry, x0, y0, self.yaw, move, turn, self.timestep, self.drive
        )
        pot, goal, crash, bounce, idle, success, _, _ = reward_terms(
            self.layout, x0, y0, x, y, self.goal, crashed, bounced, self.reward
        )
        self.x, self.y = x, y
        self.ret += pot + goal + crash + bounce + idle
        self.steps += 1
        self.success, self.crashed = success, crashed
        return success or crashed or self.steps >= self.max_steps
