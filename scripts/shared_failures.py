"""Which test episodes of a generalisation case each program fails, and how far they overlap.

.venv/bin/python scripts/shared_failures.py PROG [PROG ...] [--case extra] [--per-case N] [--seed S]

Runs each program on the same test episodes as ``leaps-mj generalise`` (cyclic mode, MuJoCo) and
prints its failures, the episodes every program fails, and the success of picking, episode by
episode, the best of them: a bound that needs hindsight, not a program. Few shared failures say
the programs fail on different episodes rather than on ones no program of theirs solves.
"""

from __future__ import annotations

import sys

import numpy as np

# the commands' error boundary and argument checks: one line and exit 2 for bad input, 130 on
# Ctrl-C, the traceback for a bug
from leaps_mj.cli import _int_in, _Parser, _read_program, _seed, boundary
from leaps_mj.experiments.generalise import run_case
from leaps_mj.sim.cases import CASES, episodes


def failures(program, eps: list) -> np.ndarray:
    """Per episode, whether ``program`` failed it (scored as the suite scores)."""
    ours, _, _ = run_case(program, None, eps, "cyclic")
    return np.array([not s.success for s in ours])


def main() -> int:
    p = _Parser(prog="shared_failures.py", description=__doc__.splitlines()[0])
    p.add_argument("programs", nargs="+")
    p.add_argument("--case", default="extra", choices=list(CASES))
    p.add_argument("--per-case", type=_int_in(1), default=250)
    p.add_argument("--seed", type=_seed, default=0)
    args = p.parse_args()
    programs = [_read_program(f) for f in args.programs]  # every file read before any run
    eps = episodes(args.case, args.per_case, args.seed)
    failed = np.array([failures(prog, eps) for prog in programs])
    n = len(eps)
    for f, row in zip(args.programs, failed, strict=True):
        print(f"{row.sum():4d} of {n} failed  {f}")
    print(f"{failed.all(axis=0).sum():4d} of {n} failed by every program")
    print(f"best of them, episode by episode: {1 - failed.all(axis=0).mean():.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "shared_failures.py"))
