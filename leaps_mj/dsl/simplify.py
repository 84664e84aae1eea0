"""Readability rewrites for found programs: fold NOTs, drop empty blocks, invert, merge actions."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from typing import NamedTuple

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While
from leaps_mj.dsl.tokens import PARAM_RANGES, Tok

# Rewrite names, in the order they are reported.
FOLD_NOT = "fold NOT chain"
DROP_EMPTY = "drop empty block"
DROP_EMPTY_ELSE = "drop empty ELSE"
INVERT_IF = "IF c {} ELSE {s} -> IF NOT c {s}"
MERGE_TURN = "merge adjacent TURNs"
MERGE_MOVE = "merge adjacent MOVEs"


class SimplifyResult(NamedTuple):
    program: Program
    applied: dict[str, int]  # rewrite name -> how many times it was applied


def _fold(cond: Cond, counts: Counter) -> Cond:
    if cond.nots > 1:
        counts[FOLD_NOT] += 1
        return replace(cond, nots=cond.nots % 2)
    return cond


def _merged(a: Action, b: Action) -> Action | None:
    if a.kind != b.kind:
        return None
    rng = PARAM_RANGES[a.kind]
    total = a.param + b.param
    if not (rng.lo - 1e-9 <= total <= rng.hi + 1e-9):
        return None
    return Action(a.kind, min(max(total, rng.lo), rng.hi), a.line)


def _block(body: tuple[Stmt, ...], counts: Counter) -> tuple[Stmt, ...]:
    out: list[Stmt] = []
    for s in body:
        if isinstance(s, While):
            inner = _block(s.body, counts)
            if not inner:
                counts[DROP_EMPTY] += 1
                continue
            s = While(_fold(s.cond, counts), inner, s.line)
        elif isinstance(s, If):
            then = _block(s.then, counts)
            orelse = _block(s.orelse, counts) if s.orelse is not None else None
            cond = _fold(s.cond, counts)
            if orelse is not None and not orelse:
                counts[DROP_EMPTY_ELSE] += 1
                orelse = None
            if not then and orelse is None:
                counts[DROP_EMPTY] += 1
                continue
            if not then:
                counts[INVERT_IF] += 1
                cond = replace(cond, nots=(cond.nots + 1) % 2)
                then, orelse = orelse, None
            s = If(cond, then, orelse, s.line)
        elif out and isinstance(out[-1], Action):
            merged = _merged(out[-1], s)
            if merged is not None:
                counts[MERGE_TURN if s.kind == Tok.TURN else MERGE_MOVE] += 1
                out[-1] = merged
                continue
        out.append(s)
    return tuple(out)


def simplify(program: Program) -> SimplifyResult:
    """Applies the rewrites until none applies.

    Folding NOTs and dropping empty blocks change no step of any run. A merge keeps the same poses
    in free space but takes fewer steps, so idle penalties, bounces and where truncation falls can
    differ: evaluate both programs when it matters.
    """
    counts: Counter = Counter()
    body = program.body
    while True:
        before = sum(counts.values())
        body = _block(body, counts)
        if sum(counts.values()) == before:
            break
    order = [FOLD_NOT, DROP_EMPTY, DROP_EMPTY_ELSE, INVERT_IF, MERGE_TURN, MERGE_MOVE]
    return SimplifyResult(Program(body), {k: counts[k] for k in order if counts[k]})
