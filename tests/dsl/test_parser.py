"""Strict and lenient parsers, printer round trips and error positions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leaps_mj.dsl.ast import Action, Cond, If, Program, While
from leaps_mj.dsl.parser import ParseError, parse, parse_lenient, parse_tokens
from leaps_mj.dsl.printer import to_line, to_text
from leaps_mj.dsl.tokens import VOCAB_SIZE, Tok
from tests.dsl.strategies import programs

SPEC_EXAMPLE = """\
MOVE 0.219
WHILE NOT NEAR_GOAL 0.220 DO {
  TURN -0.025
  MOVE 0.218
}
IF NEAR_OBSTACLE 0.150 {
  TURN 0.500
} ELSE {
  MOVE 0.200
}"""


def test_spec_example_parses_to_the_expected_tree_and_prints_back():
    p = parse(SPEC_EXAMPLE)
    assert p == Program(
        (
            Action(Tok.MOVE, 0.219),
            While(
                Cond(Tok.NEAR_GOAL, 0.22, nots=1),
                (Action(Tok.TURN, -0.025), Action(Tok.MOVE, 0.218)),
            ),
            If(
                Cond(Tok.NEAR_OBSTACLE, 0.15),
                (Action(Tok.TURN, 0.5),),
                (Action(Tok.MOVE, 0.2),),
            ),
        )
    )
    assert to_text(p) == SPEC_EXAMPLE
    assert [s.line for s in p.body] == [1, 2, 6]
    assert p.body[1].body[0].line == 3


def test_token_form_and_one_line_form_mean_the_same_program():
    token_form = (
        "MOVE 0.219 WHILE NOT NEAR_GOAL 0.22 DO TURN -0.025 MOVE 0.218 END "
        "IF NEAR_OBSTACLE 0.15 TURN 0.5 ELSE MOVE 0.2 END"
    )
    p = parse(SPEC_EXAMPLE)
    assert parse(token_form) == p
    assert parse(to_line(p)) == p
    assert parse("WHILE NOT NEAR_GOAL 0.22 DO { TURN -0.03; MOVE 0.22 }") == Program(
        (While(Cond(Tok.NEAR_GOAL, 0.22, 1), (Action(Tok.TURN, -0.03), Action(Tok.MOVE, 0.22))),)
    )


def test_comments_and_blank_lines_are_ignored():
    assert parse("# a comment\n\nMOVE 0.1  # go\n") == Program((Action(Tok.MOVE, 0.1),))
    assert parse("") == Program(())


@pytest.mark.parametrize(
    ("text", "line", "col", "expected", "fragment"),
    [
        ("MOVE", 1, 5, "a number", "expected a number after MOVE, found end of input"),
        ("MOVE 0.5", 1, 6, "a number in [0.05, 0.35]", "outside its bounds [0.05, 0.35]"),
        ("MOVE 0.2\nTURN -1.5", 2, 6, "a number in [-1, 1]", "TURN parameter -1.5"),
        ("WHILE NEAR_GOAL 0.6 DO { }", 1, 17, "a number in [0.1, 0.45]", "NEAR_GOAL parameter"),
        ("WHILE NEAR_GOAL 0.2 { MOVE 0.1 }", 1, 21, "DO", "expected DO after the WHILE"),
        ("WHILE MOVE 0.1 DO { }", 1, 7, "a condition", "expected a condition"),
        ("IF NOT { MOVE 0.1 }", 1, 8, "a condition", "found '{'"),
        ("WHILE NEAR_GOAL 0.2 DO {\n  MOVE 0.1\n", 3, 1, "'}'", "opened at line 1, column 1"),
        ("IF NEAR_GOAL 0.2 MOVE 0.1", 1, 26, "END", "expected END to close the IF block"),
        ("MOVE 0.1 }", 1, 10, "a statement", "unexpected '}' at the top level"),
        ("move 0.1", 1, 1, "a keyword", "did you mean MOVE?"),
        ("JUMP 0.1", 1, 1, "a keyword", "unknown word 'JUMP'"),
        ("MOVE 0.1\n  DO", 2, 3, "a statement", "found 'DO'"),
        ("IF NEAR_GOAL 0.2 { } ELSE MOVE 0.1", 1, 27, "'{'", "expected '{' after ELSE"),
        ("MOVE 0.1 @", 1, 10, "a statement", "unexpected character '@'"),
        ("0.1", 1, 1, "a statement", "found '0.1'"),
    ],
)
def test_malformed_input_names_line_column_and_expectation(text, line, col, expected, fragment):
    with pytest.raises(ParseError) as info:
        parse(text, source="prog.txt")
    err = info.value
    assert (err.line, err.col) == (line, col), str(err)
    assert err.expected == expected
    assert fragment in str(err)
    assert str(err).startswith(f"prog.txt:{line}:{col}: ")


def test_not_chains_are_kept_by_the_strict_parser_and_printed():
    p = parse("IF NOT NOT NEAR_BORDER 0.1 { MOVE 0.1 }")
    assert p.body[0].cond.nots == 2 and not p.body[0].cond.negated
    assert to_text(p) == "IF NOT NOT NEAR_BORDER 0.100 {\n  MOVE 0.100\n}"


def _close(a: Program, b: Program) -> bool:
    """Equal up to float32 parameters."""
    ta, tb = a.to_tokens(), b.to_tokens()
    return np.array_equal(ta.ids, tb.ids) and np.allclose(ta.params, tb.params, atol=1e-6)


@settings(max_examples=300, deadline=None)
@given(programs)
def test_random_programs_survive_print_and_parse(p):
    text = to_text(p)
    assert parse(text) == p
    assert to_text(parse(text)) == text  # printing is a fixed point
    assert parse(to_line(p)) == p
    tokens = p.to_tokens()
    assert _close(parse_tokens(tokens.ids, tokens.params), p)
    lenient = parse_lenient(tokens.ids, tokens.params)
    assert lenient.dropped == 0 and lenient.closed == 0
    assert to_text(lenient.program) == to_text(_fold_nots(p))


def _fold_nots(p: Program) -> Program:
    from leaps_mj.dsl.simplify import FOLD_NOT, simplify

    # The lenient parser collapses NOT chains and nothing else: compare with only that rewrite.
    folded = parse(to_text(p).replace("NOT NOT ", ""))
    assert set(simplify(folded).applied) <= set(simplify(p).applied) | {FOLD_NOT}
    return folded


def test_token_sequences_stop_at_eos_and_reject_pad_before_it():
    ids = [Tok.MOVE, Tok.EOS, Tok.PAD, Tok.PAD]
    assert parse_tokens(ids, [0.1, 0, 0, 0]) == Program((Action(Tok.MOVE, np.float32(0.1)),))
    with pytest.raises(ParseError, match="PAD before EOS"):
        parse_tokens([Tok.PAD, Tok.MOVE], [0, 0.1])
    with pytest.raises(ParseError) as info:
        parse_tokens([Tok.WHILE, Tok.NEAR_GOAL, Tok.MOVE], [0, 0.2, 0.1])
    assert info.value.col == 3 and info.value.expected == "DO"


def test_lenient_parser_skips_invalid_tokens_and_closes_blocks():
    # NOT with no condition, a stray END, a DO at statement level, then an unclosed WHILE.
    ids = [
        Tok.NOT,
        Tok.MOVE,
        Tok.END,
        Tok.DO,
        Tok.WHILE,
        Tok.NOT,
        Tok.NOT,
        Tok.NEAR_GOAL,
        Tok.DO,
        Tok.TURN,
    ]
    params = [0, 0.2, 0, 0, 0, 0, 0, 0.3, 0, 0.4]
    r = parse_lenient(ids, params)
    assert r.dropped == 3 and r.closed == 1
    assert to_text(r.program) == "MOVE 0.200\nWHILE NEAR_GOAL 0.300 DO {\n  TURN 0.400\n}"


def test_lenient_parser_drops_a_header_without_condition_and_clips_parameters():
    r = parse_lenient([Tok.IF, Tok.NOT, Tok.MOVE, Tok.TURN], [0, 0, 9.0, float("nan")])
    assert r.dropped == 2 and r.closed == 0
    assert to_text(r.program) == "MOVE 0.350\nTURN 0.000"
    r = parse_lenient(
        [Tok.IF, Tok.NEAR_BORDER, Tok.MOVE, Tok.ELSE, Tok.ELSE, Tok.TURN, Tok.EOS, Tok.MOVE],
        [0, 0.1, 0.1, 0, 0, 0.5, 0, 0.1],
    )
    assert r.dropped == 1 and r.closed == 1
    assert to_line(r.program) == "IF NEAR_BORDER 0.100 { MOVE 0.100 } ELSE { TURN 0.500 }"


@settings(max_examples=500, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(-2, VOCAB_SIZE + 1), st.floats(allow_nan=True, allow_infinity=True)),
        max_size=80,
    )
)
def test_lenient_parser_never_fails_on_token_soup(soup):
    ids = [t for t, _ in soup]
    params = [p for _, p in soup]
    r = parse_lenient(ids, params)
    # Whatever comes out is a valid program: the strict parser reads its printed form back to
    # the same text.
    text = to_text(r.program)
    assert to_text(parse(text)) == text
    assert 0 <= r.dropped <= len(ids)


@given(programs)
@settings(max_examples=200, deadline=None)
def test_length_counts_the_token_form(p):
    assert len(p) == len(p.to_tokens().ids)
