"""The demo: a search for each goal corner and one for all four, on the shipped weights, with
sizes that fit a few minutes on a laptop CPU; a table and one trajectory figure."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from leaps_mj.atomic import staged, write_text
from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import parse
from leaps_mj.errors import UserError
from leaps_mj.experiments.outputs import search_files, write_search
from leaps_mj.search.cem import CEMConfig
from leaps_mj.search.evaluate import EvalConfig, corner_starts
from leaps_mj.search.fitness import FitnessConfig
from leaps_mj.search.refine import RefineConfig
from leaps_mj.search.result import read_result
from leaps_mj.search.search import SearchConfig, SearchResult, run_search
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout
from leaps_mj.sim.variants import BASE, Variant
from leaps_mj.viz import plots


@dataclass(frozen=True)
class DemoConfig:
    """Sizes of the demo's searches: smaller CEM budgets than the search's, to fit a few minutes
    on a laptop CPU."""

    seed: int = 0
    """Seeds every search (training starts, CEM) and, plus 1e6, the held-out starts."""
    corner_budget: int = 12_000
    """Program episodes for each single-corner search (the search's default is 50,000)."""
    all_budget: int = 40_000
    """Program episodes for the all-corner search (default 200,000)."""
    heldout_per_corner: int = 250
    """Unseen starts per corner each found program is judged on."""
    cem: CEMConfig = field(default_factory=CEMConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    """The search's refinement: what it is handed decides more than CEM's budget, and the
    programs it refines beside CEM's best come from CEM's first iteration, which a smaller budget
    leaves as it is. ``RefineConfig(rounds=0)``: CEM alone."""
    fitness: FitnessConfig = field(default_factory=FitnessConfig)
    workers: int = 0
    """Processes per search (0: one per core)."""
    video: bool = True
    """Write best.mp4 and best.rrd for each search."""
    arena: Variant | None = None
    """The arena variant the demo searches and judges in (None: the packaged arena)."""

    def searches(self, corners) -> list[tuple[str, SearchConfig]]:
        """(name, config) of each search, in the order they run."""
        base = SearchConfig(
            goals=tuple(corners),
            seed=self.seed,
            cem=self.cem,
            refine=self.refine,
            fitness=replace(self.fitness, seed=self.seed),
            heldout_per_corner=self.heldout_per_corner,
            workers=self.workers,
            arena=self.arena,
        )
        out = [
            (f"corner_{g[0]:g}_{g[1]:g}", replace(base, goals=(g,), budget=self.corner_budget))
            for g in corners
        ]
        out.append(("all_corners", replace(base, budget=self.all_budget)))
        return out


@dataclass
class DemoRow:
    """One search of the demo, as the table shows it."""

    name: str
    goals: list[list[float]]
    text: str
    simplified: str
    statements: int
    tokens: int
    success: float
    """Held-out success over the searched corners."""
    corner_success: dict[str, float]
    clear_success: float | None
    """None when no held-out start of that kind was drawn."""
    blocked_success: float | None
    mean_return: float
    evaluations: int
    seconds: float
    out: str


class DemoMismatch(UserError):
    """A demo folder holding a search made another way (the message names the field)."""


def _flat(doc: Any, path: str = "") -> dict[str, Any]:
    if isinstance(doc, dict):
        out: dict[str, Any] = {}
        for k, v in doc.items():
            out |= _flat(v, f"{path}.{k}" if path else str(k))
        return out
    return {path: doc}


def finished_search(
    folder: Path, scfg: SearchConfig, sources: dict[str, Any], video: bool
) -> dict[str, Any] | None:
    """The result.json of a search this demo would run, when ``folder`` holds it whole (made
    with the same config and weights, with its video if the demo makes one); None when the
    folder holds no finished search, or one without the video asked for.

    Raises:
        DemoMismatch: The folder holds a search made with another config or other weights.
    """
    path = folder / "result.json"
    if not path.is_file():
        return None
    doc = read_result(path)
    ours = json.loads(json.dumps(scfg.to_dict()))
    theirs, mine = _flat(doc.get("config")), _flat(ours)
    for key in sorted(set(theirs) | set(mine)):
        if theirs.get(key) != mine.get(key):
            raise DemoMismatch(
                f"{folder}: holds a search made with {key}={theirs.get(key)!r}, this demo asks "
                f"for {key}={mine.get(key)!r}; choose another --out"
            )
    if doc.get("sources") != sources:
        raise DemoMismatch(
            f"{folder}: holds a search made with other weights ({doc.get('sources')}); choose "
            "another --out"
        )
    if video and not all((folder / n).is_file() for n in ("best.mp4", "best.rrd")):
        return None
    return doc


def check_demo_out(out: Path, cfg: DemoConfig) -> None:
    """Every path the demo will write checked before any work: a file where a search's folder
    goes, a folder where a file goes.

    Raises:
        UserError: naming the path.
    """
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory")
    for name in SUMMARY_FILES:
        if (out / name).is_dir():
            raise UserError(f"{out / name}: is a directory, where the demo writes a file")
    for name, _ in cfg.searches((cfg.arena or BASE).layout.goals):
        folder = out / name
        if folder.exists() and not folder.is_dir():
            raise UserError(f"{folder}: is a file, where the demo writes a search's folder")
        for file in search_files(cfg.video, cfg.arena is not None):
            if (folder / file).is_dir():
                raise UserError(f"{folder / file}: is a directory, where the demo writes a file")


def finished_searches(out: Path, cfg: DemoConfig, sources: dict[str, Any]) -> dict[str, dict]:
    """The searches an earlier run of this demo finished in ``out``, by name: the demo keeps
    them (run again, it resumes).

    Raises:
        DemoMismatch: a search there was made with another config or other weights.
    """
    finished = {}
    for name, scfg in cfg.searches((cfg.arena or BASE).layout.goals):
        doc = finished_search(out / name, scfg, sources, cfg.video)
        if doc is not None:
            finished[name] = doc
    return finished


def _row(name: str, scfg: SearchConfig, doc: dict[str, Any], seconds: float, out: Path) -> DemoRow:
    """A search's row of the table, from its result.json."""
    overall = doc["heldout"]["overall"]
    return DemoRow(
        name=name,
        goals=[list(g) for g in scfg.goals],
        text=doc["best"]["text"],
        simplified=doc["best"]["simplified"],
        statements=doc["best"]["length"]["statements"],
        tokens=doc["best"]["length"]["tokens"],
        success=overall["success_rate"],
        corner_success={
            f"{c['goal'][0]:g},{c['goal'][1]:g}": c["success_rate"]
            for c in doc["heldout"]["corners"]
        },
        clear_success=overall["clear_success"],
        blocked_success=overall["blocked_success"],
        mean_return=overall["mean_return"],
        evaluations=doc["evaluations"],
        seconds=seconds,
        out=str(out / name),
    )


def run_demo(
    vae,
    meta_controller,
    out: Path,
    cfg: DemoConfig,
    sources: dict[str, Any],
    on_search: Callable[[str, SearchConfig], None] | None = None,
    on_iteration: Callable | None = None,
    on_refine: Callable | None = None,
    finished: dict[str, dict] | None = None,
) -> tuple[list[DemoRow], dict[str, Program]]:
    """Runs the demo's searches, each one's files written into ``out / name`` as it ends; those
    in ``finished`` (:func:`check_demo_out`) are kept as they are. Returns the table's rows and
    each search's program."""
    finished = finished or {}
    corners = (cfg.arena or BASE).layout.goals
    rows, programs = [], {}
    for name, scfg in cfg.searches(corners):
        if name in finished:
            doc = finished[name]
            seconds = doc["seconds"]
        else:
            if on_search is not None:
                on_search(name, scfg)
            t0 = time.perf_counter()
            result = run_search(vae, scfg, meta_controller, on_iteration, None, sources, on_refine)
            doc = write_demo_search(out / name, result, cfg.video)
            seconds = time.perf_counter() - t0
        rows.append(_row(name, scfg, doc, seconds, out))
        programs[name] = parse(doc["best"]["text"])
    return rows, programs


SUMMARY_FILES = ("trajectories.png", "demo.json")
"""What the demo writes beside its searches' folders, demo.json last: it says every folder
beside it is this run's."""


def write_demo_search(path: Path, result: SearchResult, video: bool) -> dict[str, Any]:
    """One search's folder (its result.json returned). An earlier search there goes first,
    result.json (which says "whole") before the rest, so that none of its files stays beside
    this run's."""
    if (path / "result.json").is_file():
        for name in reversed(search_files(True, True)):
            (path / name).unlink(missing_ok=True)
    doc, _ = write_search(path, result, "demo", video=video)
    return doc


def write_demo_summary(
    out: Path, rows: list[DemoRow], programs: dict[str, Program], cfg: DemoConfig
) -> None:
    """trajectories.png (the programs from unseen starts) and demo.json, both or neither."""
    with staged([out / n for n in SUMMARY_FILES]) as (figure, summary):
        plots.trajectories(figure_panels(programs, cfg), (cfg.arena or BASE).layout, figure)
        write_text(summary, json.dumps(rows_json(rows, cfg), indent=1))


def figure_panels(programs: dict[str, Program], cfg: DemoConfig) -> list[tuple[str, list]]:
    """Two panels on the same unseen starts (the first held-out start of each corner, 3 each):
    each corner's own program, and the one program searched for all corners."""
    arena = (cfg.arena or BASE).arena()
    layout = arena.layout
    env = ArenaEnv(obs_mode="vector", arena=arena)
    hc = EvalConfig(per_corner=3, seed=cfg.seed + 1_000_000, mode=cfg.fitness.mode, arena=cfg.arena)
    pairs = corner_starts(layout, hc)

    def episode(program, goal, start) -> dict:
        t = rollout(program, env, goal=goal, start=start, mode=cfg.fitness.mode)
        return {"poses": t.poses, "goal": goal, "success": t.success}

    goals = dict(cfg.searches(layout.goals))
    own = {goals[n].goals[0]: p for n, p in programs.items() if n != "all_corners"}
    panels = []
    if own:
        eps = [episode(own[g], g, s) for g, s in pairs if g in own]
        panels.append(("each corner's own program, unseen starts", eps))
    if "all_corners" in programs:
        prog = programs["all_corners"]
        eps = [episode(prog, g, s) for g, s in pairs]
        panels.append(("one program for all corners, the same starts", eps))
    return panels


def rows_json(rows: list[DemoRow], cfg: DemoConfig) -> dict[str, Any]:
    doc = asdict(cfg)
    doc["arena"] = cfg.arena.to_dict() if cfg.arena is not None else None
    doc["refine"] = cfg.refine.to_dict()
    return {"schema_version": 1, "config": doc, "searches": [asdict(r) for r in rows]}


@dataclass(frozen=True)
class QuickTrainConfig:
    """``leaps-mj demo --train``: the whole pipeline from scratch at sizes that take about a
    minute (a VAE and meta-controller far weaker than the shipped ones, to watch it work)."""

    programs: int = 5000
    max_tokens: int = 40
    epochs: int = 5
    latent_dim: int = 32
    hidden_dim: int = 64
    ppo_episodes: int = 4096
    seed: int = 0
    warmup_steps: int = 200
    """Learning-rate warm-up: its ~350 steps in all leave no room for the full-size 2,000."""
    threads: int = 1
    """torch threads for the VAE: one is safe everywhere, as OpenMP threads spin-wait on each
    other while another process holds a core."""


def quick_sources(out: Path) -> dict[str, str]:
    """Where ``train_quick`` into ``out`` keeps the VAE and meta-controller it trains."""
    return {"vae": str(out / "vae" / "checkpoint.pt"), "meta_controller": str(out / "ppo")}


def train_quick(out: Path, cfg: QuickTrainConfig, progress: bool = True):
    """Dataset -> VAE -> meta-controller under ``out``; returns (vae, meta-controller, sources)."""
    from leaps_mj.dsl.dataset import DatasetConfig, write_dataset
    from leaps_mj.dsl.sampler import SamplerConfig
    from leaps_mj.search.ppo import PPOConfig, load_meta_controller, train_ppo
    from leaps_mj.vae.checkpoint import load_vae
    from leaps_mj.vae.model import VAEConfig
    from leaps_mj.vae.train import TrainConfig, train

    data, vae_dir, ppo_dir = out / "data", out / "vae", out / "ppo"
    sampler = SamplerConfig(min_tokens=4, max_tokens=cfg.max_tokens)
    write_dataset(data, DatasetConfig(n=cfg.programs, seed=cfg.seed, sampler=sampler), progress)
    model = VAEConfig(
        latent_dim=cfg.latent_dim, hidden_dim=cfg.hidden_dim, max_tokens=cfg.max_tokens
    )
    train(
        data,
        vae_dir,
        model,
        TrainConfig(
            epochs=cfg.epochs,
            seed=cfg.seed,
            prior_samples=200,
            eval_programs=200,
            warmup_steps=cfg.warmup_steps,
            num_threads=cfg.threads,
        ),
        resume=(vae_dir / "checkpoint.pt").exists(),
        progress=progress,
    )
    vae = load_vae(vae_dir / "checkpoint.pt")
    ppo_cfg = PPOConfig(seed=cfg.seed, timesteps=cfg.ppo_episodes)
    train_ppo(
        vae,
        ppo_dir,
        ppo_cfg,
        vae_path=str(vae_dir / "checkpoint.pt"),
        resume=(ppo_dir / "checkpoint.zip").exists(),
        progress=progress,
    )
    mc = load_meta_controller(ppo_dir, vae)
    return vae, mc, quick_sources(out)
