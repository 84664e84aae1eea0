"""Prints programs in the canonical form people read: one statement a line, blocks in braces."""

from __future__ import annotations

import functools

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, StmtMemo, While

INDENT = "  "


def fmt_param(value: float) -> str:
    """Three decimals; never ``-0.000``."""
    text = f"{value:.3f}"
    return "0.000" if text == "-0.000" else text


def cond_text(cond: Cond) -> str:
    return "NOT " * cond.nots + f"{cond.kind.name} {fmt_param(cond.threshold)}"


def stmt_head(s: Stmt) -> str:
    """A statement's first line without its block: ``MOVE 0.200``, ``WHILE NEAR_GOAL 0.200 DO``."""
    if isinstance(s, Action):
        return f"{s.kind.name} {fmt_param(s.param)}"
    if isinstance(s, While):
        return f"WHILE {cond_text(s.cond)} DO"
    return f"IF {cond_text(s.cond)}"


def _lines(body: tuple[Stmt, ...], level: int, out: list[str]) -> None:
    pad = INDENT * level
    for s in body:
        if isinstance(s, Action):
            out.append(pad + stmt_head(s))
            continue
        out.append(f"{pad}{stmt_head(s)} {{")
        _lines(s.body if isinstance(s, While) else s.then, level + 1, out)
        if isinstance(s, If) and s.orelse is not None:
            out.append(f"{pad}}} ELSE {{")
            _lines(s.orelse, level + 1, out)
        out.append(pad + "}")


def to_text(program: Program) -> str:
    """The canonical printed form (no trailing newline; the empty program prints as "")."""
    out: list[str] = []
    _lines(program.body, 0, out)
    return "\n".join(out)


_LINES = StmtMemo()  # each statement's one-line text


def _stmt_line(s: Stmt) -> str:
    hit = _LINES.get(s)
    if hit is not None:
        return hit
    if isinstance(s, Action):
        text = stmt_head(s)
    else:
        inner = _line(s.body if isinstance(s, While) else s.then)
        text = f"{stmt_head(s)} {{ {inner} }}" if inner else f"{stmt_head(s)} {{ }}"
        if isinstance(s, If) and s.orelse is not None:
            other = _line(s.orelse)
            text += f" ELSE {{ {other} }}" if other else " ELSE { }"
    return _LINES.put(s, text)


def _line(body: tuple[Stmt, ...]) -> str:
    return "; ".join([_stmt_line(s) for s in body])


def to_line(program: Program) -> str:
    """The canonical form on one line, statements separated by "; " (``parse`` reads it back);
    injective, like :func:`to_text`."""
    return _line(program.body)


def canonical(program: Program) -> Program:
    """The program as its printed text reads back: parameters at the printed precision,
    statements numbered by the lines they print on. Equal to ``parse(to_text(p))``, source lines
    included, for every program ``parse`` accepts (a test holds them equal), without making the
    text: a search canonicalises tens of thousands of candidates, and what it scores is then
    the file it writes."""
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
