"""The pool that scores programs on a search's training episodes: cached by text, run in
worker processes that live for a whole search, one thread each."""

from __future__ import annotations

import functools
import math
import os
import queue
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context
from typing import Any, NamedTuple

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.interpreter import Coverage, InterpreterConfig, run_program
from leaps_mj.dsl.printer import to_line
from leaps_mj.search.fitness import FitnessConfig, ProgramScore
from leaps_mj.search.training import Pair
from leaps_mj.sim import compiled
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.kinematic import KinematicWorld
from leaps_mj.sim.rollout import rollout
from leaps_mj.sim.variants import Variant
from leaps_mj.workers import end_workers, ignore_ctrl_c

_sum = np.add.reduce


# --- what a worker holds, and what travels to and from it -------------------------------------


class _Compiled(NamedTuple):
    """A worker's episodes for the compiled loop, grouped by arena."""

    arenas: list  # one compiled arena per distinct variant, in first-met order
    which: np.ndarray  # (n,) int64: each episode's arena
    goals: np.ndarray  # (n, 2)
    starts: np.ndarray  # (n, 3)


@dataclass
class _Worker:
    """What a process builds once for a pool's episodes: an env per episode (MuJoCo physics) or
    a closed-form world per episode and their compiled form (kinematic physics)."""

    setup: tuple[str, str]  # (mode, physics)
    pairs: list[Pair]
    arenas: list[Variant | None]
    envs: list[ArenaEnv]
    worlds: list[KinematicWorld] | None
    compiled: _Compiled | None
    built: object  # a token of this build: a serial pool that finds another one rebuilds
    progress: Any = None  # the parent's queue for :meth:`FitnessPool.each` reports

    @property
    def mode(self) -> str:
        return self.setup[0]


_worker: _Worker | None = None
"""This process's worker state (a pool's worker process, or this process serving serial pools)."""


class _Run(NamedTuple):
    """A job for a worker: a program on some of the training episodes."""

    program: Program
    idx: np.ndarray  # episode indices
    cover: bool  # record each episode's interpreter Coverage (runs in Python)


class _Batch(NamedTuple):
    """What a :class:`_Run` gives back, in the order of its indices."""

    returns: np.ndarray
    successes: np.ndarray
    primitives: int
    coverages: list[Coverage]  # empty unless asked for


class _Item(NamedTuple):
    """One item of :meth:`FitnessPool.each`. ``pairs`` and ``arenas`` are None in a worker,
    which has them already."""

    fn: Callable
    item: Any
    index: int
    cfg: FitnessConfig
    pairs: list[Pair] | None
    arenas: list[Variant | None] | None


class _ItemDone(NamedTuple):
    result: Any
    evaluations: int
    primitives: int
    texts: list[str]  # the programs it scored, by text


@dataclass
class _Pending:
    """A program :meth:`FitnessPool.score` runs on more episodes: from ``have`` to the prefix
    asked, ``idx`` of them run and the rest (``copied``) copied from ``base``'s runs."""

    program: Program
    have: int
    idx: np.ndarray
    base: str | None
    copied: np.ndarray | None


def _init_worker(
    pairs: list[Pair], mode: str, arenas: list | None = None, physics: str = "mujoco"
) -> None:
    global _worker
    # One thread per worker: the pool has one process per core.
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import torch  # loaded already where a search runs; one thread for what it does here

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    arenas = arenas or [None] * len(pairs)
    setup = (mode, physics)
    w = _worker
    if w is not None and w.setup == setup and w.pairs == pairs and w.arenas == arenas:
        return  # built already, e.g. for FitnessPool.each: hundreds of layouts take seconds
    _worker = None  # a failed build leaves nothing a later pool could take for its own
    envs = {v: ArenaEnv(obs_mode="vector", arena=v.arena() if v else None) for v in set(arenas)}
    worlds = codes = None
    if physics == "kinematic":
        made = {v: KinematicWorld(e) for v, e in envs.items()}
        worlds = [made[v] for v in arenas]
        # Episodes whose coverage is not asked for run compiled, grouped by arena.
        order = list(dict.fromkeys(arenas))
        codes = _Compiled(
            [compiled.arena_of(envs[v]) for v in order],
            np.array([order.index(v) for v in arenas], dtype=np.int64),
            np.array([g for g, _ in pairs], dtype=np.float64).reshape(-1, 2),
            np.array([s for _, s in pairs], dtype=np.float64).reshape(-1, 3),
        )
    _worker = _Worker(
        setup=setup,
        pairs=pairs,
        arenas=arenas,
        envs=[envs[v] for v in arenas],
        worlds=worlds,
        compiled=codes,
        built=object(),
    )


def _init_pool_worker(
    pairs: list[Pair],
    mode: str,
    arenas: list | None = None,
    physics: str = "mujoco",
    progress: Any = None,
) -> None:
    ignore_ctrl_c()  # the parent alone answers Ctrl-C (leaps_mj.workers)
    _init_worker(pairs, mode, arenas, physics)
    _worker.progress = progress


def _each(job: _Item, report: Callable[[Any], None] | None = None) -> _ItemDone:
    """One item of :meth:`FitnessPool.each` on a fresh serial pool over the starts (in a
    worker, its own): ``fn``'s result, the episodes and primitives it ran, the texts it
    scored. Without ``report``, reports go to the worker's progress queue."""
    if report is None:
        progress = _worker.progress

        def report(message: Any) -> None:
            if progress is not None:
                progress.put((job.index, message))

    pairs, arenas = job.pairs, job.arenas
    if pairs is None:
        pairs, arenas = _worker.pairs, _worker.arenas
    with FitnessPool(pairs, job.cfg, workers=1, arenas=arenas) as pool:
        out = job.fn(pool, job.item, report)
        return _ItemDone(out, pool.evaluations, pool.primitives, list(pool.runs))


def _run(job: _Run) -> _Batch:
    """Returns and successes of a program on the worker's training starts of those indices, the
    primitives it ran, and (when asked) each episode's interpreter ``Coverage``."""
    program, idx, cover = job
    w = _worker
    rets, wins, steps, covs = np.empty(len(idx)), np.empty(len(idx), bool), 0, []
    if w.worlds is not None and not cover:
        arenas, which, goals, starts = w.compiled
        code, cfg = compiled.compile_program(program), InterpreterConfig(mode=w.mode)
        idx = np.asarray(idx)
        for a in np.unique(which[idx]):
            at = which[idx] == a
            r, s, n = compiled.run_episodes(code, arenas[a], goals[idx[at]], starts[idx[at]], cfg)
            rets[at], wins[at] = r, s
            steps += int(n.sum())
        return _Batch(rets, wins, steps, covs)
    if w.worlds is not None:
        cfg = InterpreterConfig(mode=w.mode, coverage=cover)
        for k, i in enumerate(idx):
            world = w.worlds[i]
            world.reset(*w.pairs[i])
            result = run_program(program, world, cfg)
            rets[k], wins[k] = world.ret, world.success
            steps += world.steps
            if cover:
                covs.append(result.coverage)
        return _Batch(rets, wins, steps, covs)
    interpreter = InterpreterConfig(coverage=True) if cover else None
    for k, i in enumerate(idx):
        goal, start = w.pairs[i]
        t = rollout(
            program, w.envs[i], goal=goal, start=start, mode=w.mode, interpreter=interpreter
        )
        rets[k], wins[k] = t.episode_return, t.success
        steps += t.steps
        if cover:
            covs.append(t.coverage)
    return _Batch(rets, wins, steps, covs)


class FitnessPool:
    """Scores programs on fixed training starts: cached by text, run in a pool of processes.

    A program may be scored on a prefix of the starts first (a screening) and on more of them
    later; what it has run is kept, so no episode runs twice. Results come back in the order
    asked, so 1 or N workers give the same scores.

    Attributes:
        evaluations: Program episodes run (one program from one start); cache hits cost none.
        primitives: Arena primitives those episodes ran (a DRL agent's budget is counted so).
    """

    def __init__(
        self,
        pairs: list[Pair],
        cfg: FitnessConfig,
        workers: int = 0,
        arenas: list[Variant | None] | None = None,
    ):
        """``arenas``: the arena variant of each pair (None: the packaged arena)."""
        self.pairs = list(pairs)
        self.arenas = list(arenas) if arenas is not None else [None] * len(self.pairs)
        self.cfg = cfg
        self.workers = max(1, workers or (os.cpu_count() or 1))
        self.runs: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # line -> per-start results
        self.tokens: dict[str, int] = {}
        self._coverage: dict[str, list] = {}
        self._texts: dict[int, tuple[Program, str]] = {}
        self.evaluations = 0
        self.primitives = 0
        self._elsewhere: set[str] = set()  # texts scored by :meth:`each`'s fresh pools
        self._pool = None
        self._progress = None
        if cfg.physics == "kinematic":
            compiled.warm_up()  # before the fork: a cold cache compiles once, not in every worker
        if self.workers > 1:
            # fork: workers inherit the loaded modules; made before any torch work in the caller.
            ctx = get_context("fork" if "fork" in get_all_start_methods() else "spawn")
            self._progress = ctx.Queue()  # for :meth:`each`: inherited, as queues must be
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=ctx,
                initializer=_init_pool_worker,
                initargs=(self.pairs, cfg.mode, self.arenas, cfg.physics, self._progress),
            )
        else:
            self._built = self._serve()

    @property
    def distinct(self) -> int:
        """Distinct programs scored (here and by :meth:`each`)."""
        return len(self._elsewhere.union(self.runs))

    def each(
        self,
        fn: Callable[[FitnessPool, Any, Callable[[Any], None]], Any],
        items: Sequence[Any],
        on_report: Callable[[int, Any], None] | None = None,
    ) -> list:
        """``fn(pool, item, report)`` for every item, in parallel in this pool's workers (one
        item a worker at a time) or here, each on a fresh serial pool over the same starts:
        what an item scores is not shared with another, so its result and its episodes do not
        depend on which worker ran it or after what. For work made of many small scorings (a
        refinement): a worker that runs it whole sends no program to another process.

        Results come back in the order of ``items``; the episodes the items ran count here.
        ``report(message)`` in ``fn`` calls ``on_report(item index, message)`` here, as it
        comes (progress)."""
        if self._pool is None:
            on = on_report or (lambda k, message: None)
            done = [
                _each(
                    _Item(fn, item, k, self.cfg, self.pairs, self.arenas), functools.partial(on, k)
                )
                for k, item in enumerate(items)
            ]
        else:
            jobs = [_Item(fn, item, k, self.cfg, None, None) for k, item in enumerate(items)]
            futures = [self._pool.submit(_each, job) for job in jobs]
            try:
                while True:
                    self._drain(on_report, wait=0.05)
                    if all(f.done() for f in futures):
                        break
                done = [f.result() for f in futures]
                self._drain(on_report, wait=0.1)  # a last report may trail its result
            except BaseException:
                self.kill()  # a worker may be minutes into an item: no waiting for it
                raise
        out = []
        for d in done:
            self.evaluations += d.evaluations
            self.primitives += d.primitives
            self._elsewhere.update(d.texts)
            out.append(d.result)
        return out

    def _drain(self, on_report: Callable[[int, Any], None] | None, wait: float) -> None:
        try:
            while True:
                k, message = (
                    self._progress.get(timeout=wait) if wait else self._progress.get_nowait()
                )
                wait = 0.0
                if on_report is not None:
                    on_report(k, message)
        except queue.Empty:
            pass

    def screen_size(self, per_corner: int) -> int | None:
        """Leading training starts that hold ``per_corner`` of each corner (a screening's
        prefix); None when that is no screening (0, or every start)."""
        n = per_corner * max(1, len(self.pairs) // self.cfg.per_corner)
        return n if 0 < n < len(self.pairs) else None

    def score(
        self,
        programs: Sequence[Program],
        n: int | None = None,
        same: Sequence[tuple[Program, np.ndarray] | None] | None = None,
    ) -> list[ProgramScore]:
        """Scores of ``programs`` (canonical ones: see :func:`leaps_mj.dsl.printer.canonical`)
        on the first ``n``
        training starts (None: all), in their order.

        ``same``: per program, None or (base, mask): on the starts where ``mask`` (a bool array
        over at least the first ``n`` starts) is True the program runs exactly as ``base`` did
        (an edit the base's :meth:`coverage` shows was never reached), so those episodes are
        copied from ``base``'s, which is scored first, and not run again.
        """
        n = len(self.pairs) if n is None else min(n, len(self.pairs))
        same = list(same) if same is not None else [None] * len(programs)
        bases = {self._text(b[0]): b[0] for b in same if b is not None}
        if bases:
            self.score(list(bases.values()), n)
        texts = [self._text(p) for p in programs]
        jobs: dict[str, _Pending] = {}
        for t, p, b in zip(texts, programs, same, strict=True):
            have = len(self.runs[t][0]) if t in self.runs else 0
            if have < n and t not in jobs:
                idx = np.arange(have, n)
                base, copied = None, None
                if b is not None and self._text(b[0]) != t:
                    base, copied = self._text(b[0]), np.asarray(b[1][have:n], bool)
                    idx = idx[~copied]
                jobs[t] = _Pending(p, have, idx, base, copied)
                self.tokens[t] = len(p)
        todo = [_Run(j.program, j.idx, False) for j in jobs.values() if len(j.idx)]
        raw = iter(self._map(todo))
        for t, j in jobs.items():
            have = j.have
            rets, wins = np.empty(n - have), np.empty(n - have, bool)
            if j.base is not None:
                rets[j.copied] = self.runs[j.base][0][have:n][j.copied]
                wins[j.copied] = self.runs[j.base][1][have:n][j.copied]
            if len(j.idx):
                batch = next(raw)
                rets[j.idx - have], wins[j.idx - have] = batch.returns, batch.successes
                self.evaluations += len(j.idx)
                self.primitives += batch.primitives
            old = self.runs.get(t, (np.empty(0), np.empty(0, bool)))
            self.runs[t] = (np.concatenate([old[0], rets]), np.concatenate([old[1], wins]))
        return [self._summary(t, n) for t in texts]

    def _text(self, program: Program) -> str:
        """The program's key, its one-line text (``to_line``), printed once per program object:
        a race asks for the same candidates heat after heat."""
        hit = self._texts.get(id(program))
        if hit is None:
            if len(self._texts) >= 20_000:  # a round's candidates; older ones are seldom asked
                self._texts.clear()
            hit = self._texts[id(program)] = (program, to_line(program))  # keeps the id taken
        return hit[1]

    def coverage(self, program: Program, known: dict[int, object] | None = None) -> list:
        """Where ``program`` went on each training start (interpreter ``Coverage``s), for
        telling which edits of it could change which episodes. ``known``: start index ->
        coverage already known (e.g. carried over from the program it was edited from); the
        other episodes are run again to record it, and counted."""
        text = self._text(program)
        if text in self._coverage:
            return self._coverage[text]
        known = known or {}
        todo = np.array([i for i in range(len(self.pairs)) if i not in known], int)
        chunk = max(1, math.ceil(len(todo) / (4 * self.workers)))
        parts = [todo[k : k + chunk] for k in range(0, len(todo), chunk)]
        out = dict(known)
        for idx, batch in zip(
            parts, self._map([_Run(program, idx, True) for idx in parts]), strict=True
        ):
            out.update(zip(idx.tolist(), batch.coverages, strict=True))
            self.evaluations += len(idx)
            self.primitives += batch.primitives
            self._remember(text, program, idx, batch.returns, batch.successes)
        covs = [out[i] for i in range(len(self.pairs))]
        self._coverage = {text: covs}  # the latest program's only: they are large
        return covs

    def _remember(self, text: str, program: Program, idx, rets, wins) -> None:
        """Keeps runs of ``program`` on starts ``idx`` that extend its known prefix."""
        known = self.runs.get(text, (np.empty(0), np.empty(0, bool)))
        r, w = list(known[0]), list(known[1])
        got = dict(zip(idx.tolist(), zip(rets.tolist(), wins.tolist(), strict=True), strict=True))
        while len(r) in got:
            ret, win = got.pop(len(r))
            r.append(ret)
            w.append(win)
        if len(r) > len(known[0]):
            self.runs[text] = (np.array(r, float), np.array(w, bool))
            self.tokens[text] = len(program)

    def _serve(self) -> object:
        """Builds this process's worker state for this pool's starts (a serial pool's: one
        process serves every serial pool in it, so it is built again when another one built
        its own since)."""
        _init_worker(self.pairs, self.cfg.mode, self.arenas, self.cfg.physics)
        return _worker.built

    def _map(self, jobs: list[_Run]) -> list[_Batch]:
        if not jobs:
            return []
        if self._pool is None:
            if _worker is None or _worker.built is not self._built:
                self._built = self._serve()
            return [_run(j) for j in jobs]
        chunk = max(1, math.ceil(len(jobs) / (4 * self.workers)))
        return list(self._pool.map(_run, jobs, chunksize=chunk))

    def _summary(self, text: str, n: int) -> ProgramScore:
        rets, wins = self.runs[text]
        # np.mean's own sums and division, without its dispatch (a round asks thousands)
        ret = float(_sum(rets[:n]) / n)
        succ = float(_sum(wins[:n], dtype=np.float64) / n)
        fit = ret + self.cfg.success_bonus * succ - self.cfg.token_penalty * self.tokens[text]
        return ProgramScore(fitness=fit, mean_return=ret, success_rate=succ)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def kill(self) -> None:
        """Ends the workers now, whatever they are running (an interrupt)."""
        if self._pool is not None:
            end_workers(self._pool)
            self._pool = None

    def __enter__(self) -> FitnessPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Unwinding (Ctrl-C, an error): end the workers now. A clean shutdown waits for them, and
        # a second Ctrl-C inside that wait left the command hung after "interrupted".
        if exc_type is not None:
            self.kill()
        else:
            self.close()
