"""scripts/research/probing_planner.py: a planner that reads only what a program can tell apart."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts" / "research"))

import probing_planner as pp  # noqa: E402

from leaps_mj.experiments.generalise import EnvCache  # noqa: E402
from leaps_mj.sim.cases import episodes  # noqa: E402


class Blurred:
    """The env, its readings changed wherever a threshold cannot tell (beyond each range)."""

    def __init__(self, env, rng):
        self.env, self.rng = env, rng
        self.actions = []

    def measure(self, kind):
        v = self.env.measure(kind)
        r = pp.PARAM_RANGES[kind]
        if v >= r.hi:
            return r.hi + self.rng.uniform(0.0, 1.0)
        if v <= r.lo:
            return r.lo * self.rng.uniform(0.0, 1.0)
        return v

    def primitive(self, move, turn):
        self.actions.append((move, turn))
        return self.env.primitive(move, turn)

    def __getattr__(self, name):
        return getattr(self.env, name)


def planner(env) -> pp.Planner:
    lay = env.layout
    return pp.Planner(lay.agent_radius, math.hypot(lay.xmax - lay.xmin, lay.ymax - lay.ymin) + 0.1)


def test_what_no_threshold_tells_apart_changes_nothing():
    envs = EnvCache()
    for e in episodes("extra", 3, 0):
        env = envs(e.arena)
        runs = []
        for seed in (1, 2):
            world = Blurred(env, np.random.default_rng(seed))
            runs.append((pp.episode(planner(env), world, e), world.actions))
        assert runs[0] == runs[1]
        assert len(runs[0][1]) == runs[0][0][2] > 0


def test_a_move_stays_inside_what_the_reading_vouches_for():
    env = EnvCache()(episodes("extra", 1, 0)[0].arena)
    p = planner(env)
    # far from the goal, facing it; the obstacle 0.15 away, the walls beyond their range
    move, _ = p.act((0.45, 0.30, 0.15, 0.25))
    assert 0.0 < move <= 0.15 - p.r - p.margin
    # nearer than any threshold tells: no MOVE until it faces back the way it came
    p.reset()
    assert p.act((0.45, 1.2, 0.08, 0.25))[0] == 0.0


def test_the_goal_is_where_every_reading_allows():
    env = EnvCache()(episodes("extra", 1, 0)[0].arena)
    p = planner(env)
    p.observe(0.30, 0.50, 0.30, 0.25)  # the goal 0.30 away, 0.50 rad to one side
    i, j = np.nonzero(p.goal_ok)
    x, y = p.gx[i, j], p.gy[i, j]
    assert np.all(np.abs(np.hypot(x, y) - 0.30) < pp.RES)
    assert np.all(np.abs(np.abs(np.arctan2(y, x)) - 0.50) < 0.1)
    p.yaw = 0.5  # turned towards one side: the goal is on that side, ahead
    p.observe(0.30, 0.30, 0.30, 0.25)
    i, j = np.nonzero(p.goal_ok)
    assert p.goal_ok.any() and np.all(np.arctan2(p.gy[i, j], p.gx[i, j]) > 0.0)


def run_script(*args):
    return subprocess.run(
        [sys.executable, "scripts/research/probing_planner.py", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )


def test_the_script_end_to_end():
    r = run_script("--per-case", "4", "--seed", "0")
    assert r.returncode == 0, r.stderr[-3000:]
    first, *split = r.stdout.strip().splitlines()
    assert first.startswith("extra 4 (seed 0): success ") and "crashes 0.0%" in first
    counts = [int(line.split(" of ")[-1]) for line in split]  # by a wall, the rest
    assert len(split) >= 1 and sum(counts) == 4


@pytest.mark.parametrize("args", [["--per-case", "0"], ["--case", "nowhere"], ["--seed", "x"]])
def test_bad_arguments_are_one_line_and_exit_2(args):
    r = run_script(*args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
