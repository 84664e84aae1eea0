"""The edits the refinement lists (a rule inserted, an action dropped, a rule pruned, a block
replaced), and on which episodes an edit cannot change what the program does."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.interpreter import (
    COVERAGE_KINDS,
    BlockPath,
    Coverage,
    EndReason,
    InterpreterConfig,
)
from leaps_mj.dsl.printer import canonical, to_line
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.mutate import blocks, set_block


@dataclass(frozen=True)
class Guard:
    """A rule at the top of a block: ``IF cond {leaf} ELSE {block}``."""

    block: BlockPath
    cond: Cond


@dataclass(frozen=True)
class Unwrap:
    """A statement of a block replaced by one of its blocks: an IF by ``then`` or ``orelse``, a
    WHILE by its ``body`` or by nothing (``keep`` "")."""

    block: BlockPath
    index: int
    keep: str

    @property
    def kind(self) -> str:
        return "if" if self.keep in ("then", "orelse") else "while"


@dataclass(frozen=True)
class Drop:
    """An action taken out of a block."""

    block: BlockPath
    index: int


Edit = Guard | Unwrap | Drop
"""What made a candidate from its program, for telling from the program's coverage where it
cannot differ."""


class RuleGrid(Protocol):
    """What listing edits reads of a refinement's config (``RefineConfig`` is one)."""

    max_tokens: int

    def rules(self) -> tuple[list[Cond], list[tuple[Action, ...]]]: ...


def _distinct_edits(
    made: Iterable[tuple[tuple, Edit | None]], grid: RuleGrid, exclude: Program | None = None
) -> list[tuple[Program, Edit | None]]:
    """The programs of ``made`` (bodies with their edits) within the token limit, first of
    each text kept. The bodies are edits of a canonical program by the grid's (printed) values,
    so they are canonical but for their source lines, which are not renumbered: thousands of
    candidates are made a round and few are kept (the refinement renumbers what it returns).
    (Their one-line texts cost their new statements only: see ``to_line``.)"""
    out: dict[str, tuple[Program, Edit | None]] = {}
    for body, edit in made:
        p = Program(body)
        if len(p) <= grid.max_tokens:
            out.setdefault(to_line(p), (p, edit))
    if exclude is not None:
        out.pop(to_line(exclude), None)
    return list(out.values())


def insertion_edits(program: Program, grid: RuleGrid) -> list[tuple[Program, Guard]]:
    """:func:`insertions`, each with its edit."""
    conds, leaves = grid.rules()
    program = canonical(program)
    return _distinct_edits(
        (
            (set_block(program.body, path, (If(c, leaf, block),)), Guard(path, c))
            for path, block in blocks(program.body)
            for c in conds
            for leaf in leaves
        ),
        grid,
    )


def insertions(program: Program, grid: RuleGrid) -> list[Program]:
    """Every program one guarded rule away from ``program`` (distinct, canonical, in order)."""
    return [p for p, _ in insertion_edits(program, grid)]


def deletion_edits(program: Program, grid: RuleGrid) -> list[tuple[Program, Drop]]:
    """Every program one action shorter than ``program``: an action taken out of a block that
    keeps at least one statement (distinct, canonical but for source lines, in order), each
    with its edit."""
    program = canonical(program)
    made = [
        (set_block(program.body, path, (*block[:i], *block[i + 1 :])), Drop(path, i))
        for path, block in blocks(program.body)
        if len(block) > 1
        for i, s in enumerate(block)
        if isinstance(s, Action)
    ]
    return _distinct_edits(made, grid, exclude=program)


def replacements(program: Program, grid: RuleGrid) -> list[Program]:
    """Every program with one block replaced by one leaf of the grid (distinct, canonical, in
    order; the program itself excluded)."""
    _, leaves = grid.rules()
    program = canonical(program)
    made = (
        (set_block(program.body, path, leaf), None)
        for path, _ in blocks(program.body)
        for leaf in leaves
    )
    return [p for p, _ in _distinct_edits(made, grid, exclude=program)]


def pruning_edits(program: Program, grid: RuleGrid) -> list[tuple[Program, Unwrap]]:
    """:func:`prunings`, each with its edit."""

    def spliced(body: tuple, i: int, inner: tuple) -> tuple:
        return (*body[:i], *inner, *body[i + 1 :])

    program = canonical(program)
    made = []
    for path, block in blocks(program.body):
        for i, s in enumerate(block):
            if isinstance(s, If):
                options = [("then", s.then), ("orelse", s.orelse or ())]
            elif isinstance(s, While):
                options = [("body", s.body), ("", ())]
            else:
                continue
            made += [
                (set_block(program.body, path, spliced(block, i, inner)), Unwrap(path, i, keep))
                for keep, inner in options
            ]
    return _distinct_edits(made, grid, exclude=program)


def prunings(program: Program, grid: RuleGrid) -> list[Program]:
    """Every program one rule shorter than ``program``: an IF replaced by its THEN or its ELSE
    branch, a WHILE by its body or by nothing (distinct, canonical, in order)."""
    return [p for p, _ in pruning_edits(program, grid)]


def structure(program: Program) -> str:
    """The program's tokens without their parameters: what a tuning cannot change."""
    return " ".join(Tok(int(i)).name for i in program.to_tokens().ids)


# --- where an edit cannot change an episode -----------------------------------------------------

MAX_EVALS = InterpreterConfig().max_evals


def unchanged(edit: Edit, cov: Coverage) -> bool:
    """Whether the program ``edit`` makes runs exactly as the program it edits did on the
    episode whose coverage is ``cov``: a rule whose condition held at no entry of its block, an
    IF whose dropped branch never ran, a WHILE that never looped (or always looped once, when
    its body is kept), an action dropped from a block that never ran. Conservative where the
    evaluation budget could tell them apart. (One episode of :func:`unchanged_masks`.)"""
    return bool(unchanged_masks([edit], [cov])[0][0])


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
    for edit in edits:
        if isinstance(edit, Guard | Drop):
            where = edit.block
            if where not in blocks_at:
                seen = [c.blocks.get(where) for c in covs]
                nk = len(COVERAGE_KINDS)
                empty = (0, [np.inf] * nk, [-np.inf] * nk)
                rows = [s if s is not None else empty for s in seen]
                blocks_at[where] = (
                    np.array([s is None for s in seen], bool),
                    np.array([r[0] for r in rows]),
                    np.array([r[1] for r in rows], float).reshape(-1, nk),
                    np.array([r[2] for r in rows], float).reshape(-1, nk),
                )
            never, entries, lo, hi = blocks_at[where]
            if isinstance(edit, Drop):
                out.append(ok & never)
                continue
            cond = edit.cond
            k = COVERAGE_KINDS.index(cond.kind)
            held = hi[:, k] >= cond.threshold if cond.nots % 2 else lo[:, k] < cond.threshold
            out.append(ok & (never | ((evals + entries <= MAX_EVALS) & ~held)))
            continue
        if edit not in records:
            kind, where = edit.kind, (edit.block, edit.index)
            table = "ifs" if kind == "if" else "whiles"
            slot = (1 if edit.keep == "then" else 0) if kind == "if" else (edit.keep == "body")
            recs = [getattr(c, table).get(where) for c in covs]
            records[edit] = np.array([r is None or not r[int(slot)] for r in recs], bool)
        out.append(ok & records[edit])
    return out


def carried(cov: Coverage, edit: Unwrap, program: Program) -> Coverage:
    """The coverage of ``program`` pruned by ``edit`` on an episode that ``unchanged`` clears:
    the same run, its paths renumbered (the spliced statements take the removed one's place)."""
    return carrier(edit, program)(cov)


def carrier(edit: Unwrap, program: Program) -> Callable[[Coverage], Coverage]:
    """:func:`carried` for one edit of one program, over many episodes."""
    at, i, keep = edit.block, edit.index, edit.keep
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
