"""Draws the generalisation cases' first test episodes (docs/cases.png): a row per case.

.venv/bin/python scripts/case_gallery.py [--per-case 5] [--seed 0] [--out docs/cases.png]
"""

from __future__ import annotations

import sys

# the commands' error boundary and argument checks (one line and exit 2 for bad input)
from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, int_in, out_file, seed_value
from leaps_mj.sim.cases import CASES, episodes
from leaps_mj.viz.plots import case_gallery


def main() -> int:
    p = Parser(prog="case_gallery.py", description=__doc__.splitlines()[0])
    p.add_argument("--per-case", type=int_in(1), default=5)
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--out", type=out_file(".png"), default="docs/cases.png")
    args = p.parse_args()
    gallery = {name: episodes(name, args.per_case, args.seed) for name in CASES}
    print(case_gallery(gallery, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "case_gallery.py"))
