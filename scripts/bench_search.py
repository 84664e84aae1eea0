"""Search speed against its targets: a default single-corner search in 60 s, --goal all in 4 min.

    .venv/bin/python scripts/bench_search.py            # one corner, (1, 1)
    .venv/bin/python scripts/bench_search.py --all      # also all four corners (~3 minutes more)
    .venv/bin/python scripts/bench_search.py --json

Each case runs `leaps-mj search` with its defaults (the shipped VAE and meta-controller, 250
held-out starts per corner, video and Rerun log included) as a user would, in a fresh process,
and prints the wall time, the ratio to the target (below 1.0 meets it), the program episodes
per second and the held-out success. Timings drift ~20% on a shared VM: compare ratios of one run.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import describe  # scripts/machine.py

from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, seed_value

TARGETS = {"1,1": 60.0, "all": 240.0}


def run(goal: str, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "search"
        cmd = [
            sys.executable,
            "-m",
            "leaps_mj.cli",
            "search",
            "--goal",
            goal,
            "--seed",
            str(seed),
            "--out",
            str(out),
            "--no-progress",
        ]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        doc = json.loads((out / "result.json").read_text())
    return {
        "goal": goal,
        "wall_s": wall,
        "target_s": TARGETS[goal],
        "ratio_to_target": wall / TARGETS[goal],
        "program_episodes": doc["evaluations"],
        "episodes_per_s": doc["evaluations"] / doc["seconds"],
        "heldout_success": doc["heldout"]["overall"]["success_rate"],
        "tokens": doc["best"]["length"]["tokens"],
    }


def main() -> int:
    p = Parser(prog="bench_search.py", description=__doc__.splitlines()[0])
    p.add_argument("--all", action="store_true", help="also time --goal all")
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    rows = [run("1,1", args.seed)] + ([run("all", args.seed)] if args.all else [])
    if args.json:
        print(json.dumps({"schema_version": 1, "machine": describe(), "rows": rows}))
        return 0
    for r in rows:
        print(
            f"search --goal {r['goal']:<4} {r['wall_s']:7.1f} s  target {r['target_s']:.0f} s  "
            f"ratio {r['ratio_to_target']:.2f}  {r['episodes_per_s']:.0f} program episodes/s  "
            f"held-out success {100 * r['heldout_success']:.1f}%  ({r['tokens']} tokens)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "bench_search.py"))
