"""A search's ``result.json``: the document written, and old documents read in today's names."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from leaps_mj.dsl.ast import Program, walk
from leaps_mj.dsl.printer import to_line, to_text
from leaps_mj.dsl.simplify import simplify
from leaps_mj.errors import UserError
from leaps_mj.search.evaluate import EvalReport
from leaps_mj.search.fitness import ProgramScore
from leaps_mj.search.refine import RefineResult
from leaps_mj.search.search import SearchResult

RESULT_SCHEMA = 2
"""2: the names of issue 37 (``refined_programs``, ``tuned_first``, ``heldout_cem_best``,
``RefineConfig.programs``, the tunings as ``TuneConfig``s); 1 is read as 2 by
:func:`read_result`."""


def _heldout_json(r: EvalReport | None) -> dict | None:
    if r is None:
        return None
    doc = r.to_json()
    doc.pop("episodes")
    return doc


def _refine_json(r: RefineResult | None) -> dict | None:
    if r is None:
        return None
    return {
        "start": {"line": to_line(r.start.program), "fitness": asdict(r.start.score)},
        "pruned": {"line": to_line(r.pruned.program), "fitness": asdict(r.pruned.score)},
        "best": {"line": to_line(r.best.program), "fitness": asdict(r.best.score)},
        "improved": r.best is not r.start,
        "origin": r.origin,
        "training_starts": r.training_starts,
        "rounds": [asdict(x) for x in r.rounds],
        "evaluations": r.evaluations,
        "seconds": r.seconds,
    }


def length(program: Program) -> dict[str, int]:
    """A program's length: statements and tokens."""
    return {"statements": sum(1 for _ in walk(program.body)), "tokens": len(program)}


def program_json(program: Program, score: ProgramScore, z: np.ndarray | None) -> dict[str, Any]:
    """A program as ``result.json`` records it: printed, simplified, its length and score."""
    simple = simplify(program).program
    return {
        "text": to_text(program),
        "line": to_line(program),
        "simplified": to_text(simple),
        "length": length(program),
        "simplified_length": length(simple),
        "fitness": asdict(score),
        "latent": None if z is None else [float(v) for v in z],
    }


def result_json(r: SearchResult, logged=None, eval_command: str | None = None) -> dict[str, Any]:
    """The ``result.json`` document (``logged``: the best program's episode from a start)."""
    doc: dict[str, Any] = {
        "schema_version": RESULT_SCHEMA,
        "mode": r.config.fitness.mode,
        "goals": [list(g) for g in r.config.goals],
        "seed": r.config.seed,
        "heldout_seed": r.config.heldout_seed,
        "config": r.config.to_dict(),
        "episode_budget": r.config.episode_budget if r.config.method != "program" else None,
        "method": r.config.method,
        "init": r.init,
        "sources": r.sources,
        "best": program_json(
            r.final.program, r.final.score, r.cem.best.z if r.final is r.cem.best else None
        ),
        "best_mujoco_fitness": None if r.mujoco_score is None else asdict(r.mujoco_score),
        "cem_best": program_json(r.cem.best.program, r.cem.best.score, r.cem.best.z),
        "tuned_first": r.tuned_first,
        "refine": _refine_json(r.refined),
        "refined_programs": [
            {
                "origin": x.origin,
                "start": {"line": to_line(x.start.program), "fitness": asdict(x.start.score)},
                "best": {"line": to_line(x.best.program), "fitness": asdict(x.best.score)},
                "chosen_on": None if x.chosen_on is None else asdict(x.chosen_on),
                "tuned": None
                if x.tuned is None
                else {"line": to_line(x.tuned.program), "fitness": asdict(x.tuned.score)},
                "evaluations": x.evaluations,
                "seconds": x.seconds,
            }
            for x in r.refinements
        ],
        "iterations": [asdict(i) for i in r.cem.iterations],
        "evaluations": r.evaluations,
        "distinct_programs": r.distinct,
        "primitives": r.primitives,
        "seconds": r.seconds,
        "cem_seconds": r.cem.seconds,
        "training_starts": [
            {"goal": list(g), "start": list(s)}
            | ({"arena": v.to_dict()} if v is not None and v != r.config.arena else {})
            for (g, s), v in zip(r.pairs, r.arenas or [None] * len(r.pairs), strict=True)
        ],
        "heldout": _heldout_json(r.heldout),
        "heldout_cem_best": _heldout_json(r.heldout_cem_best),
        "eval_command": eval_command,
    }
    if logged is not None:
        doc["logged_episode"] = {
            "start": list(logged.start),
            "final": list(logged.final),
            "goal": list(logged.goal),
            "return": logged.episode_return,
            "success": logged.success,
            "trajectory": logged.poses.tolist(),
        }
    return doc


# --- reading: old names in today's -------------------------------------------------------------

_RENAMED_V1 = {
    "refine_starts": "refined_programs",
    "polished": "tuned_first",
    "heldout_before_polish": "heldout_cem_best",
}
"""Top-level keys of schema 1 and their names since."""


def _refine_config_v1(old: dict[str, Any]) -> dict[str, Any]:
    """A schema-1 ``config.refine`` in today's names: the tunings grouped as TuneConfigs."""
    new = dict(old)
    moves = {"starts": "programs", "polish_top": "finalists", "tune_top": "choice_tuned"}
    for a, b in moves.items():
        if a in new:
            new[b] = new.pop(a)
    if "polish_per_corner" in new:
        new["round_tuning_per_corner"] = new.pop("polish_per_corner")
    if "polish_evals" in new or "polish_sigma" in new:  # schema 1's defaults where one is missing
        evals, sigma = new.pop("polish_evals", 6000), new.pop("polish_sigma", 0.15)
        new["round_tuning"] = {"evals": evals, "sigma": sigma}
    if "tune_evals" in new or "tune_sigma" in new:
        evals, sigma = new.pop("tune_evals", 200_000), new.pop("tune_sigma", 0.05)
        new["choice_tuning"] = {"evals": evals, "sigma": sigma}
    return new


def upgrade_result(doc: dict[str, Any]) -> dict[str, Any]:
    """A ``result.json`` document in today's schema (schema 1 renamed; 2 as it is)."""
    if doc.get("schema_version") == RESULT_SCHEMA:
        return doc
    if doc.get("schema_version") != 1:
        raise ValueError(f"result.json schema {doc.get('schema_version')!r} is not 1 or 2")
    new = {_RENAMED_V1.get(k, k): v for k, v in doc.items()}
    new["schema_version"] = RESULT_SCHEMA
    cfg = dict(new.get("config") or {})
    if "start" in cfg:
        cfg["from_program"] = cfg.pop("start")
    cem = dict(cfg.get("cem") or {})
    if "polish_evals" in cem or "polish_sigma" in cem:
        cfg["tune_first"] = {
            "evals": cem.pop("polish_evals", 0),
            "sigma": cem.pop("polish_sigma", 0.1),
        }
        cfg["cem"] = cem
    if "refine" in cfg:
        cfg["refine"] = _refine_config_v1(cfg["refine"])
    new["config"] = cfg
    return new


def read_result(path: str | Path) -> dict[str, Any]:
    """A search's ``result.json`` (or a baseline's), in today's schema whatever wrote it.

    Raises:
        UserError: The file cannot be read, is not JSON, or is of an unknown schema.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: not a result.json ({e})") from None
    if not isinstance(doc, dict):
        raise UserError(f"{path}: not a result.json (a JSON object)")
    try:
        return upgrade_result(doc)
    except ValueError as e:
        raise UserError(f"{path}: {e}") from None
