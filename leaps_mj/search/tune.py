"""``leaps-mj tune``: a person writes a program's structure (which conditions, in which order,
which actions), and the tuning finds its numbers on a search's training episodes, success counted
first, as the search tunes the programs it chooses between."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.fitness import FitnessConfig, Found, ProgramScore
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.refine import RefineConfig
from leaps_mj.search.training import training_episodes
from leaps_mj.search.tuning import TuneConfig, parameter_units, tune
from leaps_mj.sim.variants import BASE, Variant

DEFAULT_BUDGET = 10_000_000
"""Program episodes the tuning may spend: about 2,400 candidates on 4,096 episodes."""


def default_fitness() -> FitnessConfig:
    """The episodes and fitness the search chooses and tunes its refined programs on: 1,024
    training starts a corner (4,096 episodes off the corners), success first."""
    return FitnessConfig(
        per_corner=RefineConfig.choose_per_corner,
        success_bonus=RefineConfig.choose_success_bonus,
    )


@dataclass(frozen=True)
class TuneProgramConfig:
    """What ``leaps-mj tune`` tunes on, and how."""

    goals: tuple[tuple[float, float], ...]
    """The corners trained on with ``train_on`` corners (each draws ``per_corner`` starts)."""
    fitness: FitnessConfig = field(default_factory=default_fitness)
    """The training episodes and the fitness (:func:`default_fitness`); its seed seeds CMA-ES
    too."""
    tuning: TuneConfig = TuneConfig(evals=DEFAULT_BUDGET, sigma=0.1)
    """The budget (it also stops when CMA-ES converges) and the first step."""
    workers: int = 0
    """Processes; 0: one per core."""
    arena: Variant | None = None
    """With ``train_on`` corners: the arena variant trained in (None: the packaged arena)."""

    def __post_init__(self) -> None:
        if not self.goals:
            raise ValueError("tuning needs at least one goal corner")
        if self.tuning.evals < 1:
            raise ValueError(f"budget must be >= 1 program episode, got {self.tuning.evals}")


@dataclass
class TuneResult:
    program: Program
    """The tuned program (the input itself when no candidate beat it)."""
    before: ProgramScore
    after: ProgramScore
    episodes: int
    """Training episodes: ``per_corner`` x corners (``per_corner`` x 4 off the corners)."""
    evaluations: int
    """Program episodes run."""
    seconds: float
    parameters: int

    def to_json(self, cfg: TuneProgramConfig, source: str) -> dict[str, Any]:
        return {
            "schema_version": 1,
            "source": source,
            "program": to_text(self.program),
            "config": {
                "goals": [list(g) for g in cfg.goals],
                "fitness": asdict(cfg.fitness),
                "budget": cfg.tuning.evals,
                "sigma": cfg.tuning.sigma,
                "arena": cfg.arena.to_dict() if cfg.arena is not None else None,
            },
            "parameters": self.parameters,
            "episodes": self.episodes,
            "before": asdict(self.before),
            "after": asdict(self.after),
            "evaluations": self.evaluations,
            "seconds": round(self.seconds, 1),
        }


def tune_program(
    program: Program, cfg: TuneProgramConfig, progress: Callable[[float, int], None] | None = None
) -> TuneResult:
    """Tunes every number of ``program`` (CMA-ES within the parameters' ranges) on the training
    episodes of ``cfg``; the structure stays as written.

    Raises:
        ValueError: the program has no number to tune.
    """
    n = parameter_units(program).size
    if n == 0:
        raise ValueError("the program has no parameter to tune")
    t0 = time.perf_counter()
    layout = (cfg.arena or BASE).layout
    pairs, arenas = training_episodes(layout, cfg.goals, cfg.fitness, cfg.arena)
    with FitnessPool(pairs, cfg.fitness, cfg.workers, arenas) as pool:
        before = pool.score([program])[0]
        found = tune(Found(program, None, before), pool, cfg.tuning, cfg.fitness.seed, progress)
        evaluations = pool.evaluations
    return TuneResult(
        program=found.program,
        before=before,
        after=found.score,
        episodes=len(pairs),
        evaluations=evaluations,
        seconds=time.perf_counter() - t0,
        parameters=n,
    )
