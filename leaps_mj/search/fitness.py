"""Fitness of programs on fixed training starts, scored in a pool that lives for a whole search."""

from __future__ import annotations

import functools
import itertools
import math
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_all_start_methods, get_context
from typing import Any

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While
from leaps_mj.dsl.interpreter import MODES
from leaps_mj.dsl.printer import fmt_param, to_line
from leaps_mj.search.evaluate import is_blocked
from leaps_mj.sim import cases
from leaps_mj.sim.cases import TRAIN_ON
from leaps_mj.sim.geometry import Layout
from leaps_mj.sim.starts import sample_start
from leaps_mj.sim.variants import Variant, sample_free_goal
from leaps_mj.workers import end_workers, ignore_ctrl_c

TRAIN_STREAM = 0x7A1
"""Training starts come from (seed, corner, TRAIN_STREAM) streams; the ``eval`` yardstick draws
from (seed, corner), so no training start is ever a held-out one. (The tag goes last and is not
zero: numpy's SeedSequence reads [s, 1, 0] as [s, 1], which would repeat a yardstick stream.)"""

Pair = tuple[tuple[float, float], tuple[float, float, float]]

PHYSICS = ("kinematic", "mujoco")


@dataclass(frozen=True)
class FitnessConfig:
    """What a search optimises: the mean over a fixed set of training starts (common random
    numbers: every candidate meets the same starts)."""

    per_corner: int = 64
    """Training starts per goal corner searched."""
    blocked_share: float = 0.5
    """Share of each corner's training starts whose straight path the obstacle blocks. The
    arena's own draw has ~27% of them, and a random sample of a few starts often has none, so
    the search would never be paid for the detour."""
    success_bonus: float = 20.0
    """Fitness = mean return + success_bonus x success rate: the return barely separates a near
    miss from a success (the goal bonus is earned only on arrival)."""
    token_penalty: float = 0.05
    """Fitness lost per token of the program: a length prior (shorter at equal success is
    better). Single-corner CEM, two seeds, held-out success: 0 -> 82.1-86.4% with 64-token
    programs; 0.05 -> 84.6/85.6% (64 tokens); 0.15 -> 86.8/78.0% (2 and 10 tokens)."""
    mode: str = "cyclic"
    """``once`` (the reference) or ``cyclic`` program semantics."""
    seed: int = 0
    """Seeds the training starts."""
    physics: str = "kinematic"
    """``kinematic``: candidates run by the arena's substep rules in closed form
    (:mod:`leaps_mj.sim.kinematic`; episodes agree with MuJoCo's to ~1e-6 in return), compiled
    (:mod:`leaps_mj.sim.compiled`, ~300x faster than MuJoCo on bench_env's episodes; episodes
    whose coverage a refinement asks for run in Python); ``mujoco``: by MuJoCo itself. The best
    program is scored by MuJoCo either way."""
    train_on: str = "corners"
    """Where training episodes come from: ``corners`` (the arena's goal corners), ``layouts``
    (every generalisation case in turn: goals anywhere, moved, extra and resized arenas,
    passages) or one case alone by its name (``goals``: goal points anywhere in the free space;
    ``extra``, ...); see :mod:`leaps_mj.sim.cases`."""

    def __post_init__(self) -> None:
        if self.per_corner < 1:
            raise ValueError(f"per_corner must be >= 1, got {self.per_corner}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not 0.0 <= self.blocked_share <= 1.0:
            raise ValueError(f"blocked_share must be in [0, 1], got {self.blocked_share}")
        for name in ("success_bonus", "token_penalty"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {self.physics!r}")
        if self.train_on not in TRAIN_ON:
            raise ValueError(f"train_on must be one of {TRAIN_ON}, got {self.train_on!r}")


@dataclass(frozen=True)
class ProgramScore:
    """A program's record on the training starts."""

    fitness: float
    mean_return: float
    success_rate: float


def training_episodes(
    layout: Layout,
    goals: Sequence[tuple[float, float]],
    cfg: FitnessConfig,
    arena: Variant | None = None,
) -> tuple[list[Pair], list[Variant | None]]:
    """The training (goal, start) pairs and the arena of each (None: ``arena``'s, the packaged
    one when that is None too). ``corners``: :func:`training_starts` in ``layout`` (on a variant
    with free goals, ``per_corner`` x 4 episodes each with its own free goal); ``layouts`` or a
    case: ``per_corner`` x 4 episodes of the generalisation cases from training streams, cases
    taking turns (one case alone: its own draws). ``blocked_share`` of them blocked wherever
    the layouts have that many."""
    if cfg.train_on == "corners" and not (arena is not None and arena.free_goals):
        return training_starts(layout, goals, cfg), [arena] * (cfg.per_corner * len(goals))
    if cfg.train_on == "corners":
        rng = np.random.default_rng([cfg.seed, FREE_GOAL_TRAIN_STREAM])

        def draw() -> Iterator[cases.Episode]:
            while True:
                goal = sample_free_goal(rng, layout)
                yield cases.Episode(arena, goal, sample_start(rng, goal, layout))

        draws = draw()
    else:
        draws = cases.iter_training_episodes(cfg.train_on, cfg.seed)
    n = cfg.per_corner * 4
    chosen = _stratified(
        draws, n, cfg.blocked_share, lambda e: is_blocked(e.start, e.goal, e.arena.layout)
    )
    return [(e.goal, e.start) for e in chosen], [e.arena for e in chosen]


FREE_GOAL_TRAIN_STREAM = 0xF6EE7A1
"""Training episodes on a variant with free goals come from (seed, FREE_GOAL_TRAIN_STREAM); its
held-out judgement draws from (seed, 0xF6EE)."""


def _stratified(draws: Iterator, n: int, share: float, blocked: Callable) -> list:
    """``n`` draws, ``round(n * share)`` of them blocked, interleaved so that every prefix keeps
    the share. A layout that has too few blocked starts (none, on an empty floor) gives up on
    the share after 20 x n draws and fills the rest with clear ones.

    Raises:
        RuntimeError: Not even clear draws fill ``n`` in 1,000 x n draws.
    """
    want_blocked = round(n * share)
    kinds: dict[bool, list] = {True: [], False: []}
    want = {True: want_blocked, False: n - want_blocked}
    for k, item in enumerate(itertools.islice(draws, 1000 * n)):
        if k == 20 * n and len(kinds[True]) < want[True]:  # so few blocked starts: take clear
            want = {True: len(kinds[True]), False: n - len(kinds[True])}
        kind = blocked(item)
        if len(kinds[kind]) < want[kind]:
            kinds[kind].append(item)
        if all(len(kinds[k]) == want[k] for k in kinds):
            break
    else:
        raise RuntimeError(f"could not draw {n} training starts")
    order = sorted(
        [((i + 0.5) / max(want[k], 1), not k, p) for k in kinds for i, p in enumerate(kinds[k])],
        key=lambda t: (t[0], t[1]),
    )
    return [p for *_, p in order]


def training_starts(
    layout: Layout, goals: Sequence[tuple[float, float]], cfg: FitnessConfig
) -> list[Pair]:
    """(goal, start) pairs: ``per_corner`` per goal, ``blocked_share`` of them blocked (as many
    as the layout has: see :func:`_stratified`).

    Each corner draws from its own stream, rejecting starts of the kind already filled, so a
    corner's starts do not depend on which other corners are searched. The list interleaves the
    corners, and within a corner blocked and clear starts in proportion, so every prefix of it
    (what a screening scores) is balanced too.
    """
    per_goal: list[list[Pair]] = []
    for goal in goals:
        goal = tuple(goal)
        rng = np.random.default_rng([cfg.seed, layout.goals.index(goal), TRAIN_STREAM])

        def draw(goal=goal, rng=rng) -> Iterator[Pair]:
            while True:
                yield (goal, sample_start(rng, goal, layout))

        per_goal.append(
            _stratified(
                draw(), cfg.per_corner, cfg.blocked_share, lambda p: is_blocked(p[1], p[0], layout)
            )
        )
    return [per_goal[g][i] for i in range(cfg.per_corner) for g in range(len(goals))]


def canonical(program: Program) -> Program:
    """The program as its printed text reads back: what ``best.prog`` will hold, so the fitness
    of a candidate is the fitness of the file written for it. Equal to ``parse(to_text(p))``,
    source lines included, for every program ``parse`` accepts (a test holds them equal),
    without the text: a search canonicalises tens of thousands of candidates."""
    body, _ = _canonical_block(program.body, 1)
    return Program(body)


@functools.lru_cache(maxsize=1 << 16)
def printed_value(value: float) -> float:
    """A parameter as printed and read back (cached: a race's candidates share their parameters;
    exact, as -0.0 and 0.0, the one pair of equal keys, both print as 0.000)."""
    return float(fmt_param(value))


def _canonical_block(body: tuple[Stmt, ...], line: int) -> tuple[tuple[Stmt, ...], int]:
    """The block printed from ``line`` on: its statements, and the line after it."""
    out: list[Stmt] = []
    for s in body:
        if type(s) is Action:
            out.append(Action(s.kind, printed_value(s.param), line))
            line += 1
            continue
        cond = Cond(s.cond.kind, printed_value(s.cond.threshold), s.cond.nots)
        if type(s) is While:
            inner, end = _canonical_block(s.body, line + 1)
            out.append(While(cond, inner, line))
        else:
            then, end = _canonical_block(s.then, line + 1)
            orelse = None
            if s.orelse is not None:
                orelse, end = _canonical_block(s.orelse, end + 1)
            out.append(If(cond, then, orelse, line))
        line = end + 1  # the closing brace's line
    return tuple(out), line


# --- workers -------------------------------------------------------------------------------------

_WORKER: dict = {}
_sum = np.add.reduce


def _init_worker(
    pairs: list[Pair], mode: str, arenas: list | None = None, physics: str = "mujoco"
) -> None:
    # One thread per worker: the pool has one process per core.
    os.environ["OMP_NUM_THREADS"] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass
    from leaps_mj.sim.env import ArenaEnv

    arenas = arenas or [None] * len(pairs)
    setup = (mode, physics)
    if _WORKER.get("setup") == setup and _WORKER["pairs"] == pairs and _WORKER["arenas"] == arenas:
        return  # built already, e.g. for FitnessPool.each: hundreds of layouts take seconds
    _WORKER["built"] = object()  # a serial pool that finds another one here builds its own again
    envs = {v: ArenaEnv(obs_mode="vector", arena=v.arena() if v else None) for v in set(arenas)}
    worlds = compiled = None
    if physics == "kinematic":
        from leaps_mj.sim.compiled import arena_of
        from leaps_mj.sim.kinematic import KinematicWorld

        made = {v: KinematicWorld(e) for v, e in envs.items()}
        worlds = [made[v] for v in arenas]
        # Episodes whose coverage is not asked for run compiled, grouped by arena.
        order = list(dict.fromkeys(arenas))
        compiled = (
            [arena_of(envs[v]) for v in order],
            np.array([order.index(v) for v in arenas], dtype=np.int64),
            np.array([g for g, _ in pairs], dtype=np.float64).reshape(-1, 2),
            np.array([s for _, s in pairs], dtype=np.float64).reshape(-1, 3),
        )
    _WORKER.update(
        setup=setup,
        envs=[envs[v] for v in arenas],
        pairs=pairs,
        arenas=arenas,
        mode=mode,
        worlds=worlds,
        compiled=compiled,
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
    _WORKER["progress"] = progress


def _each(job: tuple, report: Callable[[Any], None] | None = None) -> tuple:
    """One item of :meth:`FitnessPool.each` on a fresh serial pool over the starts (in a
    worker, its own): ``fn``'s result, the episodes and primitives it ran, the texts it
    scored. Without ``report``, reports go to the worker's progress queue."""
    fn, item, index, cfg, pairs, arenas = job
    if report is None:
        progress = _WORKER.get("progress")

        def report(message: Any) -> None:
            if progress is not None:
                progress.put((index, message))

    if pairs is None:
        pairs, arenas = _WORKER["pairs"], _WORKER["arenas"]
    with FitnessPool(pairs, cfg, workers=1, arenas=arenas) as pool:
        out = fn(pool, item, report)
        return out, pool.evaluations, pool.primitives, list(pool.runs)


def _run(job: tuple[Program, Sequence[int], bool]) -> tuple[np.ndarray, np.ndarray, int, list]:
    """Returns and successes of a program on the worker's training starts of those indices, the
    primitives it ran, and (when asked) each episode's interpreter ``Coverage``."""
    from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
    from leaps_mj.sim.rollout import rollout

    program, idx, cover = job
    envs, pairs, mode, worlds = (_WORKER[k] for k in ("envs", "pairs", "mode", "worlds"))
    rets, wins, steps, covs = np.empty(len(idx)), np.empty(len(idx), bool), 0, []
    if worlds is not None and not cover:
        from leaps_mj.sim.compiled import compile_program, run_episodes

        arenas, which, goals, starts = _WORKER["compiled"]
        code, cfg, idx = compile_program(program), InterpreterConfig(mode=mode), np.asarray(idx)
        for a in np.unique(which[idx]):
            at = which[idx] == a
            r, w, n = run_episodes(code, arenas[a], goals[idx[at]], starts[idx[at]], cfg)
            rets[at], wins[at] = r, w
            steps += int(n.sum())
        return rets, wins, steps, covs
    if worlds is not None:
        cfg = InterpreterConfig(mode=mode, coverage=cover)
        for k, i in enumerate(idx):
            world = worlds[i]
            world.reset(*pairs[i])
            result = run_program(program, world, cfg)
            rets[k], wins[k] = world.ret, world.success
            steps += world.steps
            if cover:
                covs.append(result.coverage)
        return rets, wins, steps, covs
    interpreter = InterpreterConfig(coverage=True) if cover else None
    for k, i in enumerate(idx):
        goal, start = pairs[i]
        t = rollout(program, envs[i], goal=goal, start=start, mode=mode, interpreter=interpreter)
        rets[k], wins[k] = t.episode_return, t.success
        steps += t.steps
        if cover:
            covs.append(t.coverage)
    return rets, wins, steps, covs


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
            from leaps_mj.sim.compiled import warm_up

            warm_up()  # before the fork: a cold cache compiles once, not in every worker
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
                _each((fn, item, k, self.cfg, self.pairs, self.arenas), functools.partial(on, k))
                for k, item in enumerate(items)
            ]
        else:
            jobs = [(fn, item, k, self.cfg, None, None) for k, item in enumerate(items)]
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
        for result, evaluations, primitives, texts in done:
            self.evaluations += evaluations
            self.primitives += primitives
            self._elsewhere.update(texts)
            out.append(result)
        return out

    def _drain(self, on_report: Callable[[int, Any], None] | None, wait: float) -> None:
        import queue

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
        """Scores of ``programs`` (canonical ones: see :func:`canonical`) on the first ``n``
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
        jobs: dict[str, tuple[Program, int, np.ndarray, str | None, np.ndarray | None]] = {}
        for t, p, b in zip(texts, programs, same, strict=True):
            have = len(self.runs[t][0]) if t in self.runs else 0
            if have < n and t not in jobs:
                idx = np.arange(have, n)
                base, copied = None, None
                if b is not None and self._text(b[0]) != t:
                    base, copied = self._text(b[0]), np.asarray(b[1][have:n], bool)
                    idx = idx[~copied]
                jobs[t] = (p, have, idx, base, copied)
                self.tokens[t] = len(p)
        todo = [(p, idx, False) for p, _, idx, _, _ in jobs.values() if len(idx)]
        raw = iter(self._map(todo))
        for t, (_, have, idx, base, copied) in jobs.items():
            rets, wins = np.empty(n - have), np.empty(n - have, bool)
            if base is not None:
                rets[copied] = self.runs[base][0][have:n][copied]
                wins[copied] = self.runs[base][1][have:n][copied]
            if len(idx):
                r, w, steps, _ = next(raw)
                rets[idx - have], wins[idx - have] = r, w
                self.evaluations += len(idx)
                self.primitives += steps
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
        for idx, (rets, wins, steps, covs) in zip(
            parts, self._map([(program, idx, True) for idx in parts]), strict=True
        ):
            out.update(zip(idx.tolist(), covs, strict=True))
            self.evaluations += len(idx)
            self.primitives += steps
            self._remember(text, program, idx, rets, wins)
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
        return _WORKER["built"]

    def _map(self, jobs: list) -> list:
        if not jobs:
            return []
        if self._pool is None:
            if _WORKER.get("built") is not self._built:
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
