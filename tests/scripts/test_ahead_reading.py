"""scripts/ahead_reading.py, the what-if reading docs/generalisation.md measures with: NEAR_BORDER
read as the free travel ahead, the same in every world a command may use. Run in a child process:
the script must be imported before numba, and it points numba's cache at a folder of its own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

CHECK = r"""
import math, os, sys, tempfile
sys.path.insert(0, "scripts")
import ahead_reading as A
import numpy as np
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim import compiled
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.kinematic import KinematicWorld
from leaps_mj.sim.variants import BASE

A.install()
# Its compiled episodes are built in a folder of its own, never in the cache the real reading uses.
cache = os.environ["NUMBA_CACHE_DIR"]
assert cache.startswith(tempfile.gettempdir()) and os.path.isdir(cache), cache
lay = BASE.layout
r = lay.agent_radius
# By hand: from (0.2, 0.5) the central block's face x = 0.4 is 0.2 east, the wall x = 0 is 0.2 west
# and the wall y = 1 is 0.5 north; the disc touches each one radius short of it.
for yaw, want in ((0.0, 0.2 - r), (math.pi, 0.2 - r), (math.pi / 2, 0.5 - r)):
    got = A.free_travel(lay, 0.2, 0.5, yaw)
    assert abs(got - want) < 1e-9, (yaw, got, want)
# A heading that misses the block's corner by more than the radius passes it to the far wall.
assert abs(A.free_travel(lay, 0.2, 0.3, 0.0) - (1 - r - 0.2)) < 1e-9

env = ArenaEnv(obs_mode="vector")
world = KinematicWorld(env)
arena = compiled.arena_of(env)
rng = np.random.default_rng(0)
for _ in range(200):
    x, y = rng.uniform(0.05, 0.95, 2)
    if lay.obstacle_distance(x, y) < 0.03:
        continue
    yaw = float(rng.uniform(-math.pi, math.pi))
    env.reset(options={"goal": lay.goals[0], "start": (x, y, yaw)})
    world.reset(lay.goals[0], (x, y, yaw))
    want = A.free_travel(lay, x, y, yaw)
    got = (
        env.measure(Tok.NEAR_BORDER),
        world.measure(Tok.NEAR_BORDER),
        compiled._measure(3, x, y, yaw, 0.0, 0.0, arena.boxes, arena.settings),
    )
    assert max(abs(g - want) for g in got) < 1e-9, (x, y, yaw, want, got)
    # The other readings are the language's own.
    assert world.measure(Tok.NEAR_OBSTACLE) == lay.obstacle_distance(x, y)
print("ok")
"""


def test_the_reading_is_the_free_travel_ahead_in_every_world():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    r = subprocess.run(
        [sys.executable, "-c", CHECK], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-3000:]


def test_a_command_runs_under_it():
    prog = "examples/what_if/ahead_layouts.prog"
    args = ["generalise", prog, "--cases", "extra", "--per-case", "3", "--seed", "0"]
    r = subprocess.run(
        [sys.executable, "scripts/ahead_reading.py", *args, "--no-baseline", "--no-progress"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.splitlines()[-1].split()[:2] == ["extra", "3"]
