"""Fitness of programs on fixed training starts, scored in a pool that lives for a whole search."""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.interpreter import MODES
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.evaluate import is_blocked
from leaps_mj.sim.arena import Layout
from leaps_mj.sim.starts import sample_start

TRAIN_STREAM = 0x7A1
"""Training starts come from (seed, corner, TRAIN_STREAM) streams; the ``eval`` yardstick draws
from (seed, corner), so no training start is ever a held-out one. (The tag goes last and is not
zero: numpy's SeedSequence reads [s, 1, 0] as [s, 1], which would repeat a yardstick stream.)"""

Pair = tuple[tuple[float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class FitnessConfig:
    """What a search optimises: the mean over a fixed set of training starts (common random
    numbers: every candidate meets the same starts)."""

    per_corner: int = 16
    """Training starts per goal corner searched."""
    blocked_share: float = 0.5
    """Share of each corner's training starts whose straight path the obstacle blocks. The
    arena's own draw has ~27% of them, and a random sample of a few starts often has none, so
    the search would never be paid for the detour."""
    success_bonus: float = 20.0
    """Fitness = mean return + success_bonus x success rate: the return barely separates a near
    miss from a success (the goal bonus is earned only on arrival)."""
    mode: str = "cyclic"
    """``once`` (the reference) or ``cyclic`` program semantics."""
    seed: int = 0
    """Seeds the training starts."""

    def __post_init__(self) -> None:
        if self.per_corner < 1:
            raise ValueError(f"per_corner must be >= 1, got {self.per_corner}")
        if not 0.0 <= self.blocked_share <= 1.0:
            raise ValueError(f"blocked_share must be in [0, 1], got {self.blocked_share}")
        if not math.isfinite(self.success_bonus):
            raise ValueError(f"success_bonus must be finite, got {self.success_bonus}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")


@dataclass(frozen=True)
class ProgramScore:
    """A program's record on the training starts."""

    fitness: float
    mean_return: float
    success_rate: float


def training_starts(
    layout: Layout, goals: Sequence[tuple[float, float]], cfg: FitnessConfig
) -> list[Pair]:
    """(goal, start) pairs: ``per_corner`` per goal, ``blocked_share`` of them blocked.

    Each corner draws from its own stream, rejecting starts of the kind already filled, so a
    corner's starts do not depend on which other corners are searched.
    """
    pairs: list[Pair] = []
    for goal in goals:
        c = layout.goals.index(tuple(goal))
        rng = np.random.default_rng([cfg.seed, c, TRAIN_STREAM])
        want_blocked = round(cfg.per_corner * cfg.blocked_share)
        want = {True: want_blocked, False: cfg.per_corner - want_blocked}
        for _ in range(1000 * cfg.per_corner):
            if not any(want.values()):
                break
            start = sample_start(rng, tuple(goal), layout)
            kind = is_blocked(start, tuple(goal), layout)
            if want[kind]:
                want[kind] -= 1
                pairs.append((tuple(goal), start))
        else:
            raise RuntimeError(f"could not draw {cfg.per_corner} training starts for {goal}")
    return pairs


def canonical(program: Program) -> Program:
    """The program as its printed text reads back: what ``best.prog`` will hold, so the fitness
    of a candidate is the fitness of the file written for it."""
    return parse(to_text(program))


# --- workers -------------------------------------------------------------------------------------

_WORKER: dict = {}


def _init_worker(pairs: list[Pair], mode: str) -> None:
    # One thread per worker: the pool has one process per core.
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    from leaps_mj.sim.env import ArenaEnv

    _WORKER.update(env=ArenaEnv(obs_mode="vector"), pairs=pairs, mode=mode)


def _run(program: Program) -> tuple[float, float]:
    """Mean return and success rate of ``program`` over the worker's training starts."""
    from leaps_mj.sim.rollout import rollout

    env, pairs, mode = _WORKER["env"], _WORKER["pairs"], _WORKER["mode"]
    total, wins = 0.0, 0
    for goal, start in pairs:
        t = rollout(program, env, goal=goal, start=start, mode=mode)
        total += t.episode_return
        wins += t.success
    return total / len(pairs), wins / len(pairs)


class FitnessPool:
    """Scores programs on fixed training starts: cached by text, run in a pool of processes.

    Results come back in the order asked, so 1 or N workers give the same scores.

    Attributes:
        evaluations: Program episodes run (one program from one start); cache hits cost none.
        distinct: Distinct programs scored.
    """

    def __init__(self, pairs: list[Pair], cfg: FitnessConfig, workers: int = 0):
        self.pairs = list(pairs)
        self.cfg = cfg
        self.workers = max(1, workers or (os.cpu_count() or 1))
        self.cache: dict[str, ProgramScore] = {}
        self.evaluations = 0
        self._pool = None
        if self.workers > 1:
            # fork: workers inherit the loaded modules; made before any torch work in the caller.
            method = "fork" if "fork" in get_all_start_methods() else "spawn"
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=get_context(method),
                initializer=_init_worker,
                initargs=(self.pairs, cfg.mode),
            )
        else:
            _init_worker(self.pairs, cfg.mode)

    @property
    def distinct(self) -> int:
        return len(self.cache)

    def score(self, programs: Sequence[Program]) -> list[ProgramScore]:
        """Scores of ``programs`` (canonical ones: see :func:`canonical`), in their order."""
        texts = [to_text(p) for p in programs]
        todo: dict[str, Program] = {}
        for t, p in zip(texts, programs, strict=True):
            if t not in self.cache and t not in todo:
                todo[t] = p
        if todo:
            progs = list(todo.values())
            if self._pool is None:
                raw = [_run(p) for p in progs]
            else:
                chunk = max(1, math.ceil(len(progs) / (4 * self.workers)))
                raw = list(self._pool.map(_run, progs, chunksize=chunk))
            for t, (ret, succ) in zip(todo, raw, strict=True):
                fit = ret + self.cfg.success_bonus * succ
                self.cache[t] = ProgramScore(fitness=fit, mean_return=ret, success_rate=succ)
            self.evaluations += len(progs) * len(self.pairs)
        return [self.cache[t] for t in texts]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def __enter__(self) -> FitnessPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
