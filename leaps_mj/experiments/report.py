"""The sweep's report, rebuilt from ``results.jsonl`` alone: table.md, table.csv and figures."""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from leaps_mj.atomic import staged, write_text
from leaps_mj.experiments.records import RecordError
from leaps_mj.experiments.validate import RESULTS, read_results
from leaps_mj.sim.variants import BASE

COLUMNS = (
    ("vae", "VAE"),
    ("tries", "tries"),
    ("token_loss", "token loss"),
    ("param_mse", "param MSE"),
    ("token_acc", "token acc"),
    ("program_acc", "program acc"),
    ("cem_return_mean", "CEM return"),
    ("cem_return_std", "+-"),
    ("cem_return_best", "best CEM return"),
    ("heldout_success", "held-out success"),
    ("return_fraction", "return / bound"),
    ("tokens", "program tokens"),
    ("searches", "searches"),
)

REFERENCE_NOTE = (
    "Not like-for-like with the reference's table: its CEM return was each search's return from "
    "one start, ours is the best program's mean return on its training starts (64 per corner); "
    "its losses are in its own units, ours are the last epoch's training losses (token "
    "cross-entropy per token, parameter MSE in units of each range); held-out success is judged "
    "on unseen starts, which the reference did not report."
)


@dataclass
class VaeRow:
    vae: str
    tries: int
    """Trainings of the VAE: 1, more where one fell below the sweep's floor and a fresh seed was
    tried (the row is the best try's)."""
    token_loss: float
    param_mse: float
    token_acc: float
    program_acc: float
    cem_return_mean: float
    cem_return_std: float
    cem_return_best: float
    heldout_success: float
    return_fraction: float
    tokens: float
    searches: int


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def rows(lines: list[dict]) -> list[VaeRow]:
    """One row per VAE, from its own line and the ``ok`` lines of its CEM searches."""
    ok = {r["unit"]: r for r in lines if r["status"] == "ok"}
    out = []
    for unit, r in sorted(ok.items()):
        if r["kind"] != "vae":
            continue
        last = r["outputs"]["history"][-1]
        cems = [
            c["outputs"] for u, c in ok.items() if c["kind"] == "cem" and u.startswith(unit + "/")
        ]
        returns = np.array([c["fitness"]["mean_return"] for c in cems], float)

        out.append(
            VaeRow(
                vae=unit,
                tries=len(r["outputs"].get("tries", [None])),
                token_loss=last["loss/token"],
                param_mse=last["loss/param"],
                token_acc=r["outputs"]["test"]["token_acc"],
                program_acc=r["outputs"]["test"]["program_acc"],
                cem_return_mean=_mean(returns),
                cem_return_std=float(returns.std()) if cems else math.nan,
                cem_return_best=float(returns.max()) if cems else math.nan,
                heldout_success=_mean([c["heldout"]["success_rate"] for c in cems]),
                return_fraction=_mean([c["heldout"]["mean_return_fraction"] for c in cems]),
                tokens=_mean([c["length"]["tokens"] for c in cems]),
                searches=len(cems),
            )
        )
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def table_md(table: list[VaeRow]) -> str:
    head = "| " + " | ".join(title for _, title in COLUMNS) + " |"
    rule = "|" + "---|" * len(COLUMNS)
    body = ["| " + " | ".join(_fmt(getattr(r, k)) for k, _ in COLUMNS) + " |" for r in table]
    return "\n".join([head, rule, *body, "", REFERENCE_NOTE, ""])


def table_csv(table: list[VaeRow]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([k for k, _ in COLUMNS])
    for r in table:
        w.writerow([getattr(r, k) for k, _ in COLUMNS])
    return buf.getvalue()


def write_report(out: Path) -> list[VaeRow]:
    """Rebuilds ``table.md``, ``table.csv``, ``vae_losses.png``, ``cem_curves.png``,
    ``trajectories.png`` (every search's best program from a held-out start, all four goals) and
    ``ppo_quiver.png`` (final poses of the meta-controllers' own programs) in ``out`` from
    ``out/results.jsonl``."""
    from leaps_mj.viz import plots

    lines = read_results(out / RESULTS, repair=False)  # a report never rewrites the results
    if not lines:
        raise RecordError(f"{out / RESULTS}: holds no results record; nothing to report")
    table = rows(lines)
    names = ("table.md", "table.csv", "vae_losses.png", "cem_curves.png")
    names += ("trajectories.png", "ppo_quiver.png")
    # All of them or none: an interrupted report leaves the last one whole.
    with staged([out / n for n in names]) as tmps:
        tmp = dict(zip(names, tmps, strict=True))
        write_text(tmp["table.md"], table_md(table))
        write_text(tmp["table.csv"], table_csv(table))
        ok = [r for r in lines if r["status"] == "ok"]
        histories = {r["unit"]: r["outputs"]["history"] for r in ok if r["kind"] == "vae"}
        curves = {r["unit"]: r["outputs"]["curve"] for r in ok if r["kind"] == "cem"}
        plots.vae_losses(histories, tmp["vae_losses.png"])
        plots.cem_curves(curves, tmp["cem_curves.png"])
        layout = BASE.layout
        # Every figure is drawn, empty where no unit has finished yet: the set is one report's.
        episodes = [e for r in ok if r["kind"] == "cem" for e in r["outputs"].get("episodes", [])]
        n = sum(1 for r in ok if r["kind"] == "cem")
        title = f"{n} searches: each best program from its first held-out start"
        plots.trajectories([(title, episodes)], layout, tmp["trajectories.png"])
        finals = [f for r in ok if r["kind"] == "ppo" for f in r["outputs"].get("finals", [])]
        n = sum(1 for r in ok if r["kind"] == "ppo")
        wins = np.array([f["success"] for f in finals], bool)
        share = f": {100 * wins.mean():.1f}% success" if finals else ""
        plots.final_poses(
            np.array([f["final"] for f in finals], float).reshape(-1, 3),
            wins,
            layout,
            tmp["ppo_quiver.png"],
            f"{n} meta-controllers, their own programs on {len(finals)} fresh episodes{share}",
        )
    return table
