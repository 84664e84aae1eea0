"""Whole program episodes in machine code: the interpreter and the closed-form physics, for search.

A search runs millions of program episodes and needs of each only its return and whether it
reached the goal. :mod:`leaps_mj.sim.kinematic` made the physics a few lines of arithmetic; what
a candidate costs then is Python itself (the tree walk, a call per condition and per primitive,
~14 us a primitive). Here a program is flattened into a few arrays of op codes (an action, a
WHILE's counter and test, an IF's test, a jump) and numba compiles one loop that runs those ops
over many starts: the same interpreter rules as :mod:`leaps_mj.dsl.interpreter` (WHILE cap,
step and evaluation budgets, cyclic passes, a pass without a primitive ends it) and the same
substep rules, clipping, conditions and reward as :class:`~leaps_mj.sim.kinematic.KinematicWorld`,
operation for operation, so the floats come out the same (``tests/sim/test_compiled.py`` checks
episodes against it).

Compiled once per machine (numba caches the machine code beside this file, a few seconds the first
time); :func:`warm_up` compiles ahead, e.g. before a pool forks.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from leaps_mj.dsl.ast import Action, If, Program, Stmt, While
from leaps_mj.dsl.interpreter import InterpreterConfig
from leaps_mj.dsl.tokens import PROBES, READINGS, Tok
from leaps_mj.sim import geometry as plane
from leaps_mj.sim import kinematic
from leaps_mj.sim.env import MOVE_MAX, TURN_MAX, ArenaEnv
from leaps_mj.sim.kinematic import geometry

# Op codes.
_MOVE, _TURN, _WINIT, _WTEST, _IFTEST, _JUMP = range(6)
_KIND = {t: i for i, t in enumerate((*READINGS, *PROBES))}  # 0-3 the readings, 4-6 the probes
_KINDS = 8  # a WHILE's test packs its slot and its kind as slot * _KINDS + kind


class Code(NamedTuple):
    """A program as op arrays: op code, an integer (WHILE slot or condition kind), the NOT
    parity, a float (action parameter or threshold) and a jump target, per op."""

    op: np.ndarray
    arg: np.ndarray
    nots: np.ndarray
    value: np.ndarray
    target: np.ndarray
    slots: int


def compile_program(program: Program) -> Code:
    """Flattens ``program``: an action is one op; ``WHILE c DO B`` is a counter reset, a test
    (leave when the cap is used or c fails) before B and a jump back to it; ``IF c B ELSE E`` a
    test (to E when c fails) before B and a jump over E."""
    rows: list[list] = []
    slots = 0

    def emit(op: int, arg: int = 0, nots: int = 0, value: float = 0.0) -> int:
        rows.append([op, arg, nots, value, -1])
        return len(rows) - 1

    def block(body: tuple[Stmt, ...]) -> None:
        nonlocal slots
        for s in body:
            if type(s) is Action:
                emit(_MOVE if s.kind == Tok.MOVE else _TURN, value=s.param)
            elif type(s) is While:
                slot, slots = slots, slots + 1
                emit(_WINIT, slot)
                test = emit(_WTEST, slot, s.cond.nots % 2, s.cond.threshold)
                rows[test][1] = slot * _KINDS + _KIND[s.cond.kind]
                block(s.body)
                rows[emit(_JUMP)][4] = test
                rows[test][4] = len(rows)
            else:
                assert type(s) is If
                test = emit(_IFTEST, _KIND[s.cond.kind], s.cond.nots % 2, s.cond.threshold)
                block(s.then)
                if s.orelse is None:
                    rows[test][4] = len(rows)
                else:
                    jump = emit(_JUMP)
                    rows[test][4] = len(rows)
                    block(s.orelse)
                    rows[jump][4] = len(rows)

    block(program.body)
    op, arg, nots, value, target = zip(*rows, strict=True) if rows else ((),) * 5
    i64 = lambda c: np.array(c, dtype=np.int64)  # noqa: E731
    return Code(i64(op), i64(arg), i64(nots), np.array(value, dtype=np.float64), i64(target), slots)


class Arena(NamedTuple):
    """A layout and an env's settings as the compiled loop reads them."""

    boxes: np.ndarray  # (m, 4): cx, cy, hx, hy
    settings: np.ndarray  # see _SETTINGS


_SETTINGS = (
    "r", "xlo", "xhi", "ylo", "yhi", "xmin", "xmax", "ymin", "ymax", "goal_half", "timestep",
    "turn_rate", "speed", "stop_fraction", "move_max", "turn_max", "potential_scale",
    "goal_bonus", "crash_penalty", "bounce_penalty", "idle_penalty", "idle_distance", "max_steps",
    "probe_ahead", "probe_left", "probe_right",
)  # fmt: skip
# Their indices, named for the compiled loop (numba reads module integers as constants).
(
    _R, _XLO, _XHI, _YLO, _YHI, _XMIN, _XMAX, _YMIN, _YMAX, _GOAL_HALF, _TIMESTEP,
    _TURN_RATE, _SPEED, _STOP_FRACTION, _MOVE_MAX, _TURN_MAX, _POTENTIAL_SCALE,
    _GOAL_BONUS, _CRASH_PENALTY, _BOUNCE_PENALTY, _IDLE_PENALTY, _IDLE_DISTANCE, _MAX_STEPS,
    _PROBE_AHEAD, _PROBE_LEFT, _PROBE_RIGHT,
) = range(len(_SETTINGS))  # fmt: skip


def arena_of(env: ArenaEnv) -> Arena:
    """The compiled loop's view of ``env`` (its layout, drive, reward and episode limit)."""
    lay, g = env.layout, geometry(env.layout)
    drive, reward = env.config.drive, env.config.reward
    values = {
        "r": g.r,
        "xlo": g.xlo,
        "xhi": g.xhi,
        "ylo": g.ylo,
        "yhi": g.yhi,
        "xmin": lay.xmin,
        "xmax": lay.xmax,
        "ymin": lay.ymin,
        "ymax": lay.ymax,
        "goal_half": lay.goal_half_size,
        "timestep": env.arena.timestep,
        "turn_rate": drive.turn_rate,
        "speed": drive.speed,
        "stop_fraction": drive.stop_fraction,
        "move_max": MOVE_MAX,
        "turn_max": TURN_MAX,
        "potential_scale": reward.potential_scale,
        "goal_bonus": reward.goal_bonus,
        "crash_penalty": reward.crash_penalty,
        "bounce_penalty": reward.bounce_penalty,
        "idle_penalty": reward.idle_penalty,
        "idle_distance": reward.idle_distance,
        "max_steps": env.config.max_steps,
        "probe_ahead": lay.probe_angles[0],
        "probe_left": lay.probe_angles[1],
        "probe_right": lay.probe_angles[2],
    }
    boxes = np.array(g.boxes, dtype=np.float64).reshape(-1, 4)
    return Arena(boxes, np.array([float(values[k]) for k in _SETTINGS]))


def run_episodes(
    code: Code,
    arena: Arena,
    goals: np.ndarray,
    starts: np.ndarray,
    cfg: InterpreterConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Runs the compiled program from each (goal, start) row in ``arena``: each episode's
    return, success and primitives, as :class:`~leaps_mj.sim.kinematic.KinematicWorld` run by
    :func:`~leaps_mj.dsl.interpreter.run_program` with ``cfg`` gives them."""
    if cfg.explain or cfg.coverage:
        raise ValueError("the compiled interpreter records no explanation or coverage")
    return _episodes(
        code.op,
        code.arg,
        code.nots,
        code.value,
        code.target,
        max(code.slots, 1),
        cfg.mode == "cyclic",
        cfg.while_cap,
        cfg.max_steps,
        cfg.max_evals,
        np.ascontiguousarray(goals, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(starts, dtype=np.float64).reshape(-1, 3),
        arena.boxes,
        arena.settings,
    )


def warm_up() -> None:
    """Compiles (or loads the cached machine code of) the loop now."""
    code = compile_program(Program(()))
    s = np.zeros(len(_SETTINGS))
    _episodes(code.op, code.arg, code.nots, code.value, code.target, 1, True, 1, 1, 1,
              np.zeros((1, 2)), np.zeros((1, 3)), np.zeros((0, 4)), s)  # fmt: skip


# --- the compiled loop ---------------------------------------------------------------------------
# Each helper follows its Python original in kinematic.py / arena.py / primitives.py line by line
# (same operations in the same order), so the floats agree.

_INF = math.inf
_TAU = math.tau


@numba.njit(cache=True)
def _square(x: float) -> tuple[float, float]:
    # x * x as hi + lo exactly (Dekker's split).
    c = 134217729.0 * x
    xh = c - (c - x)
    xl = x - xh
    hi = x * x
    return hi, ((xh * xh - hi) + 2.0 * xh * xl) + xl * xl


@numba.njit(cache=True)
def _hypot(a: float, b: float) -> float:
    # CPython's math.hypot (its vector_norm for two values: scaled, squares and sums kept exact,
    # one correction step); libm's hypot differs from it in the last bit ~0.5% of the time.
    a, b = abs(a), abs(b)
    mx = max(a, b)
    if math.isinf(mx) or mx == 0.0:
        return mx
    scale = math.ldexp(1.0, -math.frexp(mx)[1])
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x in (a * scale, b * scale):
        hi, lo = _square(x)
        total = csum + hi
        frac2 += hi - (total - csum)
        csum = total
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _square(h)
    total = csum - hi
    frac2 += -hi - (total - csum)
    csum = total
    frac1 -= lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@numba.njit(cache=True)
def _remainder(x: float, y: float) -> float:
    # CPython's math.remainder (exact: fmod is exact).
    absx, absy = abs(x), abs(y)
    m = np.fmod(absx, absy)
    c = absy - m
    if m < c:
        r = m
    elif m > c:
        r = -c
    else:
        r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
    return math.copysign(1.0, x) * r


@numba.njit(cache=True)
def _measure(kind, x, y, yaw, gx, gy, boxes, s):
    if kind == 0:
        return _hypot(gx - x, gy - y)
    if kind == 1:
        return abs(_remainder(math.atan2(gy - y, gx - x) - yaw, _TAU))
    if kind == 2:
        best = _INF
        for b in range(boxes.shape[0]):
            dx = abs(x - boxes[b, 0]) - boxes[b, 2]
            dy = abs(y - boxes[b, 1]) - boxes[b, 3]
            d = 0.0 if dx <= 0.0 and dy <= 0.0 else _hypot(max(dx, 0.0), max(dy, 0.0))
            if d < best:
                best = d
        return best
    if kind == 3:
        return max(min(x - s[_XMIN], s[_XMAX] - x, y - s[_YMIN], s[_YMAX] - y), 0.0)
    # Layout.probe_distance
    a = yaw + s[_PROBE_AHEAD + kind - 4]
    ux, uy = math.cos(a), math.sin(a)
    best = _ray_walls(x, y, ux, uy, s[_XMIN], s[_XMAX], s[_YMIN], s[_YMAX])
    for b in range(boxes.shape[0]):
        t = _ray_box(x, y, ux, uy, (boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3]))
        if t < best:
            best = t
    return best


# The probes' rays are geometry.py's own functions, compiled.
_ray_box = numba.njit(cache=True)(plane.ray_box)
_ray_walls = numba.njit(cache=True)(plane.ray_walls)


# The ray against a grown box is kinematic.py's own function, compiled (it takes the box as a
# tuple, which numba reads as well as Python does).
_box_contact_time = numba.njit(cache=True)(kinematic._box_contact_time)


@numba.njit(cache=True)
def _contacts(x, y, boxes, s, nx_out, ny_out):
    """Fills the contact normals (as kinematic._contacts lists them); returns (count, hit)."""
    r = s[_R]
    hit = False
    n = 0
    for b in range(boxes.shape[0]):
        cx, cy, hx, hy = boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3]
        dx, dy = x - cx, y - cy
        ox, oy = abs(dx) - hx, abs(dy) - hy
        if ox >= r or oy >= r:
            continue
        if ox <= 0.0 and oy <= 0.0:
            hit = True
            if ox > oy:
                nx_out[n], ny_out[n] = math.copysign(1.0, dx), 0.0
            else:
                nx_out[n], ny_out[n] = 0.0, math.copysign(1.0, dy)
            n += 1
            continue
        nx = math.copysign(ox, dx) if ox > 0.0 else 0.0
        ny = math.copysign(oy, dy) if oy > 0.0 else 0.0
        d = _hypot(nx, ny)
        if d < r:
            hit = True
            nx_out[n], ny_out[n] = nx / d, ny / d
            n += 1
    if x < s[_XLO]:
        nx_out[n], ny_out[n] = 1.0, 0.0
        n += 1
    if x > s[_XHI]:
        nx_out[n], ny_out[n] = -1.0, 0.0
        n += 1
    if y < s[_YLO]:
        nx_out[n], ny_out[n] = 0.0, 1.0
        n += 1
    if y > s[_YHI]:
        nx_out[n], ny_out[n] = 0.0, -1.0
        n += 1
    return n, hit


@numba.njit(cache=True)
def _free_steps(x, y, sx, sy, boxes, s):
    xlo, xhi, ylo, yhi = s[_XLO], s[_XHI], s[_YLO], s[_YHI]
    t = _INF
    if sx < 0.0:
        if x >= xlo:
            t = (x - xlo) / -sx
    elif sx > 0.0 and x <= xhi:
        t = (xhi - x) / sx
    if sy < 0.0:
        if y >= ylo and (y - ylo) / -sy < t:
            t = (y - ylo) / -sy
    elif sy > 0.0 and y <= yhi and (yhi - y) / sy < t:
        t = (yhi - y) / sy
    for b in range(boxes.shape[0]):
        box = (boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3])
        tb = _box_contact_time(x, y, sx, sy, box, s[_R])
        if tb < t:
            t = tb
    return t


@numba.njit(cache=True)
def _motion(x, y, yaw, move, turn, boxes, s, nxs, nys):
    """kinematic.kinematic_motion: (x, y, yaw, crashed, bounced)."""
    dt = s[_TIMESTEP]
    crashed = bounced = False
    if turn != 0.0:
        k = math.ceil(abs(turn) / (s[_TURN_RATE] * dt))
        w = turn / (k * dt)
        for _ in range(k):
            yaw += w * dt
    if move > 0.0:
        ux, uy = math.cos(yaw), math.sin(yaw)
        k = math.ceil(move / (s[_SPEED] * dt))
        v = move / (k * dt)
        cvx, cvy = v * ux, v * uy
        vx, vy = cvx, cvy
        tol = s[_STOP_FRACTION] * v
        left = k
        while left > 0:
            n, hit = _contacts(x, y, boxes, s, nxs, nys)
            changes = hit
            if not changes:
                for i in range(n):
                    if vx * nxs[i] + vy * nys[i] < 0.0:
                        changes = True
                        break
            if n > 0 and changes:
                for i in range(n):
                    vn = vx * nxs[i] + vy * nys[i]
                    if vn < 0.0:
                        vx, vy = vx - vn * nxs[i], vy - vn * nys[i]
                x, y = x + vx * dt, y + vy * dt
                left -= 1
                if hit:
                    crashed = True
                    break
                if abs(vx - cvx) + abs(vy - cvy) > tol:
                    bounced = True
                if vx * ux + vy * uy <= tol:
                    break
                continue
            sx, sy = vx * dt, vy * dt
            free = _free_steps(x, y, sx, sy, boxes, s)
            j = left if free >= left else math.floor(free) + 1
            x, y = x + j * sx, y + j * sy
            left -= j
    return x, y, yaw, crashed, bounced


@numba.njit(cache=True)
def _episodes(op, arg, nots, value, target, slots, cyclic, while_cap, max_steps, max_evals,
              goals, starts, boxes, s):  # fmt: skip
    n_ep = goals.shape[0]
    rets = np.empty(n_ep)
    wins = np.zeros(n_ep, dtype=np.bool_)
    prims = np.zeros(n_ep, dtype=np.int64)
    counters = np.zeros(slots, dtype=np.int64)
    nxs = np.empty(boxes.shape[0] + 4)
    nys = np.empty(boxes.shape[0] + 4)
    n_ops = op.shape[0]
    env_max = s[_MAX_STEPS]
    for e in range(n_ep):
        gx, gy = goals[e, 0], goals[e, 1]
        x, y, yaw = starts[e, 0], starts[e, 1], starts[e, 2]
        ret = 0.0
        steps = 0
        evals = 0
        success = False
        before = 0
        pc = 0
        while True:
            if pc >= n_ops:
                if not cyclic or steps == before:
                    break
                before = steps
                pc = 0
                continue
            o = op[pc]
            if o in (_MOVE, _TURN):
                if steps >= max_steps:
                    break
                steps += 1
                x0, y0 = x, y
                if o == _MOVE:
                    p = value[pc]
                    move = s[_MOVE_MAX] if p > s[_MOVE_MAX] else 0.0 if p < 0.0 else p
                    turn = 0.0
                else:
                    p = value[pc]
                    move = 0.0
                    turn = (
                        s[_TURN_MAX]
                        if p > s[_TURN_MAX]
                        else -s[_TURN_MAX]
                        if p < -s[_TURN_MAX]
                        else p
                    )
                x, y, yaw, crashed, bounced = _motion(x, y, yaw, move, turn, boxes, s, nxs, nys)
                # primitives.reward_terms
                dist1 = _hypot(gx - x, gy - y)
                moved = _hypot(x - x0, y - y0)
                h = s[_GOAL_HALF]
                success = (not crashed) and abs(x - gx) < h and abs(y - gy) < h
                pot = s[_POTENTIAL_SCALE] * (_hypot(gx - x0, gy - y0) - dist1)
                bonus = s[_GOAL_BONUS] if success else 0.0
                crash = s[_CRASH_PENALTY] if crashed else 0.0
                bounce = s[_BOUNCE_PENALTY] if bounced else 0.0
                idle = s[_IDLE_PENALTY] if moved < s[_IDLE_DISTANCE] else 0.0
                ret += pot + bonus + crash + bounce + idle
                if success or crashed or steps >= env_max:
                    break
                pc += 1
            elif o == _WINIT:
                counters[arg[pc]] = 0
                pc += 1
            elif o in (_WTEST, _IFTEST):
                kind = arg[pc]
                if o == _WTEST:
                    slot = kind // _KINDS
                    kind = kind % _KINDS
                    if counters[slot] >= while_cap:
                        pc = target[pc]
                        continue
                    counters[slot] += 1
                if evals >= max_evals:
                    break
                evals += 1
                holds = (_measure(kind, x, y, yaw, gx, gy, boxes, s) < value[pc]) != (nots[pc] == 1)
                pc = pc + 1 if holds else target[pc]
            else:
                pc = target[pc]
        rets[e] = ret
        wins[e] = success
        prims[e] = steps
    return rets, wins, prims
