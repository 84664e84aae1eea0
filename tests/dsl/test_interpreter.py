"""Interpreter semantics on a kinematic fake world: modes, WHILE cap, NOTs, budgets, traces."""

from __future__ import annotations

import math

import pytest

from leaps_mj.dsl.interpreter import EndReason, InterpreterConfig, run_program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.tokens import Tok
from tests.dsl.strategies import FakeWorld


def test_once_mode_runs_the_program_once_and_reports_program_end():
    w = FakeWorld()
    r = run_program(parse("MOVE 0.1; TURN 0.5; MOVE 0.1"), w)
    assert r.end == EndReason.PROGRAM_END and r.steps == 3 and r.passes == 1
    assert (r.steps_outside, r.steps_in_control) == (3, 0)
    assert w.x == pytest.approx(0.2 + 0.1 + 0.1 * math.cos(0.5))
    assert r.trace is None


def test_cyclic_mode_repeats_until_the_world_ends_the_episode():
    w = FakeWorld(limit=7)
    r = run_program(parse("MOVE 0.05; TURN 0.1"), w, InterpreterConfig(mode="cyclic"))
    assert r.end == EndReason.WORLD_DONE and r.steps == 7 and r.passes == 4


def test_cyclic_pass_without_a_primitive_ends_the_run():
    # Far from the goal, NEAR_GOAL never holds: a pass executes nothing.
    r = run_program(
        parse("IF NEAR_GOAL 0.1 { MOVE 0.1 }"), FakeWorld(), InterpreterConfig(mode="cyclic")
    )
    assert r.end == EndReason.NO_PROGRESS and r.steps == 0 and r.passes == 1


def test_while_runs_at_most_ten_iterations_each_time_it_is_entered():
    w = FakeWorld(stop_at_goal=False)
    r = run_program(parse("WHILE NOT NEAR_GOAL 0.1 DO { TURN 0.1 }; MOVE 0.05"), w)
    assert r.steps == 11 and r.steps_in_control == 10 and r.steps_outside == 1
    assert r.condition_evals == 10  # the cap stops the loop without an 11th test
    r = run_program(
        parse("WHILE NOT NEAR_GOAL 0.1 DO { TURN 0.1 }"),
        FakeWorld(),
        InterpreterConfig(while_cap=3),
    )
    assert r.steps == 3


def test_while_loop_is_re_entered_with_a_fresh_cap():
    src = "WHILE NOT NEAR_GOAL 0.1 DO { TURN 0.1 }; WHILE NOT NEAR_GOAL 0.1 DO { TURN 0.1 }"
    r = run_program(parse(src), FakeWorld(stop_at_goal=False))
    assert r.steps == 20


def test_not_chains_collapse():
    # The agent starts far from the goal: NEAR_GOAL is false, NOT NEAR_GOAL true, NOT NOT false.
    def steps(cond: str) -> int:
        return run_program(parse(f"IF {cond} {{ MOVE 0.1 }}"), FakeWorld()).steps

    assert steps("NEAR_GOAL 0.2") == 0
    assert steps("NOT NEAR_GOAL 0.2") == 1
    assert steps("NOT NOT NEAR_GOAL 0.2") == 0
    assert steps("NOT NOT NOT NEAR_GOAL 0.2") == 1


def test_step_budget_is_a_config_field():
    r = run_program(
        parse("MOVE 0.05; MOVE 0.05; MOVE 0.05"), FakeWorld(), InterpreterConfig(max_steps=2)
    )
    assert r.end == EndReason.STEP_BUDGET and r.steps == 2


def test_nested_loops_without_primitives_are_bounded_by_the_eval_budget():
    src = "WHILE NOT NEAR_GOAL 0.1 DO { " * 6 + "}" * 6
    r = run_program(parse(src), FakeWorld(), InterpreterConfig(max_evals=500, mode="cyclic"))
    assert r.end == EndReason.EVAL_BUDGET and r.condition_evals == 500


def test_world_end_stops_the_program_at_once():
    w = FakeWorld(x=0.75, y=0.75, theta=math.pi / 4)
    r = run_program(parse("MOVE 0.15; MOVE 0.2; TURN 1"), w)
    assert r.end == EndReason.WORLD_DONE and r.steps == 1


def test_tokens_used_counts_statements_reached():
    # MOVE (1) + IF NEAR_GOAL (2) + ELSE + END (2) + TURN (1); the then-branch MOVE is not reached.
    r = run_program(parse("MOVE 0.1; IF NEAR_GOAL 0.1 { MOVE 0.2 } ELSE { TURN 0.3 }"), FakeWorld())
    assert r.tokens_used == 6


def test_explanation_records_name_statement_line_and_conditions():
    src = (
        "MOVE 0.1\nWHILE NOT NEAR_GOAL 0.22 DO {\n  IF FACING_GOAL 0.3 {\n    MOVE 0.2\n"
        "  } ELSE {\n    TURN 0.5\n  }\n}\n"
    )
    w = FakeWorld(x=0.1, y=0.1, theta=-1.0, goal=(0.9, 0.9))
    r = run_program(parse(src), w, InterpreterConfig(explain=True))
    assert r.trace is not None and len(r.trace) == r.steps
    first, second = r.trace[0], r.trace[1]
    assert first.because == () and first.action.line == 1 and first.step == 0
    assert second.action.kind == Tok.TURN and second.action.line == 6
    loop, branch = second.because
    assert (loop.keyword, loop.line, loop.outcome) == ("WHILE", 2, True)
    assert loop.value == pytest.approx(
        math.hypot(0.8 - 0.1 * math.cos(-1), 0.8 - 0.1 * math.sin(-1))
    )
    assert (branch.keyword, branch.line, branch.outcome) == ("IF", 3, False)
    text = second.explain()
    assert text.startswith("TURN 0.500  because NOT NEAR_GOAL 0.220: distance ")
    assert ">= 0.220" in text and "FACING_GOAL 0.300: angle" in text and "(false)" in text
    # Same run without explanation: same steps, no trace.
    plain = run_program(parse(src), FakeWorld(x=0.1, y=0.1, theta=-1.0, goal=(0.9, 0.9)))
    assert plain.trace is None and plain.steps == r.steps and plain.end == r.end


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="mode must be one of"):
        InterpreterConfig(mode="forever")
    with pytest.raises(ValueError, match="while_cap must be >= 1"):
        InterpreterConfig(while_cap=0)
