"""Program syntax trees (frozen dataclasses) and their token-sequence form."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from leaps_mj.dsl.tokens import Tok


@dataclass(frozen=True)
class Cond:
    """A thresholded condition, possibly under a chain of NOTs.

    Attributes:
        kind: One of the condition tokens (NEAR_GOAL, FACING_GOAL, NEAR_OBSTACLE, NEAR_BORDER,
            and the probes BLOCKED_AHEAD, BLOCKED_LEFT, BLOCKED_RIGHT).
        threshold: The condition holds when the measured quantity is below it.
        nots: How many NOTs were written before it; only its parity matters (NOT NOT c is c).
    """

    kind: Tok
    threshold: float
    nots: int = 0

    @property
    def negated(self) -> bool:
        return self.nots % 2 == 1


@dataclass(frozen=True)
class Action:
    """MOVE p or TURN p. ``line``: the source line (0 when unknown), not part of equality."""

    kind: Tok
    param: float
    line: int = field(default=0, compare=False)


@dataclass(frozen=True)
class While:
    cond: Cond
    body: tuple[Stmt, ...]
    line: int = field(default=0, compare=False)


@dataclass(frozen=True)
class If:
    """IF cond then [ELSE orelse]; ``orelse`` is None when there is no ELSE branch."""

    cond: Cond
    then: tuple[Stmt, ...]
    orelse: tuple[Stmt, ...] | None = None
    line: int = field(default=0, compare=False)


Stmt = Action | While | If


class TokenSeq(NamedTuple):
    """A program as tokens, one float parameter per token (0 for tokens without one)."""

    ids: np.ndarray  # int64[L]
    params: np.ndarray  # float32[L]


@dataclass(frozen=True)
class Program:
    body: tuple[Stmt, ...] = ()

    def to_tokens(self) -> TokenSeq:
        """The token form (no EOS): WHILE c DO s* END, IF c s* [ELSE s*] END."""
        ids: list[int] = []
        params: list[float] = []
        _emit_block(self.body, ids, params)
        return TokenSeq(np.asarray(ids, np.int64), np.asarray(params, np.float32))

    def __len__(self) -> int:
        """Number of tokens in the token form (counted, not emitted: a search asks it of every
        candidate; each compound statement's count is remembered, see :class:`StmtMemo`)."""
        return _count_block(self.body)


class StmtMemo:
    """Values computed once per statement object, by its id: the object is held, so its id is
    not reused while the entry lives; cleared when full. Edits share every statement off the
    edited path with the program they edit, so a value of thousands of candidates of one
    program costs their new statements only."""

    def __init__(self, limit: int = 100_000):
        self._values: dict[int, tuple[Stmt, object]] = {}
        self._limit = limit

    def get(self, s: Stmt):
        hit = self._values.get(id(s))
        return None if hit is None else hit[1]

    def put(self, s: Stmt, value):
        if len(self._values) >= self._limit:
            self._values.clear()
        self._values[id(s)] = (s, value)
        return value


def own_tokens(s: Stmt) -> int:
    """Tokens of a statement itself, its blocks' statements not counted: an action 1,
    ``WHILE NOT* c DO ... END`` 4 + NOTs, ``IF NOT* c ... [ELSE ...] END`` 3 + NOTs (+1 ELSE)."""
    if isinstance(s, Action):
        return 1
    if isinstance(s, While):
        return 4 + s.cond.nots
    return 3 + s.cond.nots + (s.orelse is not None)


_COUNTS = StmtMemo()  # each compound statement's token count


def _count_stmt(s: Stmt) -> int:
    if type(s) is Action:
        return 1
    hit = _COUNTS.get(s)
    if hit is not None:
        return hit
    n = own_tokens(s)
    if isinstance(s, While):
        n += _count_block(s.body)
    else:
        n += _count_block(s.then) + _count_block(s.orelse or ())
    return _COUNTS.put(s, n)


def _count_block(body: tuple[Stmt, ...]) -> int:
    return sum([_count_stmt(s) for s in body])


def _emit_cond(cond: Cond, ids: list[int], params: list[float]) -> None:
    ids.extend([Tok.NOT] * cond.nots)
    params.extend([0.0] * cond.nots)
    ids.append(cond.kind)
    params.append(cond.threshold)


def _emit_block(body: tuple[Stmt, ...], ids: list[int], params: list[float]) -> None:
    for s in body:
        if isinstance(s, Action):
            ids.append(s.kind)
            params.append(s.param)
        elif isinstance(s, While):
            ids.append(Tok.WHILE)
            params.append(0.0)
            _emit_cond(s.cond, ids, params)
            ids.append(Tok.DO)
            params.append(0.0)
            _emit_block(s.body, ids, params)
            ids.append(Tok.END)
            params.append(0.0)
        else:
            ids.append(Tok.IF)
            params.append(0.0)
            _emit_cond(s.cond, ids, params)
            _emit_block(s.then, ids, params)
            if s.orelse is not None:
                ids.append(Tok.ELSE)
                params.append(0.0)
                _emit_block(s.orelse, ids, params)
            ids.append(Tok.END)
            params.append(0.0)


def walk(body: tuple[Stmt, ...]):
    """Yields every statement of a block, depth first, in source order."""
    for s in body:
        yield s
        if isinstance(s, While):
            yield from walk(s.body)
        elif isinstance(s, If):
            yield from walk(s.then)
            if s.orelse is not None:
                yield from walk(s.orelse)


def depth(body: tuple[Stmt, ...]) -> int:
    """Nesting depth: 0 for a flat sequence of actions."""
    best = 0
    for s in body:
        if isinstance(s, While):
            best = max(best, 1 + depth(s.body))
        elif isinstance(s, If):
            best = max(best, 1 + depth(s.then), 1 + depth(s.orelse or ()))
    return best
