"""Arena variants as data, shortest paths on any boxes, and the generalisation cases."""

from __future__ import annotations

import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.search.evaluate import EvalConfig, evaluate, is_blocked, shortest_path
from leaps_mj.search.paths import goal_box
from leaps_mj.sim.arena import load_arena
from leaps_mj.sim.cases import CASES, TRAIN_STREAM, episodes, training_episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.geometry import Box
from leaps_mj.sim.rollout import rollout
from leaps_mj.sim.starts import MIN_OBSTACLE_CLEARANCE, sample_start
from leaps_mj.sim.variants import BASE, Variant, VariantError, build_arena, from_dict, load_variant

sys.path.insert(0, str(Path(__file__).parents[1] / "search"))
from exact_path import RoundedBox, shortest_path_to_box  # noqa: E402

R = 0.02
TWO = {
    "name": "two blocks",
    "size": [1.2, 1.0],
    "obstacles": [
        {"center": [0.6, 0.5], "size": [0.2, 0.2]},
        {"center": [0.25, 0.75], "size": [0.1, 0.14]},
    ],
    "goals": [[1.2, 1.0], [0.0, 0.0]],
}


def test_a_variant_round_trips_file_model_layout(tmp_path):
    (tmp_path / "two.json").write_text(json.dumps(TWO))
    toml = """name = "two blocks"
size = [1.2, 1.0]
goals = [[1.2, 1.0], [0.0, 0.0]]
[[obstacles]]
center = [0.6, 0.5]
size = [0.2, 0.2]
[[obstacles]]
center = [0.25, 0.75]
size = [0.1, 0.14]
"""
    (tmp_path / "two.toml").write_text(toml)
    v = load_variant(tmp_path / "two.json")
    assert load_variant(tmp_path / "two.toml") == v
    assert from_dict(v.to_dict()) == v
    lay = v.arena().layout
    assert v.layout == lay  # the geometry without a model is the compiled model's
    assert (lay.xmin, lay.xmax, lay.ymin, lay.ymax) == (0.0, 1.2, 0.0, 1.0)
    assert lay.obstacles == (Box(0.6, 0.5, 0.1, 0.1), Box(0.25, 0.75, 0.05, 0.07))
    assert lay.goals == ((1.2, 1.0), (0.0, 0.0))
    assert v.arena().variant == v
    # Fields left out are the packaged arena's, and that variant is the packaged arena.
    assert from_dict({}) == BASE
    assert BASE.arena() is load_arena()


def test_a_resized_arena_has_its_walls_where_the_file_says():
    v = Variant(size=(1.5, 1.0), obstacles=(), name="wide")
    env = ArenaEnv(obs_mode="vector", arena=v.arena())
    # Drive east along y = 0.5 from x = 1.2: the wall at x = 1.5 stops the disc at 1.5 - r.
    t = rollout(parse("MOVE 0.35"), env, start=(1.2, 0.5, 0.0), goal=(0.0, 0.0))
    assert t.final[0] == pytest.approx(1.5 - R, abs=2e-3)
    assert t.arena == v  # the trajectory carries its arena
    assert t.to_json()["arena"]["size"] == [1.5, 1.0]


@pytest.mark.parametrize(
    "doc, message",
    [
        (
            {"obstacles": [TWO["obstacles"][0], {"center": [0.65, 0.55], "size": [0.2, 0.2]}]},
            r"obstacles\[1\] overlaps obstacles\[0\]",
        ),
        ({"goals": [[0.5, 0.5]]}, r"goals\[0\] \[0.5, 0.5\] is inside obstacles\[0\]"),
        (
            {"size": [0.3, 0.3], "obstacles": [{"center": [0.15, 0.15], "size": [0.2, 0.2]}]},
            r"goals\[0\] \[0.0, 0.0\]: no free start left",
        ),
        ({"obstacles": [{"center": [0.95, 0.5], "size": [0.2, 0.2]}]}, r"obstacles\[0\] spans"),
        ({"size": [1, "a"]}, r"size: expected two numbers"),
        ({"goals": "anywhere"}, r"goals 'anywhere'"),
        ({"obstacle": []}, r"unknown field 'obstacle'"),
        ({"obstacles": [{"center": [0.5, 0.5]}]}, r"obstacles\[0\]: a box is"),
        ({"name": "two\nlines"}, r"name must be one line of printable text, got 'two\\nlines'"),
    ],
)
def test_bad_variants_name_the_field(doc, message, tmp_path):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(VariantError, match=message) as err:
        load_variant(path)
    assert str(err.value).startswith(str(path))


def test_a_file_that_is_not_json_names_line_and_column(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"size": [1, 1],\n "goals": [[1, 1]]\n "x": 1}')
    with pytest.raises(VariantError, match=r"bad.json:3:2: not JSON"):
        load_variant(path)
    with pytest.raises(VariantError, match="a .json or .toml file"):
        load_variant(tmp_path / "arena.xml")


def test_a_key_given_twice_is_refused_naming_it(tmp_path):
    """json.loads keeps the last of two equal keys: the first size would be lost without a word."""
    path = tmp_path / "twice.json"
    path.write_text('{"size": [1.0, 1.0], "obstacles": [], "size": [2.0, 2.0]}')
    with pytest.raises(VariantError, match=r"twice.json: the key 'size' is given twice"):
        load_variant(path)
    path.write_text('{"obstacles": [{"center": [0.5, 0.5], "size": [0.2, 0.2], "size": [1, 1]}]}')
    with pytest.raises(VariantError, match=r"the key 'size' is given twice"):
        load_variant(path)


def test_a_file_that_is_not_toml_names_line_and_column(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('size = [1.0, 1.0\nname = "x"\n')
    with pytest.raises(VariantError, match=r"bad.toml:2:1: not TOML \(Unclosed array\)"):
        load_variant(path)
    path.write_text('name = "x"\nsize = [1.0, 1.0\n')
    with pytest.raises(VariantError, match=r"bad.toml:3:1: not TOML \(Unclosed array: the file"):
        load_variant(path)


def test_a_file_whose_name_is_not_printable_gets_a_printable_default_name(tmp_path):
    path = tmp_path / "two\nlines.json"
    path.write_text("{}")
    assert load_variant(path).name == "two?lines"


# --- shortest paths --------------------------------------------------------------------------


def test_shortest_paths_match_the_exact_one_obstacle_result():
    lay = load_arena().layout
    b = lay.obstacles[0]
    exact = RoundedBox((b.cx - b.hx, b.cy - b.hy), (b.cx + b.hx, b.cy + b.hy), R)
    rng = np.random.default_rng(3)
    blocked = 0
    for k in range(300):
        goal = lay.goals[k % 4]
        start = sample_start(rng, goal, lay)
        box = goal_box(goal, lay)
        want = shortest_path_to_box(start[:2], box[:2], box[2:], exact)
        got = shortest_path(start, goal, lay)
        # The polygon holds the true grown corner: never shorter, at most ~1e-4 per corner.
        assert want - 1e-9 <= got <= want + 3e-4
        blocked += is_blocked(start, goal, lay)
    assert 40 < blocked < 150  # both kinds were exercised


@pytest.mark.parametrize("case", ["goals", "moved", "extra", "passage"])
def test_blocked_is_a_shortest_path_longer_than_the_straight_line(case):
    """is_blocked asks the free space whether the straight segment is clear, without the
    shortest path: the same answer as comparing the two lengths, on both kinds of start."""
    from leaps_mj.search.evaluate import straight_distance

    kinds = []
    for e in episodes(case, 60, seed=11):
        lay = e.arena.layout
        longer = (
            shortest_path(e.start, e.goal, lay) > straight_distance(e.start, e.goal, lay) + 1e-9
        )
        assert is_blocked(e.start, e.goal, lay) == longer
        kinds.append(longer)
    assert any(kinds) and not all(kinds)


def test_a_path_round_a_bar_from_the_wall_matches_the_hand_computation():
    # A bar [0, 0.7] x [0.45, 0.55] grows out of the left wall: from (0.3, 0.3) to the goal
    # region [0.2, 0.4] x [0.65, 0.85] the path must go round its right end: tangent to the
    # grown corner (0.7, 0.45), arc, up the right face (0.1), arc, tangent to (0.4, 0.65).
    v = Variant(obstacles=(Box(0.35, 0.5, 0.35, 0.05),), goals=((0.3, 0.75),))
    p, c1, c2, q = (0.3, 0.3), (0.7, 0.45), (0.7, 0.55), (0.4, 0.65)
    d1, d2 = math.dist(p, c1), math.dist(q, c2)
    a1 = math.atan2(p[1] - c1[1], p[0] - c1[0]) + math.acos(R / d1)  # tangent point on c1
    a2 = math.atan2(q[1] - c2[1], q[0] - c2[0]) - math.acos(R / d2)  # tangent point on c2
    expected = math.sqrt(d1**2 - R**2) + (0 - a1) * R + 0.1 + a2 * R + math.sqrt(d2**2 - R**2)
    got = shortest_path((*p, 0.0), (0.3, 0.75), v.layout)
    assert got == pytest.approx(expected, abs=3e-4)
    # Going left instead would be shorter if the wall were not there.
    assert got > math.dist(p, (0.0, 0.5)) + math.dist((0.0, 0.5), (0.2, 0.65))


def test_a_gap_lets_the_disc_through_only_when_it_is_wider_than_the_disc():
    def arena(gap: float) -> Variant:
        half = (1.0 - gap) / 4
        return Variant(
            obstacles=(Box(half, 0.5, half, 0.03), Box(1 - half, 0.5, half, 0.03)),
            goals=((0.5, 1.0),),
        )

    start, goal = (0.5, 0.2, 0.0), (0.5, 1.0)
    straight = 0.9 - 0.2 - 0.0  # up to the region's bottom edge y = 0.9
    assert shortest_path(start, goal, arena(0.06).layout) == pytest.approx(straight, abs=1e-9)
    assert shortest_path(start, goal, arena(0.03).layout) == math.inf  # walled off wall to wall
    # The same 0.03 gap with an opening at the right end (x > 0.785): round that end, about
    # 0.41 to its corner, 0.06 along it and 0.42 to the region.
    closed = Variant(
        obstacles=(Box(0.3, 0.5, 0.285, 0.03), Box(0.7, 0.5, 0.085, 0.03)), goals=((0.5, 1.0),)
    )
    assert shortest_path(start, goal, closed.layout) == pytest.approx(0.89, abs=0.01)


# --- the cases -------------------------------------------------------------------------------


def _gap(a: Box, b: Box) -> float:
    dx, dy = abs(a.cx - b.cx) - a.hx - b.hx, abs(a.cy - b.cy) - a.hy - b.hy
    return math.hypot(max(dx, 0.0), max(dy, 0.0))


@pytest.mark.parametrize("case", list(CASES))
def test_cases_draw_valid_reproducible_episodes(case):
    eps = episodes(case, 12, seed=5)
    assert episodes(case, 12, seed=5) == eps
    for e in eps:
        lay = e.arena.layout
        assert lay.obstacle_distance(*e.start[:2]) >= MIN_OBSTACLE_CLEARANCE - 1e-12
        assert not lay.in_goal(e.start[0], e.start[1], e.goal)
        assert lay.obstacle_distance(*e.goal) > 0
        assert math.isfinite(shortest_path(e.start, e.goal, lay))
    if case in ("moved", "extra", "passage"):
        assert len({e.arena for e in eps}) == 12  # a layout per episode
    if case == "passage":
        from shapely.geometry import LineString, box

        from leaps_mj.sim.cases import PASSAGE_GAP

        for e in eps:
            assert len(e.arena.obstacles) == 2
            # the straight line to the goal passes the gap with PASSAGE_GAP / 2 to either
            # side, however obliquely it meets the wall
            line = LineString([e.start[:2], e.goal])
            gaps = [
                line.distance(box(b.cx - b.hx, b.cy - b.hy, b.cx + b.hx, b.cy + b.hy))
                for b in e.arena.obstacles
            ]
            assert gaps == pytest.approx([PASSAGE_GAP / 2] * 2, abs=1e-9)
    if case == "big":
        assert eps[0].arena.size == (1.5, 1.0)
    if case in ("extra", "clutter"):
        fewest, most = (1, 3) if case == "extra" else (4, 6)
        assert len({e.arena for e in eps}) == 12
        for e in eps:
            block, *boxes = e.arena.obstacles
            assert block == BASE.obstacles[0]
            assert fewest <= len(boxes) <= most
            for b in boxes:
                assert 0.05 <= 2 * b.hx <= 0.15 and 0.05 <= 2 * b.hy <= 0.15
            for a, b in itertools.combinations(e.arena.obstacles, 2):
                assert _gap(a, b) >= 0.06 - 1e-12  # wide enough for the disc between any two
            for b, (gx, gy) in itertools.product(boxes, BASE.corners):
                assert _gap(b, Box(gx, gy, 0.1, 0.1)) >= 0.05 - 1e-12  # clear of the goal regions


def test_training_episodes_never_meet_a_test_layout():
    train = training_episodes("layouts", 40, seed=0)
    assert {e.arena.name or "goals" for e in train} >= {"moved", "extra", "big", "passage"}
    test = [e for c in CASES for e in episodes(c, 40, seed=0)]
    moving = {e.arena for e in test if e.arena.name in ("moved", "extra", "passage")}
    assert not moving & {e.arena for e in train}
    assert not {e.start for e in test} & {e.start for e in train}
    assert (
        episodes("moved", 3, 0, TRAIN_STREAM) == [e for e in train if e.arena.name == "moved"][:3]
    )


def test_one_case_alone_trains_on_its_own_draws():
    alone = training_episodes("extra", 6, seed=0)
    assert all(e.arena.name == "extra" for e in alone)
    # the same draws as it gets taking turns with the other cases, none of them a test episode
    turns = [e for e in training_episodes("layouts", 36, seed=0) if e.arena.name == "extra"]
    assert alone == turns == episodes("extra", 6, 0, TRAIN_STREAM)
    assert not {e.arena for e in alone} & {e.arena for e in episodes("extra", 40, seed=0)}
    with pytest.raises(ValueError, match="train_on must be one of"):
        training_episodes("corners", 2, seed=0)


def test_eval_in_a_variant_with_free_goals():
    v = from_dict({"goals": "free"})
    report = evaluate(parse("TURN 0.3; MOVE 0.2"), EvalConfig(per_corner=3, arena=v))
    doc = report.to_json()
    assert doc["overall"]["episodes"] == 12 and doc["corners"] == []
    assert doc["config"]["arena"]["goals"] == "free"
    assert len({e.goal for e in report.episodes}) == 12


@pytest.mark.parametrize(
    "doc, message",
    [
        (  # the goal point is free, its whole region is within the agent's radius of the box
            {"obstacles": [{"center": [0.1, 0.1], "size": [0.195, 0.195]}], "goals": [[0, 0]]},
            r"goals\[0\] \[0.0, 0.0\]: obstacles cover its whole goal region",
        ),
        (  # two touching boxes close the (0, 0) corner off from the rest of the floor
            {
                "obstacles": [
                    {"center": [0.15, 0.35], "size": [0.3, 0.04]},
                    {"center": [0.35, 0.185], "size": [0.04, 0.37]},
                ]
            },
            r"goals\[0\] \[0.0, 0.0\]: obstacles wall it off from the starts around",
        ),
        (  # no point keeps 0.15 from both the walls and a 0.7 block
            {"obstacles": [{"center": [0.5, 0.5], "size": [0.7, 0.7]}], "goals": "free"},
            r"goals 'free': too little of the floor keeps 0.15",
        ),
        ({"size": [10**400, 1]}, r"size: expected finite numbers"),
        ({"goals": [[1, 1], [1, 1]]}, r"goals\[1\] \[1.0, 1.0\] repeats goals\[0\]"),
    ],
)
def test_variants_that_no_episode_could_use_are_refused(doc, message):
    with pytest.raises(VariantError, match=message):
        from_dict(doc)


def test_files_no_parser_should_choke_on_are_named(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(VariantError, match="deep.json: nested too deeply"):
        load_variant(deep)
    digits = tmp_path / "digits.json"
    digits.write_text('{"size": [' + "1" * 5000 + ", 1]}")
    with pytest.raises(VariantError, match="digits.json: not a valid file"):
        load_variant(digits)


def test_an_empty_floor_still_gets_training_starts():
    from leaps_mj.search.fitness import FitnessConfig
    from leaps_mj.search.training import training_starts

    lay = from_dict({"obstacles": []}).layout
    pairs = training_starts(lay, lay.goals[:1], FitnessConfig(per_corner=8))
    assert len(pairs) == 8 and not any(is_blocked(s, g, lay) for g, s in pairs)


def test_an_arena_records_the_variant_it_was_built_from_name_included():
    a = Variant(obstacles=(), name="first").arena()
    b = Variant(obstacles=(), name="second").arena()
    assert (a.variant.name, b.variant.name) == ("first", "second")
    assert Variant(name="my copy of the base").arena().variant.name == "my copy of the base"
    built = build_arena(extra_obstacles=[Box(0.2, 0.8, 0.05, 0.05)])
    t = rollout(parse("MOVE 0.1"), ArenaEnv(obs_mode="vector", arena=built), seed=0)
    assert t.arena is not None and t.arena.obstacles[1] == Box(0.2, 0.8, 0.05, 0.05)


@pytest.mark.parametrize("step", [0.07, 0.13])
def test_every_size_the_format_allows_reads_back_as_given(step):
    """Wall faces read back from MuJoCo up to a rounding (a 2.0-wide floor as
    1.9999999999999998): the compiled layout is the variant's, and every corner goal lies on
    the floor, for sizes across [0.3, 5] in steps that are not binary fractions."""
    from leaps_mj.sim.starts import check_goal

    sizes = [round(0.3 + k * step, 2) for k in range(int(4.7 / step) + 1)] + [1.96, 1.98, 2.0]
    for w in sizes:
        v = Variant(size=(w, round(5.3 - w, 2)), obstacles=())
        lay = v.arena().layout
        assert (lay.xmax, lay.ymax) == v.size
        assert lay == v.layout
        for g in lay.goals:
            assert check_goal(g, lay) == g
