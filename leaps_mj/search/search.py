"""A whole search: training starts, warm start, CEM, refinement, the choice, the judgement."""

from __future__ import annotations

import contextlib
import functools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import canonical
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.baselines import HillClimbConfig, hill_climb, random_search
from leaps_mj.search.cem import CEMConfig, CEMResult, cem
from leaps_mj.search.evaluate import EvalConfig, EvalReport, evaluate
from leaps_mj.search.fitness import FitnessConfig, Found, ProgramScore
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.refine import RefineConfig, RefineResult, refine_all
from leaps_mj.search.training import training_episodes
from leaps_mj.search.tuning import TuneConfig, tune
from leaps_mj.sim.variants import BASE, Variant

METHODS = ("cem", "random", "hill-climb", "program")
"""``cem``: latent CEM (from the meta-controller, or the prior); ``random``: the best of prior
samples (LEAPS's "rand"); ``hill-climb``: program-space hill climbing (Carvalho et al. 2024);
``program``: no method, a given program (``SearchConfig.from_program``, ``search --from``) in its
place, so that the stages after CEM start from it."""
DEFAULT_BUDGET = 50_000
"""Program episodes per searched corner for every method (CEM stops at its iterations or here)."""
HELDOUT_OFFSET = 1_000_000
"""Held-out starts use seed + HELDOUT_OFFSET in the ``eval`` yardstick's (seed, corner) streams,
apart from the training starts' (seed, corner, TRAIN_STREAM) streams."""


@dataclass(frozen=True)
class SearchConfig:
    """Everything that decides a search's result (the VAE and meta-controller aside)."""

    goals: tuple[tuple[float, float], ...]
    """Goal corners searched together: one program for all of them."""
    seed: int = 0
    """Seeds the training starts, CEM and every tuning."""
    cem: CEMConfig = field(default_factory=CEMConfig)
    fitness: FitnessConfig = field(default_factory=FitnessConfig)
    tune_first: TuneConfig = field(default_factory=TuneConfig)
    """A tuning of the method's best program before the refinement (off: the refinement tunes
    what it keeps)."""
    refine: RefineConfig = field(default_factory=RefineConfig)
    """After the method: rules listed and added in program space, then the choice
    (``RefineConfig(rounds=0)`` keeps the method's program, as baselines and ``--refine 0``
    do)."""
    method: str = "cem"
    """One of METHODS; every method meets the same training starts, budget and yardstick."""
    budget: int | None = None
    """Program episodes for the method; None: DEFAULT_BUDGET per corner."""
    heldout_per_corner: int = 250
    """Held-out starts per corner for the judgement (0: skip it)."""
    workers: int = 0
    """Processes scoring candidates; 0: one per core."""
    arena: Variant | None = None
    """The arena variant searched and judged in (None: the packaged arena); with
    ``fitness.train_on`` other than corners, training draws from the cases instead and only the
    held-out judgement uses it."""
    from_program: str | None = None
    """With ``method`` ``program``: the program text the later stages start from (it alone is
    refined: ``refine.programs`` must be 1)."""

    def __post_init__(self) -> None:
        if not self.goals:
            raise ValueError("a search needs at least one goal corner")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.budget is not None and self.budget < 1:
            raise ValueError(f"budget must be >= 1 program episode, got {self.budget}")
        if self.heldout_per_corner < 0:
            raise ValueError(f"heldout_per_corner must be >= 0, got {self.heldout_per_corner}")
        if self.workers < 0:
            raise ValueError(f"workers must be >= 0, got {self.workers}")
        if (self.method == "program") != (self.from_program is not None):
            raise ValueError("a start program goes with method 'program', and only with it")
        if self.method == "program" and self.cem.no_while:
            raise ValueError("no_while shapes CEM's decoding; a search from a program decodes none")
        if self.method == "program" and self.refine.programs != 1:
            raise ValueError(
                f"a search from a program refines that one program, not {self.refine.programs}"
            )

    @property
    def episode_budget(self) -> int:
        return self.budget or DEFAULT_BUDGET * len(self.goals)

    @property
    def heldout_seed(self) -> int:
        return self.seed + HELDOUT_OFFSET

    def heldout_config(self) -> EvalConfig:
        return EvalConfig(
            per_corner=max(1, self.heldout_per_corner),
            seed=self.heldout_seed,
            mode=self.fitness.mode,
            goals=self.goals,
            arena=self.arena,
        )

    def to_dict(self) -> dict[str, Any]:
        doc = asdict(self)
        doc["refine"] = self.refine.to_dict()
        doc["arena"] = self.arena.to_dict() if self.arena is not None else None
        return doc


@dataclass
class SearchResult:
    config: SearchConfig
    init: str  # "meta-controller" or "prior"
    pairs: list
    """The training (goal, start) pairs."""
    cem: CEMResult
    final: Found
    """After the first tuning, the refinement and the choice (the method's best when they were
    off or found nothing), scored on the starts of the stage it came from, with the search's
    fitness."""
    evaluations: int
    distinct: int
    primitives: int
    seconds: float
    heldout: EvalReport | None = None
    heldout_cem_best: EvalReport | None = None
    """The method's own best, judged the same way (CEM's, or the given program)."""
    sources: dict[str, Any] = field(default_factory=dict)
    arenas: list = field(default_factory=list)
    """The arena variant of each training pair (None: the search's arena)."""
    refined: RefineResult | None = None
    """The refinement stage, when it ran: the fittest of ``refinements``."""
    refinements: list[RefineResult] = field(default_factory=list)
    """One per program refined (``RefineConfig.programs``; the first from CEM's best)."""
    tuned_first: bool = False
    """Whether the first tuning changed the method's best."""
    final_starts: int = 0
    """Training starts ``final``'s score is on (CEM's, or the refinement's)."""
    mujoco_score: ProgramScore | None = None
    """The final program's score on the starts its fitness was measured on, by MuJoCo: set
    when the search scored candidates with ``fitness.physics`` kinematic."""

    @property
    def program(self) -> Program:
        return self.final.program


def run_search(
    vae,
    cfg: SearchConfig,
    meta_controller=None,
    on_iteration: Callable | None = None,
    on_tune: Callable | None = None,
    sources: dict[str, Any] | None = None,
    on_refine: Callable | None = None,
) -> SearchResult:
    """Searches one program for ``cfg.goals`` and judges it on held-out starts.

    Args:
        vae: The program VAE (its masked greedy decode turns latents into programs); None with
            method ``program``, which decodes nothing.
        cfg: The search.
        meta_controller: Warm start: CEM begins at the mean of its latents for the training
            starts; None begins at the prior's mean.
        on_iteration, on_tune, on_refine: Progress callbacks.
        sources: What to record of where the VAE and meta-controller came from.
    """
    import torch

    t0 = time.perf_counter()
    layout = (cfg.arena or BASE).layout
    pairs, arenas = training_episodes(layout, cfg.goals, cfg.fitness, cfg.arena)
    # The pools fork before this process does any torch work of its own.
    with contextlib.ExitStack() as stack:
        pool = stack.enter_context(FitnessPool(pairs, cfg.fitness, cfg.workers, arenas))
        rpool = None
        if cfg.refine.rounds > 0:
            # the same training streams, drawn further: CEM's starts are a prefix of these
            rcfg = replace(cfg.fitness, per_corner=cfg.refine.per_corner)
            rpairs, rarenas = training_episodes(layout, cfg.goals, rcfg, cfg.arena)
            rpool = stack.enter_context(FitnessPool(rpairs, rcfg, cfg.workers, rarenas))
        cpool = None
        ccfg = choice_config(cfg)
        if ccfg is not None:
            cpairs, carenas = training_episodes(layout, cfg.goals, ccfg, cfg.arena)
            cpool = stack.enter_context(FitnessPool(cpairs, ccfg, cfg.workers, carenas))
        torch.set_num_threads(1)
        if cfg.method == "program":
            init_name = "the given program"
            given = canonical(parse(cfg.from_program, "the start program"))
        elif meta_controller is not None and cfg.method == "cem":
            from leaps_mj.sim.observation import ObservationBuilder

            o = np.stack(
                [
                    ObservationBuilder((v or cfg.arena or BASE).layout).vector(start, goal)
                    for (goal, start), v in zip(pairs, arenas, strict=True)
                ]
            )
            init = meta_controller.latents(o).mean(axis=0)
            init_name = "meta-controller"
        else:
            init = np.zeros(vae.config.latent_dim)  # the prior's mean
            init_name = "prior"
        rng = np.random.default_rng([cfg.seed, 2])
        decode = vae.decode if vae is not None else None
        if cfg.cem.no_while:
            decode = functools.partial(vae.decode, forbid=(Tok.WHILE,))
        budget = cfg.episode_budget
        if cfg.method == "program":
            result = CEMResult(best=Found(given, None, pool.score([given])[0]))
        elif cfg.method == "cem":
            ccfg = replace(cfg.cem, evaluations=budget)
            result = cem(decode, pool, init, ccfg, rng, on_iteration)
        elif cfg.method == "random":
            init_name = "prior samples"
            result = random_search(
                decode, pool, budget, vae.config.latent_dim, rng, on_iteration=on_iteration
            )
        else:
            init_name = "grammar samples"
            result = hill_climb(pool, HillClimbConfig(evaluations=budget), rng, None, on_iteration)
        final = tune(result.best, pool, cfg.tune_first, cfg.seed, on_tune)
        tuned_first = final is not result.best
        refined, refinements, scored_on = None, [], pool  # scored_on: where final's score is
        if rpool is not None:
            founds = [final]
            if cfg.method == "cem":  # the best of further first iterations, own streams each
                one = replace(cfg.cem, iterations=1, evaluations=None)
                for k in range(1, cfg.refine.programs):
                    rng_k = np.random.default_rng([cfg.seed, 2, k])
                    founds.append(cem(decode, pool, init, one, rng_k).best)
            refinements = refine_all(founds, rpool, cfg.refine, cfg.seed, on_refine)
            refined = choose(refinements, cfg, cpool)
            if refined.tuned is not None and refined.tuned.program != refined.best.program:
                # scored as the rounds score: on the stage's starts, with the search's fitness
                tuned = refined.tuned.program
                final, scored_on = Found(tuned, None, rpool.score([tuned])[0]), rpool
            elif refined.origin > 0 or refined.best is not refined.start:
                final, scored_on = refined.best, rpool
        pools = [p for p in (pool, rpool, cpool) if p is not None]
        evaluations = sum(p.evaluations for p in pools)
        distinct = sum(p.distinct for p in pools)
        primitives = sum(p.primitives for p in pools)
        mujoco_score = None
        if cfg.fitness.physics != "mujoco":
            mujoco_score = mujoco_check(final.program, scored_on)
    out = SearchResult(
        config=cfg,
        init=init_name,
        pairs=pairs,
        arenas=arenas,
        cem=result,
        final=final,
        evaluations=evaluations,
        distinct=distinct,
        primitives=primitives,
        seconds=time.perf_counter() - t0,
        sources=sources or {},
        refined=refined,
        refinements=refinements,
        tuned_first=tuned_first,
        final_starts=len(scored_on.pairs),
        mujoco_score=mujoco_score,
    )
    if cfg.heldout_per_corner > 0:
        hc = cfg.heldout_config()
        out.heldout = evaluate(final.program, hc)
        if final.program != result.best.program:
            out.heldout_cem_best = evaluate(result.best.program, hc)
        else:
            out.heldout_cem_best = out.heldout
    return out


def choice_config(cfg: SearchConfig) -> FitnessConfig | None:
    """The fitness the refined programs are tuned and chosen with, on
    ``cfg.refine.choose_per_corner`` training starts a corner (the same streams drawn further),
    success counted first (``choose_success_bonus``); None when they are chosen on their own
    starts: the refinement is off, or the choice's starts are no more than the stage's."""
    r = cfg.refine
    if r.rounds == 0 or r.choose_per_corner <= r.per_corner:
        return None
    return replace(
        cfg.fitness, per_corner=r.choose_per_corner, success_bonus=r.choose_success_bonus
    )


def choose(
    refinements: list[RefineResult], cfg: SearchConfig, pool: FitnessPool | None
) -> RefineResult:
    """The refinement whose program is fittest on ``pool``'s starts (:func:`choice_config`)
    once the ``choice_tuned`` fittest there have been tuned there (``RefineConfig.choice_tuning``;
    the tunings side by side in its workers, each on its own: a tuning only gains, so the others
    cannot win; with no tuning, none is tuned); with no ``pool``, the fittest on its own
    starts. First of equals."""
    if pool is None:
        return max(refinements, key=lambda r: r.best.score.fitness)
    if cfg.refine.choice_tuning.evals == 0 and len(refinements) == 1:
        return refinements[0]  # nothing to choose or tune: no episodes
    for r, on in zip(refinements, pool.score([r.best.program for r in refinements]), strict=True):
        r.chosen_on = on
    tuning = cfg.refine.choice_tuning
    if tuning.evals == 0:
        return max(refinements, key=lambda r: r.chosen_on.fitness)
    order = sorted(range(len(refinements)), key=lambda k: -refinements[k].chosen_on.fitness)
    top = sorted(order[: cfg.refine.choice_tuned])
    tuning = replace(tuning, evals=tuning.evals * len(cfg.goals))  # its budget is per corner
    items = [(refinements[k].best.program, tuning, cfg.seed + k) for k in top]
    for k, tuned in zip(top, pool.each(_tune_item, items), strict=True):
        refinements[k].tuned = tuned
    return max((refinements[k] for k in top), key=lambda r: r.tuned.score.fitness)


def _tune_item(pool: FitnessPool, item: tuple, report: Callable) -> Found:
    """The program tuned on ``pool``'s starts (itself, with its score there, when no tuning
    beat it). Scored here first, so that the tuning's budget goes to its candidates."""
    program, tuning, seed = item
    return tune(Found(program, None, pool.score([program])[0]), pool, tuning, seed)


def mujoco_check(program: Program, pool: FitnessPool) -> ProgramScore:
    """``program``'s score on ``pool``'s training starts with MuJoCo as the physics (in this
    process: one program)."""
    cfg = replace(pool.cfg, physics="mujoco")
    with FitnessPool(pool.pairs, cfg, workers=1, arenas=pool.arenas) as check:
        return check.score([program])[0]
