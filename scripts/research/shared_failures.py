"""Which test episodes of a generalisation case each program fails, and how far they overlap.

.venv/bin/python scripts/research/shared_failures.py PROG [PROG ...] [--case extra]
    [--per-case N] [--seed S] [--wall-gap G]

Runs each program on the same test episodes as ``leaps-mj generalise`` (cyclic mode, MuJoCo) and
prints its failures, the episodes every program fails, and the success of picking, episode by
episode, the best of them: a bound that needs hindsight, not a program. Few shared failures say
the programs fail on different episodes rather than on ones no program of theirs solves.

With ``--wall-gap G`` each program's success is also split between the episodes where some
obstacle stands less than G from a wall (one that the disc, running along that wall, meets with
no room, or barely room, to pass between the two) and the rest, and its crashes are counted by
what they hit: such an obstacle, or one in the open.
"""

from __future__ import annotations

import math
import sys

import numpy as np

# the commands' error boundary and argument checks: one line and exit 2 for bad input, 130 on
# Ctrl-C, the traceback for a bug
from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, float_in, int_in, read_program, seed_value
from leaps_mj.experiments.generalise import EnvCache
from leaps_mj.sim.cases import CASES, episodes
from leaps_mj.sim.rollout import rollout


def runs(program, eps: list, envs: EnvCache) -> list:
    """The program's trajectory on each episode, as the suite runs it."""
    return [rollout(program, envs(e.arena), goal=e.goal, start=e.start, mode="cyclic") for e in eps]


def wall_gap(box, size: tuple[float, float]) -> float:
    """The gap between ``box`` and the nearest wall of a floor of ``size`` (0: touching)."""
    w, h = size
    return max(min(box.cx - box.hx, w - box.cx - box.hx, box.cy - box.hy, h - box.cy - box.hy), 0)


def by_a_wall(eps: list, gap: float) -> np.ndarray:
    """For each episode, whether some obstacle stands nearer than ``gap`` to a wall."""
    return np.array([any(wall_gap(b, e.arena.size) < gap for b in e.arena.obstacles) for e in eps])


def by_walls(trajectories: list, eps: list, gap: float) -> str:
    """Success apart on the episodes with an obstacle nearer than ``gap`` to a wall and on the
    rest, and the crashes by what they hit (the obstacle nearest the disc where it stopped)."""
    near = by_a_wall(eps, gap)
    won = np.array([t.success for t in trajectories])
    hit = [0, 0]  # by a wall, in the open
    for t, e in zip(trajectories, eps, strict=True):
        if t.crashed:
            x, y = t.poses[-1, :2]
            box = min(e.arena.obstacles, key=lambda b: b.distance(x, y))
            hit[wall_gap(box, e.arena.size) >= gap] += 1

    def rate(group: np.ndarray) -> str:
        return f"{won[group].mean():.1%} of {group.sum()}" if group.any() else "none"

    return (
        f"     with an obstacle within {gap:g} of a wall: {rate(near)}; the rest: {rate(~near)}; "
        f"crashes into one by a wall: {hit[0]}, in the open: {hit[1]}"
    )


def main() -> int:
    p = Parser(prog="shared_failures.py", description=__doc__.splitlines()[0])
    p.add_argument("programs", nargs="+")
    p.add_argument("--case", default="extra", choices=list(CASES))
    p.add_argument("--per-case", type=int_in(1), default=250)
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--wall-gap", type=float_in(0.0, math.inf, lo_open=True), default=None)
    args = p.parse_args()
    programs = [read_program(f) for f in args.programs]  # every file read before any run
    eps, envs = episodes(args.case, args.per_case, args.seed), EnvCache()
    n, failed = len(eps), []
    for f, prog in zip(args.programs, programs, strict=True):
        trajectories = runs(prog, eps, envs)
        failed.append([not t.success for t in trajectories])
        print(f"{sum(failed[-1]):4d} of {n} failed  {f}")
        if args.wall_gap is not None:
            print(by_walls(trajectories, eps, args.wall_gap))
    failed = np.array(failed)
    print(f"{failed.all(axis=0).sum():4d} of {n} failed by every program")
    print(f"best of them, episode by episode: {1 - failed.all(axis=0).mean():.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "shared_failures.py"))
