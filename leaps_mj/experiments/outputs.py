"""The files the commands that find programs write: a search's folder (best.prog, result.json,
the CEM curve, the best program's video and .rrd), a tuned program, a neural baseline's run."""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

from leaps_mj.atomic import staged, write_text
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.result import result_json
from leaps_mj.search.search import SearchResult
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


def refine_options(refine) -> str:
    """The options that set a refinement as the header of best.prog names them."""
    return (
        f"--refine {refine.rounds} --chains {refine.chains} --programs {refine.programs} "
        f"--tune {refine.choice_tuning.evals}"
    )


def shell_word(text: str | Path) -> str:
    """``text`` as one word a POSIX shell reads back as ``text``, on one line: ``shlex.quote``
    for printable text, else bash's ``$'...'`` with every character that is not printable
    escaped. A header comment that names a path so can never end before the line does (a path
    with a newline in it would otherwise put its tail into the program)."""
    text = str(text)
    if text.isprintable():
        return shlex.quote(text)
    out = []
    for c in text:
        if c in "\\'":
            out.append("\\" + c)
        elif c.isprintable():
            out.append(c)
        elif c in _ESCAPES:
            out.append(_ESCAPES[c])
        elif ord(c) < 0x80:  # bash's \x is a byte; \u writes a character as UTF-8
            out.append(f"\\x{ord(c):02x}")
        elif 0xDC80 <= ord(c) <= 0xDCFF:  # a byte of a name that was not UTF-8 (surrogateescape)
            out.append(f"\\x{ord(c) - 0xDC00:02x}")
        elif ord(c) < 0x10000:
            out.append(f"\\u{ord(c):04x}")
        else:
            out.append(f"\\U{ord(c):08x}")
    return "$'" + "".join(out) + "'"


_ESCAPES = {"\n": "\\n", "\t": "\\t", "\r": "\\r"}


def eval_command(out: Path, result: SearchResult) -> str:
    """The ``leaps-mj eval`` command that reproduces the held-out figure exactly."""
    hc = result.config.heldout_config()
    arena = f" --arena {shell_word(out / 'arena.json')}" if hc.arena is not None else ""
    return (
        f"leaps-mj eval {shell_word(out / 'best.prog')} --mode {hc.mode} --per-corner "
        f"{hc.per_corner} --seed {hc.seed} --goal {goal_arg(result.config.goals)}{arena}"
    )


def found_by(who: str, cfg, out: Path) -> str:
    """best.prog's header line: the command that found it (``who``: the command and the options
    given, its words quoted already; ``cfg``: its ``SearchConfig``)."""
    return (
        f"# found by: leaps-mj {who} --goal {goal_arg(cfg.goals)} --seed {cfg.seed} "
        + (f"--train-on {cfg.fitness.train_on} " if cfg.fitness.train_on != "corners" else "")
        + (f"--arena {shell_word(out / 'arena.json')} " if cfg.arena is not None else "")
        + (
            refine_options(cfg.refine) + " "
            if cfg.refine.rounds
            else "--refine 0 "  # refinement is on by default
            if who.split()[0] == "search"
            else ""
        )
        + f"({cfg.fitness.mode} mode)"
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
            files["best.prog"], found_by(who, cfg, out) + "\n" + to_text(result.program) + "\n"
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


# --- leaps-mj tune ------------------------------------------------------------------------------


def tune_judge_command(out: Path, cfg, arena_path: str | None) -> str:
    """The command that judges a tuned program on episodes its tuning never saw (``cfg``: a
    ``TuneProgramConfig``)."""
    mode = cfg.fitness.mode
    if cfg.fitness.train_on != "corners":
        return f"leaps-mj generalise {shell_word(out)} --per-case 250 --seed 0" + (
            "" if mode == "cyclic" else f" --mode {mode}"
        )
    judge = f"leaps-mj eval {shell_word(out)} --mode {mode} --per-corner 1000 --seed 1000000"
    judge += "" if len(cfg.goals) > 1 else f" --goal {goal_arg(cfg.goals)}"
    return judge + ("" if arena_path is None else f" --arena {shell_word(arena_path)}")


def tune_header(
    source: str, cfg, result, judge: str, arena_path: str | None, given: dict
) -> list[str]:
    """The comment lines above a tuned program: the command that made it, what the tuning did,
    and how to judge it. ``given``: the options set otherwise than by default, by name."""
    fit = cfg.fitness
    who = f"leaps-mj tune {shell_word(source)} --train-on {fit.train_on} --seed {fit.seed}"
    who += "" if len(cfg.goals) > 1 else f" --goal {goal_arg(cfg.goals)}"
    who += "" if arena_path is None else f" --arena {shell_word(arena_path)}"
    for dest, value in given.items():
        who += f" --{dest.replace('_', '-')} {value}"
    b, a = result.before, result.after
    return [
        f"# tuned by: {who}",
        f"# CMA-ES on {result.episodes} training episodes, {result.parameters} parameters, the "
        f"structure as written: training success {100 * b.success_rate:.1f}% -> "
        f"{100 * a.success_rate:.1f}% ({result.evaluations} program episodes, "
        f"{result.seconds:.0f} s)",
        f"# judge it on episodes it never saw: {judge}",
    ]


def write_tuned(out: Path, header: list[str], program) -> None:
    """The tuned program under its header, written whole (the folder made if missing)."""
    with staged([out]) as (tmp,):
        write_text(tmp, "\n".join(header) + "\n" + to_text(program) + "\n")


# --- leaps-mj baseline ppo-neural ---------------------------------------------------------------


def write_neural(out: Path, doc: dict, model, curve: list) -> None:
    """A neural baseline's run: result.json, and the trained policy and its training curve when
    it trained one (``model`` None: it judged a given policy). All of them or none."""
    from leaps_mj.search.neural import TRAINED_FILES

    names = [*(TRAINED_FILES if model is not None else []), "result.json"]
    with staged([out / n for n in names]) as tmps:
        if model is not None:
            model.save(tmps[0])
            plots.training_curve(curve, tmps[1], "PPO on primitives")
        write_text(tmps[-1], json.dumps(doc, indent=1))
