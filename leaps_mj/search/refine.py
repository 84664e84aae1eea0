"""Refinement in program space after CEM: rules listed, raced on more starts, tuned.

CEM's programs steer for the goal and bounce off walls; what they lack is a rule for the
obstacle, a coupled change (a guard, a turn away *and* a step) that random latent samples almost
never contain and that a random edit almost never makes whole. So this stage lists edits rather
than sampling them (:mod:`leaps_mj.search.edits`): every block guarded by every rule of a small
grid, and every action taken out. The candidates are raced on growing prefixes of the training
starts, the best few are tuned (:mod:`leaps_mj.search.tuning`), and the best replaces the
program if it beats it. Before the rounds the program is pruned to the shortest that keeps its
fitness; the rounds run along chains that part after the first; and several programs are
refined, each whole in one worker, the choice between them made on more starts
(:func:`leaps_mj.search.search.choose`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from itertools import pairwise
from typing import NamedTuple

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, Program
from leaps_mj.dsl.printer import canonical, printed_value, to_line
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.edits import (
    Edit,
    Unwrap,
    carrier,
    deletion_edits,
    insertion_edits,
    pruning_edits,
    replacements,
    structure,
    unchanged_masks,
)
from leaps_mj.search.fitness import Found, ProgramScore
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.tuning import TuneConfig, tune


@dataclass(frozen=True)
class RefineConfig:
    """The rule grid, the race, the rounds, and the choice between the programs refined."""

    rounds: int = 5
    """Rounds of insertion at most, each adding one rule; 0 turns the stage off."""
    per_corner: int = 256
    """Training starts per corner the stage scores on (CEM's 64 are their first quarter): the
    winner of thousands of candidates on 64 is partly the luckiest."""
    race: tuple[tuple[int, int], ...] = ((8, 200), (16, 24))
    """The heats, (starts per corner, candidates kept): every candidate runs the first, the best
    of each heat run the next on more starts, the survivors of the last are scored on all."""
    finalists: int = 4
    """Best candidates of a round that are tuned before one is chosen: a listed rule pays only
    once its numbers are tuned."""
    round_tuning: TuneConfig = TuneConfig(evals=6_000, sigma=0.15)
    """How each finalist is tuned."""
    round_tuning_per_corner: int = 64
    """Starts per corner that tuning scores on (0, or ``per_corner`` or more: all of them); on
    fewer starts the same episodes buy CMA-ES more steps. Tuned and untuned finalists are then
    compared on all."""
    prune_tolerance: float = 0.5
    """Before the rounds, the program is cut to the shortest that removing rules reaches (an IF
    replaced by one of its branches, a WHILE by its body or nothing) with a fitness within this
    of the start's: a rule that barely pays blocks the rules that would (negative: no
    pruning)."""
    prune_beam: int = 8
    """Programs the pruning keeps of each step, the fittest first: the steps grow
    combinatorially."""
    programs: int = 6
    """Programs refined, each on its own, two at a time on two cores (:func:`refine_all`): CEM's
    best and the best of ``programs - 1`` further populations of CEM's first iteration. What the
    stage is handed decides more than its settings."""
    choose_per_corner: int = 1024
    """Training starts per corner the refined programs are chosen on (the same streams drawn
    further; 0 or at most ``per_corner``: the stage's own): each ends fittest on its own starts,
    so the fittest of several there is partly the luckiest."""
    choice_tuning: TuneConfig = TuneConfig(evals=200_000, sigma=0.05)
    """How the ``choice_tuned`` fittest programs are tuned on the choice's starts before the
    choice; ``evals`` per searched corner (0: no tuning). They are tuned already, on fewer
    starts, hence the small first step."""
    choice_tuned: int = 2
    """Refined programs tuned so (one a worker on two cores): the fittest on the choice's starts.
    A tuning only gains, so an untuned one cannot win."""
    choose_success_bonus: float = 1000.0
    """The success bonus of that tuning and of the choice (the search's fitness has 20): they
    count success first, as the yardstick does; the rounds keep the search's fitness, whose
    return tells near misses apart."""
    chains: int = 2
    """Chains of rounds: the best ``chains`` programs of the first round (of distinct
    structures, each better than the start) are each refined on, greedily. The best first rule
    is often not the one that leads furthest."""
    drop: bool = True
    """Also list every program one action shorter (an action taken out of a block that keeps
    another statement): CEM's programs carry actions no rule guards, and no insertion removes."""
    replace: bool = False
    """Also list every block replaced by every leaf of the grid."""
    max_tokens: int = 96
    """Candidates longer than this are not listed (CEM's programs have up to 64 tokens)."""
    thresholds: dict = field(
        default_factory=lambda: {
            Tok.NEAR_GOAL: (0.15, 0.3),
            Tok.FACING_GOAL: (0.4, 0.8),
            Tok.NEAR_OBSTACLE: (0.09, 0.15, 0.22),
            Tok.NEAR_BORDER: (0.1, 0.18),
            Tok.BLOCKED_AHEAD: (0.12, 0.25),
            Tok.BLOCKED_LEFT: (0.15,),
            Tok.BLOCKED_RIGHT: (0.15,),
        }
    )
    """Condition thresholds of the grid's guards (each with and without NOT)."""
    turns: tuple[float, ...] = (-1.0, -0.5, 0.5, 1.0)
    """The grid's turns (rad)."""
    moves: tuple[float, ...] = (0.06, 0.15, 0.3)
    """The grid's steps."""

    def __post_init__(self) -> None:
        checks = {
            "rounds": self.rounds >= 0,
            "per_corner": self.per_corner >= 1,
            "race": len(self.race) >= 1
            and all(n >= 0 and k >= 1 for n, k in self.race)
            and all(a[0] <= b[0] and a[1] >= b[1] for a, b in pairwise(self.race)),
            "finalists": self.finalists >= 1,
            "programs": self.programs >= 1,
            "chains": self.chains >= 1,
            "prune_beam": self.prune_beam >= 1,
            "choose_per_corner": self.choose_per_corner >= 0,
            "choice_tuned": self.choice_tuned >= 1,
            "choose_success_bonus": math.isfinite(self.choose_success_bonus),
            "round_tuning_per_corner": self.round_tuning_per_corner >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"RefineConfig.{name} is out of range: {getattr(self, name)!r}")

    def to_dict(self) -> dict:
        thresholds = {t.name: list(v) for t, v in self.thresholds.items()}
        return asdict(self) | {"thresholds": thresholds}

    def rules(self) -> tuple[list[Cond], list[tuple[Action, ...]]]:
        """The grid: guards and leaves (a turn, a step, a turn and a step, two turns and a step)."""
        v = printed_value
        conds = [Cond(k, v(t), n) for k, ts in self.thresholds.items() for t in ts for n in (0, 1)]
        T = [Action(Tok.TURN, v(a)) for a in self.turns]
        M = [Action(Tok.MOVE, v(m)) for m in self.moves]
        leaves = [(t,) for t in T] + [(m,) for m in M]
        leaves += [(t, m) for t in T for m in M] + [(t, t, m) for t in T for m in M]
        return conds, leaves


def _same(
    pool: FitnessPool, base: Program, edits: list[Edit], covs: list | None = None
) -> list[tuple[Program, np.ndarray]]:
    """For each edit of ``base``: (base, the starts where its program runs as ``base`` did),
    from ``covs``, base's coverage (None: the pool's)."""
    covs = pool.coverage(base) if covs is None else covs
    return [(base, mask) for mask in unchanged_masks(edits, covs)]


class _MadeBy(NamedTuple):
    """How the pruning made a program: ``edit`` of ``parent``, whose coverage is ``coverage``;
    ``same``: the starts where the edit changes nothing."""

    parent: Program
    coverage: list
    edit: Unwrap
    same: np.ndarray


def prune(start: Found, pool: FitnessPool, cfg: RefineConfig) -> Found:
    """The shortest program that removing rules from ``start`` reaches (one at a time, through
    programs that all score within ``cfg.prune_tolerance`` of ``start``) with a fitness within
    that of ``start``'s; of equal length the fitter, of equals the first found. ``start`` when
    none is shorter. Scores on all of ``pool``'s starts."""
    if cfg.prune_tolerance < 0:
        return start
    floor = start.score.fitness - cfg.prune_tolerance
    best, seen = start, {to_line(start.program)}
    # each program of the frontier with how it was made, so that its own coverage is the
    # parent's carried over wherever the edit changed nothing
    frontier: list[tuple[Found, _MadeBy | None]] = [(start, None)]
    while frontier:
        cands, same, made_by = [], [], []
        for f, origin in frontier:
            made = [
                (p, e)
                for p, e in pruning_edits(f.program, cfg)
                if to_line(p) not in seen and not seen.add(to_line(p))
            ]
            if not made:
                continue
            known = None
            if origin is not None:
                carry = carrier(origin.edit, origin.parent)
                known = {int(k): carry(origin.coverage[k]) for k in np.flatnonzero(origin.same)}
            covs = pool.coverage(f.program, known)
            sames = _same(pool, f.program, [e for _, e in made], covs)
            for (p, e), sm in zip(made, sames, strict=True):
                cands.append(p)
                same.append(sm)
                made_by.append(_MadeBy(f.program, covs, e, sm[1]))
        scores = pool.score(cands, same=same)
        frontier = [
            (Found(p, None, s), o)
            for p, s, o in zip(cands, scores, made_by, strict=True)
            if s.fitness >= floor
        ]
        if len(frontier) > cfg.prune_beam:
            frontier = sorted(frontier, key=lambda fo: -fo[0].score.fitness)[: cfg.prune_beam]
        for f, _ in frontier:
            key = (len(f.program), -f.score.fitness)
            if key < (len(best.program), -best.score.fitness):
                best = f
    return best


@dataclass(frozen=True)
class Round:
    """One round of one chain, as the result records it."""

    round: int
    chain: int  # round 0 is shared; its record is repeated for each chain it starts
    candidates: int
    best_listed: float  # best fitness among the listed candidates before tuning
    best: float  # the program's fitness after the round (unchanged when nothing beat it)
    accepted: bool
    evaluations: int  # program episodes of this stage so far
    seconds: float
    program: str  # the program after the round, one line
    origin: int = 0  # which of the refined programs (RefineConfig.programs) it started from


@dataclass
class RefineResult:
    start: Found
    best: Found
    pruned: Found | None = None  # where the rounds started: ``start`` less the rules pruned
    rounds: list[Round] = field(default_factory=list)
    training_starts: int = 0  # training starts its fitness is measured on
    evaluations: int = 0
    seconds: float = 0.0
    origin: int = 0  # which of the refined programs it is (RefineConfig.programs; 0: CEM's best)
    chosen_on: ProgramScore | None = None
    """``best``'s score on the starts the refined programs were chosen between, when those
    were more than its own (``RefineConfig.choose_per_corner``; with the choice's
    ``choose_success_bonus``)."""
    tuned: Found | None = None
    """``best`` with its parameters tuned on those starts (``RefineConfig.choice_tuning``), scored
    there as ``chosen_on`` is; ``best`` itself when no tuning beat it; None when it was not
    among the ``choice_tuned`` fittest there. The choice compares these."""


def _race(
    cands: list[Program], pool: FitnessPool, race, same: list | None = None
) -> tuple[list[Program], list | None]:
    """The survivors of the screening heats, best first (first of equals: stable), and their
    ``same`` (see :meth:`FitnessPool.score`)."""
    for per_corner, kept in race:
        scores = pool.score(cands, pool.screen_size(per_corner), same=same)
        order = np.argsort([-s.fitness for s in scores], kind="stable")[:kept]
        cands = [cands[i] for i in order]
        same = [same[i] for i in order] if same is not None else None
    return cands, same


def _finalists(
    cur: Found, pool: FitnessPool, cfg: RefineConfig, seed: int, structures: int = 1
) -> tuple[int, float, list[Found]]:
    """One round from ``cur``: the number of candidates listed, the best fitness among them
    untuned, and the finalists (the race's best ``finalists``, and then the best of further
    structures until ``structures`` are there, tuned and untuned) scored on all starts, best
    first (first of equals: stable)."""
    made = insertion_edits(cur.program, cfg)
    if cfg.drop:  # shorter than the program, so never one of its insertions
        made += deletion_edits(cur.program, cfg)
    cands, edits = [p for p, _ in made], [e for _, e in made]
    if cfg.replace:  # a replacement changes its block wherever that runs: nothing to copy
        listed = set(cands)
        extra = [p for p in replacements(cur.program, cfg) if p not in listed]
        cands, edits = cands + extra, edits + [None] * len(extra)
    if not cands:
        return 0, float("-inf"), []
    covered = iter(_same(pool, cur.program, [e for e in edits if e is not None]))
    same = [next(covered) if e is not None else None for e in edits]
    top, same = _race(cands, pool, cfg.race, same)
    full = pool.score(top, same=same)
    ranked = sorted(zip(full, top, strict=True), key=lambda x: -x[0].fitness)
    n_tune = pool.screen_size(cfg.round_tuning_per_corner)
    picked = ranked[: cfg.finalists]
    seen = {structure(p) for _, p in picked}
    for s, p in ranked[cfg.finalists :]:
        if len(seen) >= structures:
            break
        if structure(p) not in seen:
            seen.add(structure(p))
            picked.append((s, p))
    tuned = [
        tune(Found(p, None, s), pool, cfg.round_tuning, seed + k, n=n_tune).program
        for k, (s, p) in enumerate(picked)
    ]
    # a tuning that won on its fewer starts may lose on all of them: the untuned stay in
    finalists = [p for _, p in picked] + tuned
    scored = [Found(p, None, s) for p, s in zip(finalists, pool.score(finalists), strict=True)]
    return len(cands), ranked[0][0].fitness, sorted(scored, key=lambda f: -f.score.fitness)


def refine(
    found: Found,
    pool: FitnessPool,
    cfg: RefineConfig,
    seed: int,
    on_round: Callable[[Round], None] | None = None,
    origin: int = 0,
) -> RefineResult:
    """Adds rules to ``found.program`` while one makes it better on ``pool``'s starts, along
    ``cfg.chains`` chains that part after the first round; returns the best program any of them
    ends on. ``origin`` labels the result and its rounds (see ``RefineConfig.programs``)."""
    t0 = time.perf_counter()
    e0 = pool.evaluations
    start = Found(found.program, None, pool.score([found.program])[0])
    out = RefineResult(
        start=start, best=start, pruned=start, training_starts=len(pool.pairs), origin=origin
    )
    if cfg.rounds == 0:
        return out
    base = out.pruned = prune(start, pool, cfg)

    def record(r: int, chain: int, n: int, listed: float, cur: Found, accepted: bool) -> None:
        rec = Round(
            round=r,
            chain=chain,
            candidates=n,
            best_listed=listed,
            best=cur.score.fitness,
            accepted=accepted,
            evaluations=pool.evaluations - e0,
            seconds=time.perf_counter() - t0,
            program=to_line(cur.program),
            origin=origin,
        )
        out.rounds.append(rec)
        if on_round is not None:
            on_round(rec)

    def better(f: Found, than: Found) -> bool:
        return f.score.fitness > than.score.fitness + 1e-9

    n, listed, scored = _finalists(base, pool, cfg, seed, structures=cfg.chains)
    heads: dict[str, Found] = {}  # the best finalist of each structure that beats the base
    for f in scored:
        if better(f, base) and len(heads) < cfg.chains:
            heads.setdefault(structure(f.program), f)
    if not heads:
        record(0, 0, n, listed, base, False)
    ends = []
    for c, cur in enumerate(heads.values()):
        record(0, c, n, listed, cur, True)
        for r in range(1, cfg.rounds):
            n, listed, scored = _finalists(cur, pool, cfg, seed + 1000 * r + 100_000 * c)
            accepted = bool(scored) and better(scored[0], cur)
            if accepted:
                cur = scored[0]
            record(r, c, n, listed, cur, accepted)
            if not accepted:
                break
        ends.append(cur)
    # the start stays in: pruning may have cost up to its tolerance (first of equals: stable);
    # so does the pruned program, which may beat the start when no chain beat it
    for f in (base, *ends):  # edits keep their parent's source lines: renumbered here
        f.program = canonical(f.program)
    out.best = max([start, base, *ends], key=lambda f: f.score.fitness)
    out.evaluations = pool.evaluations - e0
    out.seconds = time.perf_counter() - t0
    return out


def refine_all(
    founds: Sequence[Found],
    pool: FitnessPool,
    cfg: RefineConfig,
    seed: int,
    on_round: Callable[[Round], None] | None = None,
) -> list[RefineResult]:
    """:func:`refine` of each program (``origin`` = its index), each whole in one of
    ``pool``'s workers at once (:meth:`FitnessPool.each`): a refinement is thousands of small
    scorings whose texts, masks and tunings cost this process more than the episodes cost the
    workers, so refinements side by side, each scoring its own candidates, take half the time
    of one after another sharing the workers. Each refines from a cache of its own."""
    items = [(f, cfg, seed, k) for k, f in enumerate(founds)]
    report = (lambda k, rec: on_round(rec)) if on_round is not None else None
    return pool.each(_refine_item, items, report)


def _refine_item(pool: FitnessPool, item: tuple, report: Callable[[Round], None]) -> RefineResult:
    found, cfg, seed, origin = item
    return refine(found, pool, cfg, seed, report, origin=origin)
