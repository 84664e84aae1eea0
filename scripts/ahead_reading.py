"""A what-if for the DSL: NEAR_BORDER read as the free travel ahead, any leaps-mj command run so.

.venv/bin/python scripts/ahead_reading.py COMMAND [ARGS ...]   e.g.
.venv/bin/python scripts/ahead_reading.py generalise examples/what_if/ahead_layouts.prog \
    --per-case 250 --seed 0 --no-baseline

The DSL's readings say how far the nearest obstacle is, never where: on ``extra`` every program
found or written for the language so far stops near 92% (docs/experiments/generalisation.md). This
script asks what one more reading would change. For as long as it runs, ``NEAR_BORDER p`` holds
when the disc's free travel ahead is under ``p``: how far its centre can go along its heading
before the disc touches an obstacle or a wall (10 when nothing is within 10). The threshold keeps
NEAR_BORDER's range, [0.08, 0.25]. Every world a command may use reads it: MuJoCo's env (``run``,
``eval``, ``generalise``), the closed-form world and the compiled episodes the search and ``tune``
score candidates with.

A measurement tool, not part of the language: a program written for this reading means something
else to ``leaps-mj`` itself, which is why those programs live in ``examples/what_if/``. The
compiled episodes are built afresh in a temporary folder (some 20 s), never in numba's cache
beside ``leaps_mj/sim/compiled.py``, which must keep the real reading.
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import sys
import tempfile

if "numba" in sys.modules:  # pragma: no cover - only when imported from a process using numba
    raise RuntimeError(
        "import ahead_reading before numba: its compiled episodes need their own cache"
    )
os.environ["NUMBA_CACHE_DIR"] = _CACHE = tempfile.mkdtemp(prefix="leaps_mj_ahead_")
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import numba  # noqa: E402

from leaps_mj.dsl.tokens import Tok  # noqa: E402
from leaps_mj.sim import compiled, kinematic  # noqa: E402
from leaps_mj.sim.env import ArenaEnv  # noqa: E402

FAR = 10.0
"""The reading when nothing is ahead within this."""


def free_travel(layout, x: float, y: float, yaw: float) -> float:
    """How far the disc's centre at (x, y) can go along ``yaw`` before the disc touches an
    obstacle or a wall of ``layout``, at most FAR."""
    g = kinematic.geometry(layout)
    vx, vy = math.cos(yaw), math.sin(yaw)
    t = min((kinematic._box_contact_time(x, y, vx, vy, b, g.r) for b in g.boxes), default=FAR)
    for p, v, lo, hi in ((x, vx, g.xlo, g.xhi), (y, vy, g.ylo, g.yhi)):
        if v > 1e-12:
            t = min(t, max(hi - p, 0.0) / v)
        elif v < -1e-12:
            t = min(t, max(p - lo, 0.0) / -v)
    return min(t, FAR)


_measure = compiled._measure
_contact = compiled._box_contact_time
_R, _XLO, _XHI, _YLO, _YHI = compiled._R, compiled._XLO, compiled._XHI, compiled._YLO, compiled._YHI


@numba.njit
def _measure_ahead(kind, x, y, yaw, gx, gy, boxes, s):
    """compiled._measure with kind 3 (NEAR_BORDER) as :func:`free_travel`, op for op."""
    if kind != 3:
        return _measure(kind, x, y, yaw, gx, gy, boxes, s)
    vx, vy = math.cos(yaw), math.sin(yaw)
    t = FAR
    for b in range(boxes.shape[0]):
        box = (boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3])
        t = min(t, _contact(x, y, vx, vy, box, s[_R]))
    if vx > 1e-12:
        t = min(t, max(s[_XHI] - x, 0.0) / vx)
    elif vx < -1e-12:
        t = min(t, max(x - s[_XLO], 0.0) / -vx)
    if vy > 1e-12:
        t = min(t, max(s[_YHI] - y, 0.0) / vy)
    elif vy < -1e-12:
        t = min(t, max(y - s[_YLO], 0.0) / -vy)
    return min(t, FAR)


def install() -> None:
    """Makes NEAR_BORDER the free travel ahead in every world (before any env is made: an env
    binds its readings when it is built)."""
    measure = kinematic.KinematicWorld.measure

    def kinematic_measure(self, kind: Tok) -> float:
        if kind is Tok.NEAR_BORDER:
            return free_travel(self.layout, self.x, self.y, self.yaw)
        return measure(self, kind)

    kinematic.KinematicWorld.measure = kinematic_measure
    ArenaEnv._border_distance = lambda self: free_travel(self.layout, *self._pose)
    compiled._measure = _measure_ahead  # the episode loop compiles against it on first use


def main() -> None:
    from leaps_mj.cli import console

    install()
    sys.argv = ["leaps-mj", *sys.argv[1:]]
    console()


if __name__ == "__main__":
    main()
