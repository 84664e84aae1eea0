"""Which test episodes of a generalisation case each program fails, and how far they overlap.

.venv/bin/python scripts/shared_failures.py PROG [PROG ...] [--case extra] [--per-case N] [--seed S]

Runs each program on the same test episodes as ``leaps-mj generalise`` (cyclic mode, MuJoCo) and
prints its failures, the episodes every program fails, and the success of picking, episode by
episode, the best of them: a bound that needs hindsight, not a program. Few shared failures say
the programs fail on different episodes rather than on ones no program of theirs solves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from leaps_mj.dsl.parser import parse
from leaps_mj.experiments.generalise import run_case
from leaps_mj.sim.cases import CASES, episodes


def failures(path: str, eps: list) -> np.ndarray:
    """Per episode, whether the program in ``path`` failed it (scored as the suite scores)."""
    ours, _, _ = run_case(parse(Path(path).read_text(), path), None, eps, "cyclic")
    return np.array([not s.success for s in ours])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("programs", nargs="+")
    p.add_argument("--case", default="extra", choices=list(CASES))
    p.add_argument("--per-case", type=int, default=250)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    eps = episodes(args.case, args.per_case, args.seed)
    failed = np.array([failures(f, eps) for f in args.programs])
    n = len(eps)
    for f, row in zip(args.programs, failed, strict=True):
        print(f"{row.sum():4d} of {n} failed  {f}")
    print(f"{failed.all(axis=0).sum():4d} of {n} failed by every program")
    print(f"best of them, episode by episode: {1 - failed.all(axis=0).mean():.1%}")


if __name__ == "__main__":
    main()
