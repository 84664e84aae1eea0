"""CEM in the VAE's latent space: sample -> decode -> evaluate -> select -> update."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.printer import canonical
from leaps_mj.search.fitness import Found
from leaps_mj.search.pool import FitnessPool


@dataclass(frozen=True)
class CEMConfig:
    """The cross-entropy method over latents, with restarts."""

    population: int = 64
    """Candidates per iteration (the current mean is scored too, as one more)."""
    screen_per_corner: int = 16
    """Every candidate is first scored on this many training starts per corner (a prefix of
    them); only the best ``promote`` share is scored on all of them and can become an elite or
    the best. 0 scores every candidate on all starts."""
    promote: float = 0.25
    """Share of the population scored on every training start after the screening."""
    elite_frac: float = 0.125
    """Share of the population whose mean becomes the next mean."""
    sigma: float = 1.0
    """Standard deviation of the Gaussian around the mean, fixed: adapting it from the elites
    collapsed early on this latent space."""
    iterations: int = 40
    """Iterations in all, restarts included."""
    no_while: bool = False
    """Decode without WHILE: candidates are IF/ELSE control laws, which cyclic mode reruns."""
    evaluations: int | None = None
    """Also stop once this many program episodes have run (None: the iterations decide); how
    methods are compared at equal budget."""
    patience: int = 6
    """Iterations without a better best before a restart (or the end, when none is left)."""
    restarts: int = 3
    """Restarts from the best latent so far, with the initial sigma."""

    def __post_init__(self) -> None:
        checks = {
            "population": self.population >= 2,
            "screen_per_corner": self.screen_per_corner >= 0,
            "promote": 0.0 < self.promote <= 1.0,
            "elite_frac": 0.0 < self.elite_frac <= 1.0,
            "sigma": math.isfinite(self.sigma) and self.sigma > 0.0,
            "iterations": self.iterations >= 1,
            "evaluations": self.evaluations is None or self.evaluations >= 1,
            "patience": self.patience >= 1,
            "restarts": self.restarts >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"CEMConfig.{name} is out of range: {getattr(self, name)!r}")

    @property
    def elites(self) -> int:
        return max(1, round(self.population * self.elite_frac))


@dataclass(frozen=True)
class Iteration:
    """One CEM iteration, as the result records it."""

    iteration: int
    restart: int
    best_fitness: float  # best so far, over the whole search
    iteration_best: float  # best of this iteration's population
    elite_mean: float  # mean fitness of this iteration's elites
    sigma: float
    evaluations: int  # program episodes so far (cache hits cost none)
    distinct: int  # distinct programs scored so far


@dataclass
class CEMResult:
    best: Found
    iterations: list[Iteration] = field(default_factory=list)
    seconds: float = 0.0


Decoder = Callable[[np.ndarray], list[Program]]


def cem(
    decode: Decoder,
    pool: FitnessPool,
    init_mean: np.ndarray,
    cfg: CEMConfig,
    rng: np.random.Generator,
    on_iteration: Callable[[Iteration], None] | None = None,
) -> CEMResult:
    """Searches latent space from ``init_mean`` for the program of highest fitness.

    Args:
        decode: Latents (n, D) -> programs (the VAE's masked greedy decode).
        pool: Scores programs on the training starts.
        init_mean: Where the search starts (the meta-controller's output, or the prior's mean).
        cfg: Population, elites, sigma, iterations, restarts.
        rng: The only source of randomness.
        on_iteration: Called after each iteration (a progress bar).
    """
    t0 = time.perf_counter()
    mean = np.asarray(init_mean, np.float64).copy()
    best: Found | None = None
    result = CEMResult(best=None)  # type: ignore[arg-type]
    restart, stale = 0, 0
    n_screen = pool.screen_size(cfg.screen_per_corner)
    n_promote = max(cfg.elites, math.ceil(cfg.promote * (cfg.population + 1)))
    for it in range(cfg.iterations):
        # sample: the mean itself first, then the population around it
        eps = rng.standard_normal((cfg.population, mean.size))
        z = np.vstack([mean[None], mean[None] + cfg.sigma * eps])  # (P + 1, D)
        # decode and evaluate: screen on a prefix of the starts, then promote the best to all
        programs = [canonical(p) for p in decode(z.astype(np.float32))]
        scores = pool.score(programs) if n_screen is None else pool.score(programs, n_screen)
        if n_screen is not None:
            screened = np.array([s.fitness for s in scores])
            promoted = np.argsort(-screened, kind="stable")[:n_promote]
            full = pool.score([programs[i] for i in promoted])
            scores = [None] * len(programs)
            for i, s in zip(promoted, full, strict=True):
                scores[i] = s
        fitness = np.array([-np.inf if s is None else s.fitness for s in scores])
        # select (stable: ties keep the earlier candidate, so runs repeat exactly)
        order = np.argsort(-fitness, kind="stable")
        elite = order[: min(cfg.elites, int(np.isfinite(fitness).sum()))]
        top = int(order[0])
        if best is None or fitness[top] > best.score.fitness + 1e-9:
            best = Found(programs[top], z[top].copy(), scores[top])
            stale = 0
        else:
            stale += 1
        # update
        mean = z[elite].mean(axis=0)
        rec = Iteration(
            iteration=it,
            restart=restart,
            best_fitness=best.score.fitness,
            iteration_best=float(fitness[top]),
            elite_mean=float(fitness[elite].mean()),
            sigma=cfg.sigma,
            evaluations=pool.evaluations,
            distinct=pool.distinct,
        )
        result.iterations.append(rec)
        if on_iteration is not None:
            on_iteration(rec)
        if cfg.evaluations is not None and pool.evaluations >= cfg.evaluations:
            break
        if stale >= cfg.patience:
            if restart >= cfg.restarts:
                break
            restart, stale = restart + 1, 0
            mean = best.z.astype(np.float64).copy()
    result.best = best
    result.seconds = time.perf_counter() - t0
    return result
