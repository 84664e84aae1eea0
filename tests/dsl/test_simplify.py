"""Simplifier rewrites and their guarantees on the fake world."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from leaps_mj.dsl.interpreter import EndReason, InterpreterConfig, run_program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.dsl.simplify import (
    DROP_EMPTY,
    DROP_EMPTY_ELSE,
    FOLD_NOT,
    INVERT_IF,
    MERGE_MOVE,
    MERGE_TURN,
    simplify,
)
from tests.dsl.strategies import FakeWorld, programs


def test_each_rewrite_is_applied_and_reported():
    src = (
        "WHILE NOT NOT NEAR_GOAL 0.22 DO { TURN 0.1; TURN 0.2; MOVE 0.1; MOVE 0.1 }\n"
        "IF NEAR_BORDER 0.1 {} ELSE { MOVE 0.1 }\n"
        "WHILE FACING_GOAL 0.5 DO {}\n"
        "IF NEAR_GOAL 0.2 { TURN 0.3 } ELSE { }\n"
    )
    r = simplify(parse(src))
    assert to_text(r.program) == (
        "WHILE NEAR_GOAL 0.220 DO {\n  TURN 0.300\n  MOVE 0.200\n}\n"
        "IF NOT NEAR_BORDER 0.100 {\n  MOVE 0.100\n}\n"
        "IF NEAR_GOAL 0.200 {\n  TURN 0.300\n}"
    )
    assert r.applied == {
        FOLD_NOT: 1,
        DROP_EMPTY: 1,
        DROP_EMPTY_ELSE: 1,
        INVERT_IF: 1,
        MERGE_TURN: 1,
        MERGE_MOVE: 1,
    }


def test_merges_respect_the_bounds_and_cascade_after_drops():
    r = simplify(parse("MOVE 0.2; MOVE 0.2; TURN 0.8; TURN 0.5"))
    assert r.applied == {} and to_text(r.program) == to_text(
        parse("MOVE 0.2; MOVE 0.2; TURN 0.8; TURN 0.5")
    )
    r = simplify(parse("MOVE 0.1; IF NEAR_GOAL 0.2 { WHILE NEAR_BORDER 0.1 DO { } }; MOVE 0.1"))
    assert to_text(r.program) == "MOVE 0.200"
    assert r.applied == {DROP_EMPTY: 2, MERGE_MOVE: 1}


def test_simplify_is_idempotent():
    once = simplify(parse("IF NOT NOT NOT FACING_GOAL 0.4 { } ELSE { TURN 0.2; TURN 0.2 }")).program
    assert to_text(once) == "IF FACING_GOAL 0.400 {\n  TURN 0.400\n}"
    assert simplify(once).applied == {}


starts = st.tuples(st.floats(0.05, 0.95), st.floats(0.05, 0.95), st.floats(-math.pi, math.pi))


def _run(program, start, mode):
    w = FakeWorld(*start, stop_at_goal=False, limit=2000)
    r = run_program(program, w, InterpreterConfig(mode=mode, max_steps=2000, max_evals=200_000))
    return w, r


@settings(max_examples=200, deadline=None)
@given(programs, starts)
def test_folds_and_drops_change_no_step_and_merges_keep_poses(p, start):
    result = simplify(p)
    w0, r0 = _run(p, start, "once")
    w1, r1 = _run(result.program, start, "once")
    # Where a budget cuts a run differs once steps are merged or empty loops (which cost condition
    # evaluations) are dropped: the guarantees are for runs that end on their own.
    assume(r0.end == r1.end == EndReason.PROGRAM_END)
    assert r1.steps <= r0.steps
    # Free space: the same final pose, and every pose of the simplified run occurs in the original.
    assert math.isclose(w0.x, w1.x, abs_tol=1e-9) and math.isclose(w0.y, w1.y, abs_tol=1e-9)
    assert math.isclose(math.cos(w0.theta), math.cos(w1.theta), abs_tol=1e-9)
    # (within 1e-9: a merged step's sum differs from the steps' in the last bits, so rounding
    # both to 9 decimals could put them either side of a boundary)
    originals = np.array([(x, y) for x, y, _ in w0.poses])
    for x, y, _ in w1.poses:
        assert np.abs(originals - (x, y)).max(axis=1).min() <= 1e-9, (x, y)
    if not (set(result.applied) & {MERGE_MOVE, MERGE_TURN}):
        assert w0.poses == w1.poses and r0.steps == r1.steps  # folds and drops: the same steps


@settings(max_examples=100, deadline=None)
@given(programs, starts)
def test_folds_and_drops_change_no_step_in_cyclic_mode(p, start):
    result = simplify(p)
    assume(not (set(result.applied) & {MERGE_MOVE, MERGE_TURN}))
    (w0, r0), (w1, r1) = _run(p, start, "cyclic"), _run(result.program, start, "cyclic")
    assume(EndReason.EVAL_BUDGET not in (r0.end, r1.end))
    assert w0.poses == w1.poses and r0.end == r1.end
