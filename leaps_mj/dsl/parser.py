"""Parsers: strict for text written by people, lenient for decoded token sequences."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While
from leaps_mj.dsl.tokens import ACTIONS, CONDITIONS, PARAM_RANGES, Tok
from leaps_mj.errors import UserError, clip_text

KEYWORDS = {t.name: t for t in Tok if t not in (Tok.PAD, Tok.EOS)}


class ParseError(UserError, ValueError):
    """Bad program text: where (line, column, 1-based), what was found and what was expected."""

    def __init__(
        self, message: str, line: int, col: int, text: str, expected: str = "", source: str = ""
    ):
        self.message = message
        self.line = line
        self.col = col
        self.text = text
        self.expected = expected
        self.source = source or "<text>"
        super().__init__(f"{self.source}:{line}:{col}: {message}")


# --- lexer -------------------------------------------------------------------------------------


class _Lex(NamedTuple):
    kind: str  # "word", "number", "{", "}", ";", "eof", "bad"
    text: str
    line: int
    col: int


# Numbers and keywords are ASCII ([0-9], not \d: "MOVE \u0660.2" is not 0.2). A number glued to
# letters ("0x10", "1_0", "0.2.3") and a word with a non-ASCII letter in it ("M\u041eVE", a
# look-alike) are lexed whole, so the message names the whole thing.
_TOKEN_RE = re.compile(
    r"(?P<ws>[ \t\r]+)|(?P<nl>\n)|(?P<comment>#[^\n]*)"
    r"|(?P<number>[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?(?![\w.]))"
    r"|(?P<badnum>[+-]?\.?[0-9][\w.+-]*)"
    r"|(?P<word>[A-Za-z_][A-Za-z0-9_]*(?!\w))|(?P<badword>\w+)"
    r"|(?P<punct>[{};])|(?P<bad>.)"
)

MAX_NESTING = 100
"""Deepest nesting of WHILE/IF blocks the parsers accept (a message, not a RecursionError)."""


def _lex(text: str) -> list[_Lex]:
    out: list[_Lex] = []
    line, line_start = 1, 0
    for m in _TOKEN_RE.finditer(text):
        kind = m.lastgroup
        if kind == "nl":
            line += 1
            line_start = m.end()
            continue
        if kind in ("ws", "comment"):
            continue
        col = m.start() - line_start + 1
        value = m.group()
        out.append(_Lex(value if kind == "punct" else kind, value, line, col))
    col = len(text) - line_start + 1
    out.append(_Lex("eof", "", line, col))
    return out


def _describe(lex: _Lex) -> str:
    return "end of input" if lex.kind == "eof" else repr(clip_text(lex.text))


def _non_ascii(text: str) -> str:
    """Names the first non-ASCII character of ``text`` and where it sits in it."""
    import unicodedata

    i, ch = next((i, c) for i, c in enumerate(text) if not c.isascii())
    name = unicodedata.name(ch, "unnamed")
    return f"character {i + 1} is {ch!r} (U+{ord(ch):04X} {name}), not ASCII"


# --- strict text parser ------------------------------------------------------------------------


class _TextParser:
    """Recursive descent over the printed form (braces) and the token form (END), mixed freely."""

    def __init__(self, text: str, source: str):
        self.toks = _lex(text)
        self.i = 0
        self.depth = 0
        self.source = source

    def error(self, lex: _Lex, message: str, expected: str = "") -> ParseError:
        return ParseError(message, lex.line, lex.col, lex.text, expected, self.source)

    def peek(self) -> _Lex:
        return self.toks[self.i]

    def next(self) -> _Lex:
        lex = self.toks[self.i]
        self.i += 1
        if lex.kind == "badnum":
            raise self.error(
                lex,
                f"bad number {_describe(lex)}: parameters are decimal numbers such as 0.25, -1 or "
                "2e-1",
                "a number",
            )
        if lex.kind == "badword":
            raise self.error(
                lex, f"unknown word {_describe(lex)}: {_non_ascii(lex.text)}", "a keyword"
            )
        return lex

    def enter(self, opener: _Lex) -> None:
        """Counts one more open block; past MAX_NESTING the program is refused."""
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.error(
                opener, f"blocks nested more than {MAX_NESTING} deep", "a shallower program"
            )

    def keyword(self, lex: _Lex) -> Tok | None:
        if lex.kind != "word":
            return None
        tok = KEYWORDS.get(lex.text)
        if tok is None:
            hint = KEYWORDS.get(lex.text.upper())
            suggestion = f"; did you mean {hint.name}?" if hint is not None else ""
            raise self.error(lex, f"unknown word {_describe(lex)}{suggestion}", "a keyword")
        return tok

    def expect_word(self, tok: Tok, context: str) -> None:
        lex = self.next()
        if lex.kind != "word" or self.keyword(lex) != tok:
            raise self.error(
                lex, f"expected {tok.name} {context}, found {_describe(lex)}", tok.name
            )

    def param(self, tok: Tok, owner: _Lex) -> float:
        lex = self.next()
        if lex.kind != "number":
            raise self.error(
                lex, f"expected a number after {tok.name}, found {_describe(lex)}", "a number"
            )
        value = float(lex.text)
        rng = PARAM_RANGES[tok]
        if not math.isfinite(value) or not rng.contains(value):
            raise self.error(
                lex,
                f"{tok.name} parameter {lex.text} is outside its bounds [{rng.lo:g}, {rng.hi:g}]",
                f"a number in [{rng.lo:g}, {rng.hi:g}]",
            )
        return value

    def program(self) -> Program:
        body = self.block(terminators=())
        lex = self.peek()
        if lex.kind != "eof":
            raise self.error(lex, f"unexpected {_describe(lex)} at the top level", "a statement")
        return Program(body)

    def block(self, terminators: tuple[str, ...]) -> tuple[Stmt, ...]:
        """Statements until one of ``terminators`` ("}", "END", "ELSE", "eof") is next."""
        body: list[Stmt] = []
        while True:
            lex = self.peek()
            if lex.kind == ";":
                self.next()
                continue
            if lex.kind in ("eof", "}"):
                return tuple(body)
            if lex.kind == "word" and lex.text in ("END", "ELSE") and lex.text in terminators:
                return tuple(body)
            body.append(self.statement())

    def statement(self) -> Stmt:
        lex = self.next()
        if lex.kind == "bad":
            raise self.error(lex, f"unexpected character {lex.text!r}", "a statement")
        tok = self.keyword(lex)
        if tok in ACTIONS:
            return Action(tok, self.param(tok, lex), lex.line)
        if tok == Tok.WHILE:
            self.enter(lex)
            cond = self.cond()
            self.expect_word(Tok.DO, "after the WHILE condition")
            stmt: Stmt = While(cond, self.body(lex, "WHILE"), lex.line)
            self.depth -= 1
            return stmt
        if tok == Tok.IF:
            self.enter(lex)
            cond = self.cond()
            then, orelse = self.if_bodies(lex)
            self.depth -= 1
            return If(cond, then, orelse, lex.line)
        found = _describe(lex)
        raise self.error(
            lex, f"expected a statement (MOVE, TURN, WHILE, IF), found {found}", "a statement"
        )

    def cond(self) -> Cond:
        nots = 0
        while True:
            lex = self.next()
            tok = self.keyword(lex) if lex.kind == "word" else None
            if tok == Tok.NOT:
                nots += 1
                continue
            if tok in CONDITIONS:
                return Cond(tok, self.param(tok, lex), nots)
            names = ", ".join(t.name for t in sorted(CONDITIONS))
            raise self.error(
                lex, f"expected a condition ({names}), found {_describe(lex)}", "a condition"
            )

    def body(self, opener: _Lex, keyword: str) -> tuple[Stmt, ...]:
        """A braced block ``{ ... }`` or a token-form block closed by END."""
        if self.peek().kind == "{":
            self.next()
            stmts = self.block(terminators=())
            self.close_brace(opener, keyword)
            return stmts
        stmts = self.block(terminators=("END",))
        self.close_end(opener, keyword)
        return stmts

    def if_bodies(self, opener: _Lex) -> tuple[tuple[Stmt, ...], tuple[Stmt, ...] | None]:
        if self.peek().kind == "{":
            self.next()
            then = self.block(terminators=())
            self.close_brace(opener, "IF")
            if self.peek().kind == "word" and self.peek().text == "ELSE":
                else_lex = self.next()
                brace = self.next()
                if brace.kind != "{":
                    raise self.error(
                        brace, f"expected '{{' after ELSE, found {_describe(brace)}", "'{'"
                    )
                orelse = self.block(terminators=())
                self.close_brace(else_lex, "ELSE")
                return then, orelse
            return then, None
        then = self.block(terminators=("END", "ELSE"))
        if self.peek().text == "ELSE" and self.peek().kind == "word":
            else_lex = self.next()
            orelse = self.block(terminators=("END",))
            self.close_end(else_lex, "ELSE")
            return then, orelse
        self.close_end(opener, "IF")
        return then, None

    def close_brace(self, opener: _Lex, keyword: str) -> None:
        lex = self.next()
        if lex.kind != "}":
            where = f"the {keyword} block opened at line {opener.line}, column {opener.col}"
            raise self.error(lex, f"expected '}}' to close {where}, found {_describe(lex)}", "'}'")

    def close_end(self, opener: _Lex, keyword: str) -> None:
        lex = self.next()
        if not (lex.kind == "word" and lex.text == "END"):
            where = f"the {keyword} block opened at line {opener.line}, column {opener.col}"
            raise self.error(lex, f"expected END to close {where}, found {_describe(lex)}", "END")


def parse(text: str, source: str = "<text>") -> Program:
    """Strictly parses program text (printed form with braces, or token form with END).

    ``;`` may separate statements and ``#`` starts a comment. Raises:
        ParseError: with the line, column, offending text and what was expected; the message reads
            ``SOURCE:LINE:COL: ...``. Parameters outside their bounds are errors, never clipped.
    """
    return _TextParser(text, source).program()


# --- strict token-sequence parser --------------------------------------------------------------


_BY_ID: tuple[Tok, ...] = tuple(Tok)  # Tok(i) costs ~1 us; decoding parses millions of tokens


def parse_tokens(ids: np.ndarray | list[int], params: np.ndarray | list[float]) -> Program:
    """Strictly parses a token sequence (the grammar of ``Program.to_tokens``); stops at EOS.

    PAD before EOS is an error; PAD after EOS is ignored. Raises ParseError (line 1, the column
    is the 1-based token index).
    """
    if len(ids) != len(params):
        raise ValueError(f"ids and params differ in length: {len(ids)} != {len(params)}")
    if isinstance(ids, np.ndarray):
        ids = ids.tolist()
    if isinstance(params, np.ndarray):
        params = params.tolist()
    toks: list[Tok | None] = []
    for i, t in enumerate(ids):
        t = int(t)
        if not 0 <= t < len(_BY_ID):
            raise ParseError(f"unknown token id {t}", 1, i + 1, str(t), "a token id", "<tokens>")
        if t == Tok.EOS:
            break
        if t == Tok.PAD:
            raise ParseError("PAD before EOS", 1, i + 1, "PAD", "a token", "<tokens>")
        toks.append(_BY_ID[t])
    toks.append(None)  # sentinel: peek needs no bounds check
    return _TokenParser(toks, [float(p) for p in params[: len(toks) - 1]]).program()


class _TokenParser:
    def __init__(self, toks: list[Tok | None], params: list[float]):
        self.toks = toks
        self.params = params
        self.i = 0
        self.depth = 0

    def error(self, message: str, expected: str) -> ParseError:
        tok = self.toks[self.i]
        text = tok.name if tok is not None else "end of sequence"
        return ParseError(message, 1, self.i + 1, text, expected, "<tokens>")

    def peek(self) -> Tok | None:
        return self.toks[self.i]

    def take(self) -> tuple[Tok, float]:
        i = self.i
        self.i = i + 1
        return self.toks[i], self.params[i]

    def param(self, tok: Tok, value: float) -> float:
        rng = PARAM_RANGES[tok]
        # Token parameters are float32: a bound itself may come back a hair outside.
        if not (math.isfinite(value) and rng.lo - 1e-6 <= value <= rng.hi + 1e-6):
            self.i -= 1
            raise self.error(
                f"{tok.name} parameter {value} is outside [{rng.lo:g}, {rng.hi:g}]",
                "a parameter in bounds",
            )
        return min(max(value, rng.lo), rng.hi)

    def program(self) -> Program:
        body = self.block(())
        if self.peek() is not None:
            raise self.error(f"unexpected {self.peek().name} at the top level", "a statement")
        return Program(body)

    def block(self, terminators: tuple[Tok, ...]) -> tuple[Stmt, ...]:
        body: list[Stmt] = []
        if terminators:
            self.depth += 1
            if self.depth > MAX_NESTING:
                raise self.error(f"blocks nested more than {MAX_NESTING} deep", "a statement")
        toks = self.toks
        params = self.params
        while (tok := toks[self.i]) is not None and tok not in terminators:
            p = params[self.i]
            self.i += 1
            if tok in ACTIONS:
                rng = PARAM_RANGES[tok]
                if not rng.lo <= p <= rng.hi:  # also False for NaN: param() tells what is wrong
                    p = self.param(tok, p)
                body.append(Action(tok, p))
            elif tok is Tok.WHILE:
                cond = self.cond()
                self.expect(Tok.DO)
                stmts = self.block((Tok.END,))
                self.expect(Tok.END)
                body.append(While(cond, stmts))
            elif tok is Tok.IF:
                cond = self.cond()
                then = self.block((Tok.END, Tok.ELSE))
                orelse = None
                if toks[self.i] is Tok.ELSE:
                    self.i += 1
                    orelse = self.block((Tok.END,))
                self.expect(Tok.END)
                body.append(If(cond, then, orelse))
            else:
                self.i -= 1
                raise self.error(f"expected a statement, found {tok.name}", "a statement")
        if terminators:
            self.depth -= 1
        return tuple(body)

    def cond(self) -> Cond:
        nots = 0
        while self.toks[self.i] is Tok.NOT:
            self.i += 1
            nots += 1
        if self.toks[self.i] not in CONDITIONS:
            raise self.error("expected a condition", "a condition")
        tok, p = self.take()
        return Cond(tok, self.param(tok, p), nots)

    def expect(self, tok: Tok) -> None:
        if self.toks[self.i] is not tok:
            raise self.error(f"expected {tok.name}", tok.name)
        self.i += 1


# --- lenient token-sequence parser -------------------------------------------------------------


class LenientResult(NamedTuple):
    program: Program
    dropped: int  # tokens skipped because they stood where the grammar allows none of their kind
    closed: int  # blocks left open at the end and closed by the parser


@dataclass
class _Frame:
    keyword: Tok  # WHILE, IF or ELSE (the else branch of an IF)
    cond: Cond | None
    body: list[Stmt]
    then: list[Stmt] | None = None  # for an IF in its ELSE branch: the finished then-branch


def parse_lenient(ids: np.ndarray | list[int], params: np.ndarray | list[float]) -> LenientResult:
    """Parses a decoded token sequence; never raises.

    Tokens in invalid positions (a NOT with no condition, a stray END, ELSE or DO, a condition
    outside a header) are skipped; blocks still open at the end (or at EOS) are closed; NOT chains
    collapse; parameters are clipped into their bounds (NaN becomes the range's midpoint); a
    WHILE/IF whose header never got a condition is dropped with its tokens.
    """
    stack: list[_Frame] = [_Frame(Tok.PAD, None, [])]  # bottom frame = the top-level program
    dropped = 0
    header: _Frame | None = None  # a WHILE/IF waiting for its condition
    nots = 0  # NOTs read in the current header
    awaiting_do = False
    n = min(len(ids), len(params))
    for i in range(n):
        t = int(ids[i])
        if t == Tok.EOS:
            break
        if t not in Tok._value2member_map_ or t == Tok.PAD:
            dropped += 1
            continue
        tok = Tok(t)
        p = _clip(tok, float(params[i]))
        if header is not None:  # inside WHILE/IF before the condition
            if tok == Tok.NOT:
                nots += 1
                continue
            if tok in CONDITIONS:
                header.cond = Cond(tok, p, nots % 2)
                stack.append(header)
                awaiting_do = header.keyword == Tok.WHILE
                header, nots = None, 0
                continue
            # No condition follows: the WHILE/IF and its NOTs stood where they could not; the
            # token that came instead is read as if they had not been there.
            dropped += 1 + nots
            header, nots = None, 0
        if awaiting_do:
            awaiting_do = False
            if tok == Tok.DO:
                continue
        top = stack[-1]
        if tok in ACTIONS:
            top.body.append(Action(tok, p))
        elif tok in (Tok.WHILE, Tok.IF):
            header = _Frame(tok, None, [])
        elif tok == Tok.END and len(stack) > 1:
            _close(stack)
        elif tok == Tok.ELSE and top.keyword == Tok.IF:
            stack[-1] = _Frame(Tok.ELSE, top.cond, [], then=top.body)
        else:  # NOT/condition/DO at statement position, stray END or ELSE
            dropped += 1
    if header is not None:  # the sequence ended inside a header: drop WHILE/IF and its NOTs
        dropped += 1 + nots
    closed = len(stack) - 1
    while len(stack) > 1:
        _close(stack)
    return LenientResult(Program(tuple(stack[0].body)), dropped, closed)


def _close(stack: list[_Frame]) -> None:
    f = stack.pop()
    if f.keyword == Tok.WHILE:
        stmt: Stmt = While(f.cond, tuple(f.body))
    elif f.keyword == Tok.IF:
        stmt = If(f.cond, tuple(f.body), None)
    else:
        stmt = If(f.cond, tuple(f.then), tuple(f.body))
    stack[-1].body.append(stmt)


def _clip(tok: Tok, value: float) -> float:
    rng = PARAM_RANGES.get(tok)
    if rng is None:
        return 0.0
    if math.isnan(value):
        return (rng.lo + rng.hi) / 2
    return min(max(value, rng.lo), rng.hi)
