"""Draws the generalisation cases' first test episodes (docs/cases.png): a row per case.

.venv/bin/python scripts/case_gallery.py [--per-case 5] [--seed 0] [--out docs/cases.png]
"""

from __future__ import annotations

import argparse

from leaps_mj.sim.cases import CASES, episodes
from leaps_mj.viz.plots import case_gallery


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-case", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="docs/cases.png")
    args = p.parse_args()
    gallery = {name: episodes(name, args.per_case, args.seed) for name in CASES}
    print(case_gallery(gallery, args.out))


if __name__ == "__main__":
    main()
