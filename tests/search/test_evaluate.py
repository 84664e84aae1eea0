"""The evaluation yardstick: shortest paths, return bounds, common random numbers."""

from __future__ import annotations

import math

import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.search.evaluate import (
    EvalConfig,
    corner_starts,
    evaluate,
    return_bound,
    shortest_path,
    summarize,
)
from leaps_mj.sim.arena import load_arena

LAYOUT = load_arena().layout
R = 0.02  # agent radius


def test_straight_path_when_nothing_is_in_the_way():
    # From (0.3, 0.05) the nearest point of the (0, 0) goal region [r, 0.1]^2 is (0.1, 0.05).
    assert shortest_path((0.3, 0.05, 0.0), (0.0, 0.0), LAYOUT) == pytest.approx(0.2, abs=1e-9)
    assert shortest_path((0.3, 0.3, 1.0), (0.0, 0.0), LAYOUT) == pytest.approx(
        math.hypot(0.2, 0.2), abs=1e-9
    )


def test_path_around_the_obstacle_matches_the_hand_computation():
    # Start above the obstacle, goal region right below it: [0.4, 0.6] x [0.02, 0.2] for goal
    # (0.5, 0.1). The taut path: tangent to the grown top-left corner (centre (0.4, 0.6), radius
    # r), arc to the left face, down the face (0.2), arc, tangent to the region's corner (0.4, 0.2).
    start = (0.5, 0.8, 0.0)
    d1 = math.hypot(0.1, 0.2)
    tangent1 = math.sqrt(d1**2 - R**2)
    arc1 = (math.pi - (math.atan2(0.2, 0.1) + math.acos(R / d1))) * R
    tangent2 = math.sqrt(0.2**2 - R**2)
    arc2 = (1.5 * math.pi - math.acos(R / 0.2) - math.pi) * R
    expected = tangent1 + arc1 + 0.2 + arc2 + tangent2
    assert shortest_path(start, (0.5, 0.1), LAYOUT) == pytest.approx(
        expected, abs=2e-4
    )  # polygonal corners (paths.QUAD_SEGS)


@pytest.mark.parametrize("start", [(0.75, 0.75), (0.8, 0.68), (0.62, 0.9)])
def test_detours_follow_the_arenas_symmetries_and_exceed_the_straight_line(start):
    """The arena is symmetric under the mirror y = x and the half turn about its centre: the
    shortest path must be too (off the diagonal the two ways round differ, so a mix-up shows)."""
    x, y = start
    a = shortest_path((x, y, 0.0), (0.0, 0.0), LAYOUT)
    mirrored = shortest_path((y, x, 0.0), (0.0, 0.0), LAYOUT)
    turned = shortest_path((1.0 - x, 1.0 - y, 0.0), (1.0, 1.0), LAYOUT)
    straight = math.hypot(x - 0.1, y - 0.1)  # to the corner (0.1, 0.1) of the goal region
    assert a == pytest.approx(mirrored, abs=1e-9) and a == pytest.approx(turned, abs=1e-9)
    assert a > straight + 1e-3


def test_return_bound():
    assert return_bound((0.7, 0.6, 0.0), (1.0, 1.0)) == pytest.approx(50 + 10 * 0.5)


def test_starts_are_common_to_all_programs_and_fixed_by_the_seed():
    cfg = EvalConfig(per_corner=4, seed=3)
    pairs = corner_starts(LAYOUT, cfg)
    assert pairs == corner_starts(LAYOUT, cfg)
    assert pairs != corner_starts(LAYOUT, EvalConfig(per_corner=4, seed=4))
    a = evaluate(parse("MOVE 0.1"), cfg)
    b = evaluate(parse("TURN 0.3; MOVE 0.3"), cfg)
    assert [e.start for e in a.episodes] == [e.start for e in b.episodes] == [p[1] for p in pairs]
    assert [e.goal for e in a.episodes] == [p[0] for p in pairs]


def test_parallel_and_serial_evaluation_agree():
    prog = parse(
        "WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.4 { MOVE 0.15 } ELSE { TURN 0.4 } }"
    )
    serial = evaluate(prog, EvalConfig(per_corner=6, seed=1, mode="cyclic", workers=1))
    parallel = evaluate(prog, EvalConfig(per_corner=6, seed=1, mode="cyclic", workers=2))
    assert serial.episodes == parallel.episodes


def test_ctrl_c_during_a_parallel_evaluation_ends_its_workers_at_once(capfd):
    """The command answers Ctrl-C (one line, 130); the workers neither print a traceback of
    their own nor finish their share first."""
    import multiprocessing
    import os
    import signal
    import threading
    import time

    prog = parse(
        "WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.4 { MOVE 0.15 } ELSE { TURN 0.4 } }"
    )
    old = signal.signal(signal.SIGINT, signal.default_int_handler)  # as a terminal's job has it
    timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT))
    try:
        timer.start()
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):  # ~40 s of episodes on two workers
            evaluate(prog, EvalConfig(per_corner=20_000, seed=1, mode="cyclic", workers=2))
        assert time.perf_counter() - t0 < 15
    finally:
        timer.cancel()
        signal.signal(signal.SIGINT, old)
    deadline = time.time() + 10
    while multiprocessing.active_children() and time.time() < deadline:
        time.sleep(0.05)
    assert not multiprocessing.active_children()
    assert "Traceback" not in capfd.readouterr().err


def test_summary_fractions():
    report = evaluate(
        parse("WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.4 { MOVE 0.15 } ELSE { TURN 0.4 } }"),
        EvalConfig(per_corner=5, seed=0, mode="cyclic"),
    )
    s = summarize(report.episodes)
    assert s.episodes == 20 and 0 <= s.success_rate <= 1
    assert s.mean_return_fraction == pytest.approx(
        sum(e.episode_return / e.return_bound for e in report.episodes) / 20
    )
    ok = [e for e in report.episodes if e.success]
    assert ok, "the seek program should reach some goals"
    assert all(e.path_length >= e.shortest_path - 1e-6 for e in ok)
    assert all(e.episode_return <= e.return_bound + 1e-6 for e in report.episodes)
