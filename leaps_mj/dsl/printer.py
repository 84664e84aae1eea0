"""Prints programs in the canonical form people read: one statement a line, blocks in braces."""

from __future__ import annotations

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
