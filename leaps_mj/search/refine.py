"""Refinement in program space after CEM: enumerated rule insertions, raced on more starts.

CEM's best programs steer for the goal and bounce off walls; what they lack is a rule for the
obstacle, and a useful one is a coupled change (a guard, a turn away *and* a step) that random
latent samples almost never contain and that a random edit almost never makes whole. So this
stage does not sample edits: it lists them. Every block B of the program (its body and each
branch) is guarded in turn by every rule of a small grid, ``IF c {leaf} ELSE {B}``, where c is a
condition (either sign, a few thresholds) and the leaf one to three actions (a few turns and
step lengths); beside them, the program with any one of its actions taken out (CEM's programs
carry blind steps that no rule guards and no insertion removes). The candidates are screened
on a prefix of the training starts, the best are scored on all of them, the best few have
their parameters tuned (the polish, CMA-ES), and the best of those replaces the program if it
beats it. Rounds repeat until one finds nothing better.

Three things make the stage less dependent on the program CEM hands it. First the program is
pruned: cut to the shortest that removing rules reaches with a fitness within a tolerance of it,
because CEM's bests often carry rules that barely pay (a guard that never holds, a turn that
helps a few starts), and a greedy stage cannot take them out once the rules that would pay need
their place. Then the rounds run along several chains (two by default) that part after the
first round, each started by the best first rule of its own structure: which rule a greedy
search keeps first decides where it can go, and the best first rule is often not the one that
leads furthest. And the stage refines more than one program (``starts``, six by default, two
at a time on two cores): CEM's best and the best of fresh populations of CEM's first
iteration, keeping the end fittest on four times the stage's training starts once the two
fittest there are tuned there (:func:`leaps_mj.search.search.choose`). A converged
CEM best often leaves the rounds on a structure they cannot leave, while a rougher program of
another structure, refined, ends well above it.

It scores on its own, larger set of training starts (``per_corner``): with 64 a corner, picking
the best of ~2,000 listed candidates picked programs that won 98% of those starts and 86% of
unseen ones; with 256 the winner on them and on unseen starts agree far better.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from itertools import pairwise

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.interpreter import COVERAGE_KINDS, Coverage, EndReason, InterpreterConfig
from leaps_mj.dsl.printer import canonical, printed_value, to_line
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.cem import CEMConfig, Found, polish
from leaps_mj.search.fitness import ProgramScore
from leaps_mj.search.mutate import blocks, set_block
from leaps_mj.search.pool import FitnessPool


@dataclass(frozen=True)
class RefineConfig:
    """The rule grid, the race and the rounds."""

    rounds: int = 5
    """Rounds of insertion at most (each adds one rule); 0 turns the stage off."""
    per_corner: int = 256
    """Training starts per corner this stage scores on (the first 64 are CEM's)."""
    race: tuple[tuple[int, int], ...] = ((8, 200), (16, 24))
    """The screening, heat by heat: (starts per corner, candidates kept). Every candidate runs
    the first heat; the best ``kept`` of each heat run the next one on more starts (what they
    ran already is not run again), and the survivors of the last heat are scored on all
    ``per_corner`` starts."""
    polish_top: int = 4
    """Best candidates whose parameters are tuned (CMA-ES) before one is chosen."""
    polish_evals: int = 6_000
    """Program episodes for each of those tunings."""
    polish_per_corner: int = 64
    """Starts per corner the tuning scores on (0, or ``per_corner`` or more: all of them); the
    tuned and untuned finalists are then compared on all of them. On 64 the same episodes buy
    CMA-ES four times the steps of a tuning on 256."""
    polish_sigma: float = 0.15
    """CMA-ES initial step, as a fraction of each parameter's range."""
    prune_tolerance: float = 0.5
    """Before the rounds, the program is cut to the shortest that removing rules reaches (an IF
    replaced by one of its branches, a WHILE by its body or nothing) with a fitness within this
    of the start's: a rule that barely pays blocks the rules that would (negative: no
    pruning)."""
    prune_beam: int = 8
    """Programs the pruning keeps of each step, the fittest first (it steps breadth-first
    through removals; many tie within the tolerance and the steps grow combinatorially: 12-54
    a step for the shipped VAE's 64-token programs on 256 starts). From the shipped weights 8
    reaches the same pruned programs as 64 on the four corners and on all of them, in a sixth
    of the time (a rough start: 2.6 s against 17.5 s)."""
    starts: int = 6
    """Programs the stage refines, each on its own (two at a time on two cores: see
    :func:`refine_all`), the fittest end kept (``choose_per_corner``): CEM's best and the best
    of ``starts - 1`` further populations of CEM's first iteration (around the same warm start,
    each from its own random stream). What the stage is handed decides more than its settings:
    from CEM's converged best the rounds often stall on a structure they cannot leave, while a
    rougher program of another structure refines further. Over eight single-corner searches
    from the shipped weights (four corners, two seeds) the held-out mean was 86.5% with 1,
    92.7% with 2, 95.7% with 4, 97.3% with 6 (lowest 95.4%) and 97.5% with 8; 6 is what fits a
    single-corner search into a minute on 2 cores."""
    choose_per_corner: int = 1024
    """Training starts per corner the fittest of the refined programs is chosen on (the same
    streams drawn further: the stage's own starts and more; 0 or at most ``per_corner``: on
    the stage's own). Each program ends fittest on the starts it was refined on, so the fittest
    of several there is partly the luckiest, and refining more programs gained little: over
    eight single-corner searches from the shipped weights, chosen on the stage's 256 starts a
    corner, six programs refined reached 96.3% held-out on average (lowest 92.1%), four 96.2%;
    chosen on 1,024, 97.3% (lowest 95.4%). A few thousand episodes. With ``search --train-on
    layouts`` they are layout episodes too (4,096: ~25 s to draw and build), and tuning there
    lifted the seed-0 program from 92.4 / 90.8 / 68.4 / 94.8% to 95.2 / 98.8 / 79.2 / 99.2% on
    the goals / moved / extra / big cases, and from 94.9% to 99.5% on the base corners."""
    tune_evals: int = 200_000
    """Program episodes per corner for tuning the parameters (CMA-ES) of the ``tune_top``
    fittest refined programs on the choice's starts (``choose_per_corner``) before the choice
    (0: no tuning; the choice is then on the untuned programs). The rounds
    tune their finalists on 64 starts a corner; tuned again on 1,024 the programs carry over
    to unseen starts better: over the same eight single-corner searches (six programs refined)
    the held-out mean rose from 97.3% to 98.5%, the lowest from 95.4% to 97.1% ((0, 0) seed 0:
    95.6% -> 97.9%). ~2 s a program for one corner."""
    tune_top: int = 2
    """Refined programs tuned so (one a worker on two cores): the fittest on the choice's starts
    before tuning. A tuning only gains, so an untuned one cannot win; over eight single-corner
    searches with all six tuned (from a step of 0.15), the one kept was always one of the two
    fittest before tuning."""
    tune_sigma: float = 0.05
    """That tuning's initial CMA-ES step, as a fraction of each parameter's range: the programs
    are tuned already (on fewer starts), and from 0.15 one program's tuning from one seed found
    nothing better in 200,000 episodes; from 0.05 six seeds took it from 95.6% held-out to
    97.9-98.8% (0.02 and 0.035 alike, 0.1 96.8-99.0%)."""
    choose_success_bonus: float = 1000.0
    """The success bonus of that tuning and of the choice (the search's fitness has 20): they
    count success first. Held-out success, the yardstick, follows the success rate on the
    choice's 1,024 starts a corner closely, and the fitness with its return less so (one
    program's tunings with the search's fitness from five seeds: fitness 69.60-70.25 against
    held-out 94.8-98.3% in no order, success there 96.9-99.1% in nearly the held-out's). Over
    the eight searches, tuning and choosing with the search's fitness reached 98.0% held-out on
    average (lowest 96.7%), success first 98.5% (lowest 97.1%)."""
    chains: int = 2
    """Chains of rounds: the best ``chains`` programs of the first round (of distinct
    structures, each better than the start) are each refined on, greedily, and the best program
    any chain ends on is returned. Which rule a greedy search keeps first decides where it can
    go, and the best first rule is often not the one that leads furthest."""
    drop: bool = True
    """Also list every program one action shorter (an action taken out of a block that keeps
    another statement), beside the insertions: CEM's programs carry actions no rule guards
    (a blind step after a loop), and no insertion takes one out. From the shipped weights,
    two programs refined, it raised (1, 0) from 94.2% to 97.9% held-out and (with the pruning
    of 8) the mean of eight corner/seed pairs from 91.9% to 92.7%; a few dozen candidates a
    round."""
    replace: bool = False
    """Also list every block replaced by every leaf of the grid (an edit of a rule's action, or
    a rule removed with what it guarded), beside the insertions."""
    max_tokens: int = 96
    """Candidates longer than this are not listed (CEM's programs have up to 64 tokens)."""
    thresholds: dict = field(
        default_factory=lambda: {
            Tok.NEAR_GOAL: (0.15, 0.3),
            Tok.FACING_GOAL: (0.4, 0.8),
            Tok.NEAR_OBSTACLE: (0.09, 0.15, 0.22),
            Tok.NEAR_BORDER: (0.1, 0.18),
        }
    )
    """Condition thresholds tried (each with and without NOT)."""
    turns: tuple[float, ...] = (-1.0, -0.5, 0.5, 1.0)
    moves: tuple[float, ...] = (0.06, 0.15, 0.3)

    def __post_init__(self) -> None:
        checks = {
            "rounds": self.rounds >= 0,
            "per_corner": self.per_corner >= 1,
            "race": len(self.race) >= 1
            and all(n >= 0 and k >= 1 for n, k in self.race)
            and all(a[0] <= b[0] and a[1] >= b[1] for a, b in pairwise(self.race)),
            "polish_top": self.polish_top >= 1,
            "starts": self.starts >= 1,
            "chains": self.chains >= 1,
            "prune_beam": self.prune_beam >= 1,
            "choose_per_corner": self.choose_per_corner >= 0,
            "tune_evals": self.tune_evals >= 0,
            "tune_sigma": 0.0 < self.tune_sigma <= 1.0,
            "tune_top": self.tune_top >= 1,
            "choose_success_bonus": math.isfinite(self.choose_success_bonus),
            "polish_evals": self.polish_evals >= 0,
            "polish_per_corner": self.polish_per_corner >= 0,
            "polish_sigma": 0.0 < self.polish_sigma <= 1.0,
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


Edit = tuple
"""What made a candidate from its program, for telling from the program's coverage where it
cannot differ: ``("guard", block path, cond)`` (a rule at the top of that block),
``("if", (block path, i), "then" | "orelse")`` (that IF replaced by a branch),
``("while", (block path, i), "body" | "")`` (that WHILE replaced by its body or by nothing) or
``("drop", block path, i)`` (that block's i-th statement, an action, taken out)."""


def _distinct_edits(
    made: Iterable[tuple[tuple, Edit]], cfg: RefineConfig, exclude: Program | None = None
) -> list[tuple[Program, Edit]]:
    """The programs of ``made`` (bodies with their edits) within the token limit, first of
    each text kept. The bodies are edits of a canonical program by the grid's (printed) values,
    so they are canonical but for their source lines, which are not renumbered: thousands of
    candidates are made a round and few are kept (:func:`refine` renumbers what it returns).
    (Their one-line texts cost their new statements only: see ``to_line``.)"""
    out: dict[str, tuple[Program, Edit]] = {}
    for body, edit in made:
        p = Program(body)
        if len(p) <= cfg.max_tokens:
            out.setdefault(to_line(p), (p, edit))
    if exclude is not None:
        out.pop(to_line(exclude), None)
    return list(out.values())


def _distinct(
    bodies: Iterable[tuple], cfg: RefineConfig, exclude: Program | None = None
) -> list[Program]:
    """The programs of ``bodies`` within the token limit, first of each text kept."""
    return [p for p, _ in _distinct_edits(((b, None) for b in bodies), cfg, exclude)]


def insertion_edits(program: Program, cfg: RefineConfig) -> list[tuple[Program, Edit]]:
    """:func:`insertions`, each with its edit."""
    conds, leaves = cfg.rules()
    program = canonical(program)
    return _distinct_edits(
        (
            (set_block(program.body, path, (If(c, leaf, block),)), ("guard", path, c))
            for path, block in blocks(program.body)
            for c in conds
            for leaf in leaves
        ),
        cfg,
    )


def insertions(program: Program, cfg: RefineConfig) -> list[Program]:
    """Every program one guarded rule away from ``program`` (distinct, canonical, in order)."""
    return [p for p, _ in insertion_edits(program, cfg)]


def deletion_edits(program: Program, cfg: RefineConfig) -> list[tuple[Program, Edit]]:
    """Every program one action shorter than ``program``: an action taken out of a block that
    keeps at least one statement (distinct, canonical but for source lines, in order), each
    with its edit."""
    program = canonical(program)
    made = [
        (set_block(program.body, path, (*block[:i], *block[i + 1 :])), ("drop", path, i))
        for path, block in blocks(program.body)
        if len(block) > 1
        for i, s in enumerate(block)
        if isinstance(s, Action)
    ]
    return _distinct_edits(made, cfg, exclude=program)


def replacements(program: Program, cfg: RefineConfig) -> list[Program]:
    """Every program with one block replaced by one leaf of the grid (distinct, canonical, in
    order; the program itself excluded)."""
    _, leaves = cfg.rules()
    program = canonical(program)
    bodies = (
        set_block(program.body, path, leaf) for path, _ in blocks(program.body) for leaf in leaves
    )
    return _distinct(bodies, cfg, exclude=program)


def pruning_edits(program: Program, cfg: RefineConfig) -> list[tuple[Program, Edit]]:
    """:func:`prunings`, each with its edit."""

    def spliced(body: tuple, i: int, inner: tuple) -> tuple:
        return (*body[:i], *inner, *body[i + 1 :])

    program = canonical(program)
    made = []
    for path, block in blocks(program.body):
        for i, s in enumerate(block):
            if isinstance(s, If):
                options = [("if", "then", s.then), ("if", "orelse", s.orelse or ())]
            elif isinstance(s, While):
                options = [("while", "body", s.body), ("while", "", ())]
            else:
                continue
            made += [
                (set_block(program.body, path, spliced(block, i, inner)), (kind, (path, i), keep))
                for kind, keep, inner in options
            ]
    return _distinct_edits(made, cfg, exclude=program)


def prunings(program: Program, cfg: RefineConfig) -> list[Program]:
    """Every program one rule shorter than ``program``: an IF replaced by its THEN or its ELSE
    branch, a WHILE by its body or by nothing (distinct, canonical, in order)."""
    return [p for p, _ in pruning_edits(program, cfg)]


MAX_EVALS = InterpreterConfig().max_evals


def unchanged(edit: Edit, cov: Coverage) -> bool:
    """Whether the program ``edit`` makes runs exactly as the program it edits did on the
    episode whose coverage is ``cov``: a rule whose condition held at no entry of its block, an
    IF whose dropped branch never ran, a WHILE that never looped (or always looped once, when
    its body is kept), an action dropped from a block that never ran. Conservative where the
    evaluation budget could tell them apart. (One episode of :func:`unchanged_masks`.)"""
    return bool(unchanged_masks([edit], [cov])[0][0])


def _same(
    pool: FitnessPool, base: Program, edits: list[Edit], covs: list | None = None
) -> list[tuple[Program, np.ndarray]]:
    """For each edit of ``base``: (base, the starts where its program runs as ``base`` did),
    from ``covs``, base's coverage (None: the pool's)."""
    covs = pool.coverage(base) if covs is None else covs
    return [(base, mask) for mask in unchanged_masks(edits, covs)]


def unchanged_masks(edits: list[Edit], covs: list[Coverage]) -> list[np.ndarray]:
    """On which of the episodes ``covs`` each edit runs exactly as before (:func:`unchanged`'s
    rule; one bool array per edit), by array comparisons over the episodes: thousands of edits
    meet the same few blocks, and one Python call per (edit, episode) would cost about what
    running the episode does."""
    ok = np.array([c.end != EndReason.EVAL_BUDGET for c in covs], bool)
    evals = np.array([c.evals for c in covs])
    blocks_at: dict = {}
    records: dict = {}
    out = []
    for kind, where, what in edits:
        if kind in ("guard", "drop"):
            if where not in blocks_at:
                seen = [c.blocks.get(where) for c in covs]
                empty = (0, [np.inf] * 4, [-np.inf] * 4)
                rows = [s if s is not None else empty for s in seen]
                blocks_at[where] = (
                    np.array([s is None for s in seen], bool),
                    np.array([r[0] for r in rows]),
                    np.array([r[1] for r in rows], float).reshape(-1, 4),
                    np.array([r[2] for r in rows], float).reshape(-1, 4),
                )
            never, entries, lo, hi = blocks_at[where]
            if kind == "drop":
                out.append(ok & never)
                continue
            k = COVERAGE_KINDS.index(what.kind)
            held = hi[:, k] >= what.threshold if what.nots % 2 else lo[:, k] < what.threshold
            out.append(ok & (never | ((evals + entries <= MAX_EVALS) & ~held)))
            continue
        assert kind in ("if", "while"), kind
        key = (kind, where, what)
        if key not in records:
            table = "ifs" if kind == "if" else "whiles"
            slot = (1 if what == "then" else 0) if kind == "if" else (1 if what == "body" else 0)
            recs = [getattr(c, table).get(where) for c in covs]
            records[key] = np.array([r is None or not r[slot] for r in recs], bool)
        out.append(ok & records[key])
    return out


def carried(cov: Coverage, edit: Edit, program: Program) -> Coverage:
    """The coverage of ``program`` pruned by ``edit`` on an episode that ``unchanged`` clears:
    the same run, its paths renumbered (the spliced statements take the removed one's place)."""
    return _carrier(edit, program)(cov)


def _carrier(edit: Edit, program: Program) -> Callable[[Coverage], Coverage]:
    """:func:`carried` for one edit of one program, over many episodes."""
    kind, (at, i), keep = edit
    assert kind in ("if", "while"), kind
    stmt = dict(blocks(program.body))[at][i]
    inner = getattr(stmt, keep) if keep else ()
    m, d = len(inner or ()), len(at)

    def block(q: tuple) -> tuple | None:  # a block path's new path; None: it is gone
        if len(q) <= d or q[:d] != at:
            return q
        (j, br), rest = q[d], q[d + 1 :]
        if j < i:
            return q
        if j > i:
            return (*at, (j + m - 1, br), *rest)
        if br != keep or not rest:  # the dropped branch, or the kept block itself: dissolved
            return None
        (k, br2), rest2 = rest[0], rest[1:]
        return (*at, (i + k, br2), *rest2)

    def stmt_key(key: tuple) -> tuple | None:
        q, j = key
        if q == at:
            return None if j == i else (q, j if j < i else j + m - 1)
        if len(q) == d + 1 and q[:d] == at and q[d] == (i, keep):
            return (at, i + j)  # a statement of the kept block, now in its parent
        nq = block(q)
        return None if nq is None else (nq, j)

    def carry(cov: Coverage) -> Coverage:
        out = Coverage(evals=cov.evals, end=cov.end)  # evals: an upper bound (tests are gone)
        out.blocks = {nq: v for q, v in cov.blocks.items() if (nq := block(q)) is not None}
        out.ifs = {nk: list(v) for k, v in cov.ifs.items() if (nk := stmt_key(k)) is not None}
        out.whiles = {nk: list(v) for k, v in cov.whiles.items() if (nk := stmt_key(k)) is not None}
        return out

    return carry


def prune(start: Found, pool: FitnessPool, cfg: RefineConfig) -> Found:
    """The shortest program that removing rules from ``start`` reaches (one at a time, through
    programs that all score within ``cfg.prune_tolerance`` of ``start``) with a fitness within
    that of ``start``'s; of equal length the fitter, of equals the first found. ``start`` when
    none is shorter. Scores on all of ``pool``'s starts."""
    if cfg.prune_tolerance < 0:
        return start
    floor = start.score.fitness - cfg.prune_tolerance
    best, seen = start, {to_line(start.program)}
    # each program of the frontier with how it was made: (parent, its coverage, edit, mask),
    # so its own coverage is the parent's carried over wherever the edit changed nothing
    frontier: list[tuple[Found, tuple | None]] = [(start, None)]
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
                parent, pcovs, edit, mask = origin
                carry = _carrier(edit, parent)
                known = {int(k): carry(pcovs[k]) for k in np.flatnonzero(mask)}
            covs = pool.coverage(f.program, known)
            sames = _same(pool, f.program, [e for _, e in made], covs)
            for (p, e), sm in zip(made, sames, strict=True):
                cands.append(p)
                same.append(sm)
                made_by.append((f.program, covs, e, sm[1]))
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


def structure(program: Program) -> str:
    """The program's tokens without their parameters: what a tuning cannot change."""
    return " ".join(Tok(int(i)).name for i in program.to_tokens().ids)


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
    origin: int = 0  # which of the refined programs (RefineConfig.starts) it started from


@dataclass
class RefineResult:
    start: Found
    best: Found
    pruned: Found | None = None  # where the rounds started: ``start`` less the rules pruned
    rounds: list[Round] = field(default_factory=list)
    starts: int = 0  # training starts its fitness is measured on
    evaluations: int = 0
    seconds: float = 0.0
    origin: int = 0  # which of the refined programs it is (RefineConfig.starts; 0: CEM's best)
    chosen_on: ProgramScore | None = None
    """``best``'s score on the starts the refined programs were chosen between, when those
    were more than its own (``RefineConfig.choose_per_corner``; with the choice's
    ``choose_success_bonus``)."""
    tuned: Found | None = None
    """``best`` with its parameters tuned on those starts (``RefineConfig.tune_evals``), scored
    there as ``chosen_on`` is; ``best`` itself when no tuning beat it; None when it was not
    among the ``tune_top`` fittest there. The choice compares these."""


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
    untuned, and the finalists (the race's best ``polish_top``, and then the best of further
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
    tune = CEMConfig(polish_evals=cfg.polish_evals, polish_sigma=cfg.polish_sigma)
    n_tune = pool.screen_size(cfg.polish_per_corner)
    picked = ranked[: cfg.polish_top]
    seen = {structure(p) for _, p in picked}
    for s, p in ranked[cfg.polish_top :]:
        if len(seen) >= structures:
            break
        if structure(p) not in seen:
            seen.add(structure(p))
            picked.append((s, p))
    tuned = [
        polish(Found(p, None, s), pool, tune, seed + k, n=n_tune).program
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
    ends on. ``origin`` labels the result and its rounds (see ``RefineConfig.starts``)."""
    t0 = time.perf_counter()
    e0 = pool.evaluations
    start = Found(found.program, None, pool.score([found.program])[0])
    out = RefineResult(start=start, best=start, pruned=start, starts=len(pool.pairs), origin=origin)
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
