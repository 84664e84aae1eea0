"""Tuning: CMA-ES on a program's parameters, its structure fixed. The search tunes with it (the
method's best, if asked; each round's finalists; the programs the choice is between), and so does
``leaps-mj tune``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import parse_tokens
from leaps_mj.dsl.printer import canonical
from leaps_mj.dsl.tokens import HAS_PARAM, PARAM_HI, PARAM_LO
from leaps_mj.search.fitness import Found
from leaps_mj.search.pool import FitnessPool

SEPARABLE_ABOVE = 100
"""Parameters above which CMA-ES keeps a diagonal covariance (sep-CMA): the full matrix of a
program with 100,000 numbers would take 75 GB. Found programs have a few dozen."""


@dataclass(frozen=True)
class TuneConfig:
    """A tuning's budget and first step."""

    evals: int = 0
    """Program episodes the tuning may spend (checked between CMA-ES generations); 0: no tuning."""
    sigma: float = 0.1
    """CMA-ES's first step, as a fraction of each parameter's range."""

    def __post_init__(self) -> None:
        if self.evals < 0:
            raise ValueError(f"TuneConfig.evals must be >= 0, got {self.evals}")
        if not (math.isfinite(self.sigma) and 0.0 < self.sigma <= 1.0):
            raise ValueError(f"TuneConfig.sigma must be in (0, 1], got {self.sigma}")


def parameter_slots(program: Program) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Token ids, parameters and the indices of the parameterised tokens of ``program``."""
    seq = program.to_tokens()
    idx = np.flatnonzero(HAS_PARAM[seq.ids])
    return seq.ids, seq.params.astype(np.float64), idx


def with_parameters(program: Program, units: np.ndarray) -> Program:
    """``program`` with its parameters set from fractions of their ranges (rounded to the printed
    precision, so the text written is the program scored)."""
    ids, params, idx = parameter_slots(program)
    lo, hi = PARAM_LO[ids[idx]].astype(np.float64), PARAM_HI[ids[idx]].astype(np.float64)
    values = np.clip(np.round(lo + np.clip(units, 0.0, 1.0) * (hi - lo), 3), lo, hi)
    params = params.copy()
    params[idx] = values
    return canonical(parse_tokens(ids, params))


def parameter_units(program: Program) -> np.ndarray:
    ids, params, idx = parameter_slots(program)
    lo, hi = PARAM_LO[ids[idx]].astype(np.float64), PARAM_HI[ids[idx]].astype(np.float64)
    return (params[idx] - lo) / (hi - lo)


def tune(
    found: Found,
    pool: FitnessPool,
    cfg: TuneConfig,
    seed: int,
    progress: Callable | None = None,
    n: int | None = None,
) -> Found:
    """Tunes the parameters of ``found.program`` with its structure fixed (CMA-ES, ``cma``),
    scoring on the first ``n`` training starts (None: all of them).

    Returns the better of the input and the best tuned program (the input when nothing beat it),
    with scores on those ``n`` starts.
    """
    x0 = parameter_units(found.program)
    if x0.size == 0 or cfg.evals == 0:
        return found
    import cma  # ~2.5 s to import (it pulls in scipy.stats): only when a tuning runs

    budget = cfg.evals
    start_evals = pool.evaluations
    opts = {
        "bounds": [0.0, 1.0],
        "seed": seed + 1,  # cma treats 0 as "pick one"
        "verbose": -9,
        "popsize": max(8, 4 + int(3 * math.log(x0.size))),
        "tolfun": 1e-6,
    }
    if x0.size > SEPARABLE_ABOVE:
        opts["CMA_diagonal"] = True
    es = cma.CMAEvolutionStrategy(np.clip(x0, 0.02, 0.98), cfg.sigma, opts)
    best = Found(found.program, found.z, pool.score([found.program], n)[0])
    while not es.stop() and pool.evaluations - start_evals < budget:
        xs = es.ask()
        programs = [with_parameters(found.program, np.asarray(x)) for x in xs]
        scores = pool.score(programs, n)
        es.tell(xs, [-s.fitness for s in scores])
        for p, s in zip(programs, scores, strict=True):
            if s.fitness > best.score.fitness + 1e-9:
                best = Found(p, None, s)
        if progress is not None:
            progress(best.score.fitness, pool.evaluations - start_evals)
    return found if best.program is found.program else best
