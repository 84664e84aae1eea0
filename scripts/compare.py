"""Every search method and baseline under one budget, judged with one held-out yardstick.

    .venv/bin/python scripts/compare.py --goal 1,1 --seed 0 --out runs/compare_11
    .venv/bin/python scripts/compare.py --goal all --seed 0 --out runs/compare_all

Runs, into OUT/<method>/: `leaps-mj search` as a user runs it (CEM from the shipped
meta-controller, then the refinement), the same with `--refine 0` (CEM alone), and the
baselines `cem-prior`, `random`, `hill-climb` at CEM's program-episode budget, the neural
PPO policy on primitives (the shipped one, or --train-neural to train one here), and the
meta-controller alone (its own program for each held-out start, no search). A method whose
result.json is there already is not run again, so an interrupted comparison resumes. Prints the
table and writes OUT/compare.md and OUT/compare.json (its rows, and the command; the README's
results table is rendered from docs/results/compare_all.json, a copy of one).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from leaps_mj.atomic import write_text

# the commands' error boundary and argument checks (one line and exit 2 for bad input)
from leaps_mj.cli import boundary
from leaps_mj.cli import main as leaps_mj
from leaps_mj.cli.args import Parser, corners, int_in, seed_value
from leaps_mj.search.result import read_result

METHODS = ("search", "cem-meta", "cem-prior", "random", "hill-climb")


def _run(out: Path, argv: list[str]) -> dict:
    """The command's result.json, run first unless an earlier comparison left it (read in
    today's names, whichever version wrote it)."""
    if not (out / "result.json").exists():
        code = leaps_mj(argv)
        if code in (2, 130):  # bad input or Ctrl-C: the command has said so in its one line
            raise SystemExit(code)
        if code != 0:
            sys.exit(f"compare.py: {' '.join(argv)} exited {code}")
    if argv[:2] == ["baseline", "ppo-neural"]:
        return json.loads((out / "result.json").read_text())
    return read_result(out / "result.json")


def _meta_alone(out: Path, goal: str, seed: int, per_corner: int) -> dict:
    """Held-out figures of the shipped meta-controller with no search."""
    path = out / "result.json"
    if path.exists():
        return json.loads(path.read_text())
    import torch

    from leaps_mj.search.evaluate import EvalConfig
    from leaps_mj.search.ppo import heldout_report, load_meta_controller
    from leaps_mj.search.search import HELDOUT_OFFSET
    from leaps_mj.sim.arena import load_arena
    from leaps_mj.vae import load_vae

    torch.set_num_threads(1)
    goals = corners(goal, load_arena().layout.goals)
    vae = load_vae()
    mc = load_meta_controller(None, vae)
    cfg = EvalConfig(per_corner=per_corner, seed=seed + HELDOUT_OFFSET, mode="cyclic", goals=goals)
    report, lengths = heldout_report(mc, vae, cfg)
    doc = report.to_json()
    doc.pop("episodes")
    result = {
        "method": "meta-controller alone",
        "heldout": doc,
        "lengths": lengths,
        "env_primitives": mc.card.get("env_primitives"),
        "seconds": mc.card.get("seconds"),
    }
    out.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(result, indent=1))
    return result


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f}%"


def _row(name: str, doc: dict, mc_primitives: int | None) -> dict:
    h = doc["heldout"]
    best = doc.get("best")
    row = {
        "method": name,
        "corners": {f"{c['goal'][0]:g},{c['goal'][1]:g}": c["success_rate"] for c in h["corners"]},
        "success": h["overall"]["success_rate"],
        "clear": h["overall"]["clear_success"],
        "blocked": h["overall"]["blocked_success"],
        "return": h["overall"]["mean_return"],
        "path_ratio": h["overall"].get("median_path_ratio"),
        "statements": best["length"]["statements"] if best else None,
        "tokens": best["length"]["tokens"] if best else None,
        "evaluations": doc.get("evaluations"),
        "primitives": doc.get("primitives") or doc.get("env_primitives") or doc.get("env_steps"),
        "seconds": doc.get("seconds"),
    }
    if name in ("search", "cem-meta") and mc_primitives:
        row["primitives"] = (row["primitives"] or 0) + mc_primitives  # its training counts too
    if name == "meta-controller alone":
        row["tokens"] = doc["lengths"]["mean_tokens"]
    return row


def table(rows: list[dict]) -> list[str]:
    corners = list(rows[0]["corners"])
    head = [
        "method",
        *[f"({c})" for c in corners],
        "overall",
        "clear",
        "blocked",
        "return",
        "stmts",
        "tokens",
        "program episodes",
        "primitives",
        "wall s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [
            r["method"],
            *[_pct(r["corners"].get(c)) for c in corners],
            _pct(r["success"]),
            _pct(r["clear"]),
            _pct(r["blocked"]),
            f"{r['return']:.2f}",
            "-" if r["statements"] is None else str(r["statements"]),
            "-" if r["tokens"] is None else f"{r['tokens']:.0f}",
            "-" if r["evaluations"] is None else f"{r['evaluations']:,}",
            "-" if r["primitives"] is None else f"{r['primitives']:,}",
            "-" if r["seconds"] is None else f"{r['seconds']:.0f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main() -> int:
    p = Parser(prog="compare.py", description=__doc__.splitlines()[0])
    p.add_argument("--goal", default="1,1", help="X,Y or all")
    p.add_argument("--seed", type=seed_value, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--budget", type=int_in(1), default=None, help="program episodes per method")
    p.add_argument("--heldout-per-corner", type=int_in(1), default=1000)
    p.add_argument("--train-neural", action="store_true", help="train the PPO policy here")
    args = p.parse_args()
    out = Path(args.out)
    # What every method shares; the neural policy's budget is primitives, not program episodes.
    judged = ["--goal", args.goal, "--seed", str(args.seed)]
    judged += ["--heldout-per-corner", str(args.heldout_per_corner), "--no-progress"]
    common = judged + (["--budget", str(args.budget)] if args.budget else [])
    docs = {}
    for m in METHODS:
        d = out / m
        if m == "search":
            argv = ["search", "--out", str(d), *common]
        elif m == "cem-meta":
            argv = ["search", "--refine", "0", "--out", str(d), *common]
        else:
            argv = ["baseline", m, "--out", str(d), *common, "--no-video"]
        docs[m] = _run(d, argv)
    neural = ["baseline", "ppo-neural", "--out", str(out / "ppo-neural"), *judged]
    if not args.train_neural:
        from leaps_mj.search.neural import shipped_neural_path

        neural += ["--policy", str(shipped_neural_path())]
    docs["ppo-neural"] = _run(out / "ppo-neural", neural)
    if not args.train_neural:
        card = json.loads(shipped_neural_path().with_suffix(".json").read_text())
        docs["ppo-neural"]["env_steps"] = card["env_steps"]
        docs["ppo-neural"]["seconds"] = card["seconds"]
    docs["meta-controller alone"] = _meta_alone(
        out / "meta-alone", args.goal, args.seed, args.heldout_per_corner
    )
    mc_prims = docs["meta-controller alone"].get("env_primitives")
    rows = [_row(name, doc, mc_prims) for name, doc in docs.items()]
    lines = table(rows)
    print("\n".join(lines))
    write_text(out / "compare.md", "\n".join(lines) + "\n")
    doc = {
        "schema_version": 1,
        "command": " ".join(["scripts/compare.py", *sys.argv[1:]]),
        "goal": args.goal,
        "seed": args.seed,
        "heldout_per_corner": args.heldout_per_corner,
        "rows": rows,
    }
    write_text(out / "compare.json", json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "compare.py"))
