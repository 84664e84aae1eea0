"""A search's files: best.prog, result.json, the CEM curve, and the best program's video/.rrd."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from leaps_mj.atomic import staged, write_text
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.search import SearchResult, result_json
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import Trajectory, rollout
from leaps_mj.viz import plots


def search_files(video: bool, arena: bool, cem: bool = True) -> list[str]:
    """The files a search writes into its folder, result.json last (its presence means the
    search is complete): the videos unless ``--no-video``, arena.json with ``--arena``, the CEM
    curve unless no method ran (``cem`` False: ``search --from``)."""
    names = (
        ["best.prog"] + (["cem.png"] if cem else []) + (["best.mp4", "best.rrd"] if video else [])
    )
    return names + (["arena.json"] if arena else []) + ["result.json"]


def goal_arg(goals) -> str:
    """How ``--goal`` spells these goals: ``all`` or ``X,Y``."""
    return "all" if len(goals) > 1 else f"{goals[0][0]:g},{goals[0][1]:g}"


def eval_command(out: Path, result: SearchResult) -> str:
    """The ``leaps-mj eval`` command that reproduces the held-out figure exactly."""
    hc = result.config.heldout_config()
    arena = f" --arena {out / 'arena.json'}" if hc.arena is not None else ""
    return (
        f"leaps-mj eval {out / 'best.prog'} --mode {hc.mode} --per-corner {hc.per_corner} "
        f"--seed {hc.seed} --goal {goal_arg(result.config.goals)}{arena}"
    )


def write_search(
    out: Path, result: SearchResult, who: str, video: bool = True
) -> tuple[dict[str, Any], Trajectory]:
    """Writes a search's outputs into ``out``, all of them or none (result.json, whose presence
    means the search is complete, is renamed into place last); returns the result document and
    the logged episode (the best program from the first training start)."""
    cfg = result.config
    goal, start = result.pairs[0]
    arena = (result.arenas[0] if result.arenas else None) or cfg.arena
    env = ArenaEnv(obs_mode="vector", record_substeps=video, arena=arena.arena() if arena else None)
    logged = rollout(
        result.program, env, goal=goal, start=start, mode=cfg.fitness.mode, explain=True
    )
    command = eval_command(out, result) if cfg.heldout_per_corner > 0 else None
    doc = result_json(result, logged, command)
    names = search_files(video, cfg.arena is not None, cem=cfg.method != "program")
    with staged([out / n for n in names]) as tmps:
        files = dict(zip(names, tmps, strict=True))
        write_text(
            files["best.prog"],
            f"# found by: leaps-mj {who} --goal {goal_arg(cfg.goals)} --seed {cfg.seed} "
            + (f"--train-on {cfg.fitness.train_on} " if cfg.fitness.train_on != "corners" else "")
            + (f"--arena {out / 'arena.json'} " if cfg.arena is not None else "")
            + (
                f"--refine {cfg.refine.rounds} --chains {cfg.refine.chains} "
                f"--starts {cfg.refine.starts} --tune {cfg.refine.tune_evals} "
                if cfg.refine.rounds
                else "--refine 0 "  # refinement is on by default
                if who.split()[0] == "search"
                else ""
            )
            + f"({cfg.fitness.mode} mode)\n"
            + to_text(result.program)
            + "\n",
        )
        if "cem.png" in files:
            title = f"{who}, goal {goal_arg(cfg.goals)}, seed {cfg.seed}"
            plots.cem_curve(doc["iterations"], files["cem.png"], title)
        if video:
            from leaps_mj.viz.render import write_video
            from leaps_mj.viz.rerun_log import write_rrd

            write_video(logged, files["best.mp4"])
            write_rrd([logged], files["best.rrd"], env.layout)
        if cfg.arena is not None:
            write_text(files["arena.json"], json.dumps(cfg.arena.to_dict(), indent=1) + "\n")
        write_text(files["result.json"], json.dumps(doc, indent=1))
    return doc, logged
