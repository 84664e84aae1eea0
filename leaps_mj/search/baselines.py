"""Baselines under the same fitness and yardstick: random programs, program-space hill climbing."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.printer import canonical
from leaps_mj.search.cem import CEMResult, Found, Iteration
from leaps_mj.search.mutate import MutationConfig, Mutator
from leaps_mj.search.pool import FitnessPool


@dataclass(frozen=True)
class HillClimbConfig:
    """Hill climbing in program space (Carvalho et al., ICLR 2024), with restarts."""

    neighbours: int = 32
    """Neighbours drawn per step; the best of them replaces the current program if better."""
    screen_per_corner: int = 16
    """Neighbours are first scored on this many training starts per corner; those that beat the
    current program there are scored on all (0: all at once)."""
    patience: int = 8
    """Steps without a better program before a restart from a fresh grammar sample."""
    evaluations: int = 60_000
    """Budget in program episodes."""
    mutation: MutationConfig = field(default_factory=MutationConfig)

    def __post_init__(self) -> None:
        for name in ("neighbours", "patience", "evaluations"):
            if getattr(self, name) < 1:
                raise ValueError(f"HillClimbConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.screen_per_corner < 0:
            raise ValueError(f"screen_per_corner must be >= 0, got {self.screen_per_corner}")


def hill_climb(
    pool: FitnessPool,
    cfg: HillClimbConfig,
    rng: np.random.Generator,
    start: Program | None = None,
    on_iteration: Callable[[Iteration], None] | None = None,
) -> CEMResult:
    """Best-neighbour hill climbing from ``start`` (else a grammar sample); restarts when stuck.

    Restarts begin at a fresh grammar sample; the best program over all climbs is returned.
    """
    t0 = time.perf_counter()
    mut = Mutator(cfg.mutation)
    n_screen = pool.screen_size(cfg.screen_per_corner)
    budget_end = pool.evaluations + cfg.evaluations
    current = canonical(start if start is not None else mut.random_program(rng))
    cur_score = pool.score([current])[0]
    best = Found(current, None, cur_score)
    result = CEMResult(best=best)
    restart, stale, step = 0, 0, 0
    while pool.evaluations < budget_end:
        cands = [canonical(mut.neighbour(current, rng)) for _ in range(cfg.neighbours)]
        if n_screen is not None:
            screened = pool.score(cands, n_screen)
            cur_screen = pool.score([current], n_screen)[0].fitness
            keep = [c for c, s in zip(cands, screened, strict=True) if s.fitness > cur_screen]
            scores = pool.score(keep) if keep else []
            cands = keep
        else:
            scores = pool.score(cands)
        fit = np.array([s.fitness for s in scores]) if scores else np.empty(0)
        top = int(np.argmax(fit)) if len(fit) else -1
        if top >= 0 and fit[top] > cur_score.fitness + 1e-9:
            current, cur_score, stale = cands[top], scores[top], 0
            if cur_score.fitness > best.score.fitness + 1e-9:
                best = Found(current, None, cur_score)
        else:
            stale += 1
        rec = Iteration(
            iteration=step,
            restart=restart,
            best_fitness=best.score.fitness,
            iteration_best=float(fit[top]) if top >= 0 else cur_score.fitness,
            elite_mean=cur_score.fitness,
            sigma=math.nan,
            evaluations=pool.evaluations,
            distinct=pool.distinct,
        )
        result.iterations.append(rec)
        if on_iteration is not None:
            on_iteration(rec)
        step += 1
        if stale >= cfg.patience:
            restart, stale = restart + 1, 0
            current = canonical(mut.random_program(rng))
            cur_score = pool.score([current])[0]
    result.best = best
    result.seconds = time.perf_counter() - t0
    return result


def random_search(
    decode: Callable[[np.ndarray], list[Program]],
    pool: FitnessPool,
    budget: int,
    dim: int,
    rng: np.random.Generator,
    batch: int = 256,
    screen_per_corner: int = 16,
    on_iteration: Callable[[Iteration], None] | None = None,
) -> CEMResult:
    """The best of prior samples z ~ N(0, I) (LEAPS's "rand") until ``budget`` program episodes
    have run: each batch is screened on a prefix of the starts, its best quarter scored on all."""
    t0 = time.perf_counter()
    result = CEMResult(best=None)  # type: ignore[arg-type]
    n_screen = pool.screen_size(screen_per_corner)
    best: Found | None = None
    end, it = pool.evaluations + budget, 0
    while pool.evaluations < end:
        z = rng.standard_normal((batch, dim))
        progs = [canonical(p) for p in decode(z.astype(np.float32))]
        if n_screen is not None:
            screened = np.array([s.fitness for s in pool.score(progs, n_screen)])
            idx = np.argsort(-screened, kind="stable")[: max(1, len(progs) // 4)]
        else:
            idx = np.arange(len(progs))
        scores = pool.score([progs[i] for i in idx])
        k = int(np.argmax([s.fitness for s in scores]))
        if best is None or scores[k].fitness > best.score.fitness + 1e-9:
            best = Found(progs[idx[k]], z[idx[k]], scores[k])
        result.iterations.append(
            Iteration(
                it,
                0,
                best.score.fitness,
                scores[k].fitness,
                float(np.mean([s.fitness for s in scores])),
                1.0,
                pool.evaluations,
                pool.distinct,
            )
        )
    result.best = best
    result.seconds = time.perf_counter() - t0
    return result
