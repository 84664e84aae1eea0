"""The generalisation cases: fixed generators of (arena variant, goal, start) episodes.

Each case draws whole episodes from its own random stream, so the same seed gives the same
layouts, goals and starts to every program and policy judged on it (common random numbers).
Test episodes (``generalise``) and training episodes (``search --train-on``) come from streams
tagged apart, so no search ever trains on a test episode (``goals`` and ``big`` have one
layout each: there only goals and starts differ; the other cases draw a layout per episode).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from leaps_mj.sim.geometry import Box
from leaps_mj.sim.starts import MIN_OBSTACLE_CLEARANCE, sample_start
from leaps_mj.sim.variants import BASE, Variant, check, sample_free_goal

TEST_STREAM = 0x7E57
TRAIN_STREAM = 0x7A1C
"""Training draws use (seed, case, TRAIN_STREAM), test draws (seed, case, TEST_STREAM)."""


@dataclass(frozen=True)
class Episode:
    arena: Variant
    goal: tuple[float, float]
    start: tuple[float, float, float]


def _corner(rng: np.random.Generator, v: Variant) -> tuple[float, float]:
    corners = v.goal_points
    return corners[int(rng.integers(len(corners)))]


def _goals(rng: np.random.Generator) -> Episode:
    layout = BASE.layout
    goal = sample_free_goal(rng, layout)
    return Episode(BASE, goal, sample_start(rng, goal, layout))


def _moved(rng: np.random.Generator) -> Episode:
    cx, cy = 0.5 + rng.uniform(-0.15, 0.15, size=2)
    sx, sy = rng.uniform(0.12, 0.28, size=2)
    v = Variant(obstacles=(Box(float(cx), float(cy), sx / 2, sy / 2),), name="moved")
    goal = _corner(rng, v)
    return Episode(v, goal, sample_start(rng, goal, v.layout))


def _extra(rng: np.random.Generator) -> Episode:
    return _with_boxes(rng, 1, 3, "extra")


def _clutter(rng: np.random.Generator) -> Episode:
    return _with_boxes(rng, 4, 6, "clutter")


def _with_boxes(rng: np.random.Generator, fewest: int, most: int, name: str) -> Episode:
    """The base layout plus ``fewest``-``most`` boxes 0.05-0.15 a side, anywhere on the floor,
    walls included, then a corner goal and a start. The number wanted is drawn uniformly; where
    1,000 tries place fewer, the layout keeps what it has if that is ``fewest`` or more."""
    while True:
        boxes = [BASE.obstacles[0]]
        want = int(rng.integers(fewest, most + 1))
        for _ in range(1000):
            if len(boxes) == 1 + want:
                break
            hx, hy = rng.uniform(0.05, 0.15, size=2) / 2
            cx, cy = rng.uniform(hx, 1 - hx), rng.uniform(hy, 1 - hy)
            b = Box(float(cx), float(cy), float(hx), float(hy))
            # Clear of the goal regions (0.1 around each corner, and a disc's width more) and
            # of the other boxes by more than the disc, so every gap left is one it fits through.
            if any(_box_gap(b, Box(gx, gy, 0.1, 0.1)) < 0.05 for gx, gy in BASE.corners):
                continue
            if any(_box_gap(b, o) < 0.06 for o in boxes):
                continue
            try:  # no pocket of free space walled off from a goal
                check(Variant(obstacles=(*boxes, b)))
            except ValueError:
                continue
            boxes.append(b)
        if len(boxes) > fewest:  # else the floor filled up first: a layout afresh
            break
    v = Variant(obstacles=tuple(boxes), name=name)
    goal = _corner(rng, v)
    return Episode(v, goal, sample_start(rng, goal, v.layout))


BIG = Variant(size=(1.5, 1.0), obstacles=(Box(0.75, 0.5, 0.1, 0.1),), name="big")


def _big(rng: np.random.Generator) -> Episode:
    goal = _corner(rng, BIG)
    return Episode(BIG, goal, sample_start(rng, goal, BIG.layout))


PASSAGE_GAP = 0.12
WALL_THICKNESS = 0.06


def _passage(rng: np.random.Generator) -> Episode:
    """Two blocks make a wall across the straight line from the start to the goal, leaving a
    gap where the line crosses it that is PASSAGE_GAP wide across the line: the line passes
    PASSAGE_GAP / 2 from both of the gap's inner corners it runs between, so a disc driving
    down the line has PASSAGE_GAP / 2 - radius to spare on either side at any crossing angle.
    (The wall is axis-aligned, across the line's larger component, so the line meets it at
    45-90 degrees; a gap PASSAGE_GAP wide along the wall left the line 0.0013-0.034 to spare
    there, a thick wall met obliquely being narrower than its opening.)"""
    empty = Variant(obstacles=(), name="passage")
    for _ in range(1000):
        goal = _corner(rng, empty)
        start = sample_start(rng, goal, empty.layout)
        (sx, sy), (gx, gy) = start[:2], goal
        if math.hypot(gx - sx, gy - sy) < 0.55:
            continue
        mx, my = (sx + gx) / 2, (sy + gy) / 2
        vertical = abs(gx - sx) >= abs(gy - sy)  # the line runs across x: a wall along y
        length = float(rng.uniform(0.15, 0.3))
        t = WALL_THICKNESS / 2
        g = passage_half_gap(gx - sx, gy - sy)
        if vertical:
            y_cross = my
            lo, hi = max(0.0, y_cross - g - length), min(1.0, y_cross + g + length)
            boxes = (
                Box(mx, (lo + y_cross - g) / 2, t, (y_cross - g - lo) / 2),
                Box(mx, (y_cross + g + hi) / 2, t, (hi - y_cross - g) / 2),
            )
        else:
            x_cross = mx
            lo, hi = max(0.0, x_cross - g - length), min(1.0, x_cross + g + length)
            boxes = (
                Box((lo + x_cross - g) / 2, my, (x_cross - g - lo) / 2, t),
                Box((x_cross + g + hi) / 2, my, (hi - x_cross - g) / 2, t),
            )
        boxes = tuple(b for b in boxes if min(b.hx, b.hy) > 0.01)
        if len(boxes) < 2 or mx - t < 0 or mx + t > 1 or my - t < 0 or my + t > 1:
            continue
        v = Variant(obstacles=boxes, name="passage")
        layout = v.layout
        if layout.obstacle_distance(sx, sy) < MIN_OBSTACLE_CLEARANCE:
            continue
        if any(_box_gap(b, Box(gx, gy, 0.1, 0.1)) < 0.05 for b in boxes):
            continue
        try:
            check(v)
        except ValueError:
            continue
        return Episode(v, goal, start)
    raise RuntimeError("passage: no layout found in 1000 draws")


def passage_half_gap(dx: float, dy: float) -> float:
    """Half the opening, along the wall, of a passage crossed by a line of direction (dx, dy):
    the inner corners (+-g, +-WALL_THICKNESS / 2), in the wall's frame, lie PASSAGE_GAP / 2
    from the line. With the line at angle a to the wall, a corner's distance from it is
    g sin a - (WALL_THICKNESS / 2) cos a."""
    along, across = (abs(dy), abs(dx)) if abs(dx) >= abs(dy) else (abs(dx), abs(dy))
    n = math.hypot(along, across)
    return (PASSAGE_GAP / 2 + WALL_THICKNESS / 2 * along / n) / (across / n)


def _box_gap(a: Box, b: Box) -> float:
    """Distance between two boxes' surfaces (0 when they touch or overlap)."""
    dx = max(abs(a.cx - b.cx) - a.hx - b.hx, 0.0)
    dy = max(abs(a.cy - b.cy) - a.hy - b.hy, 0.0)
    return math.hypot(dx, dy)


@dataclass(frozen=True)
class Case:
    name: str
    description: str
    draw: Callable[[np.random.Generator], Episode]


CASES: dict[str, Case] = {
    c.name: c
    for c in (
        Case("goals", "goal points uniform over the free space, base layout", _goals),
        Case("moved", "the block moved up to 0.15 and resized to 0.12-0.28 a side", _moved),
        Case("extra", "the base layout plus 1-3 boxes 0.05-0.15 a side", _extra),
        Case("big", "a 1.5 x 1.0 arena, the block in its middle, corner goals", _big),
        Case(
            "passage", "two blocks leave a 0.12 gap across the straight line to the goal", _passage
        ),
        Case("clutter", "the base layout plus 4-6 boxes 0.05-0.15 a side", _clutter),
    )
}
"""The cases in their order: a case's streams are keyed by its place here, so a new one goes
last and the others' episodes stay as they were."""
TRAIN_ON = ("corners", "layouts", *CASES)
"""What ``search --train-on`` draws its training episodes from: the base arena's corners, every
case in turn (``layouts``), or one case alone (``goals``, ``extra``, ...)."""


def episodes(case: str, n: int, seed: int, stream: int = TEST_STREAM) -> list[Episode]:
    """``n`` episodes of one case from its (seed, case, stream) random stream."""
    index = list(CASES).index(case)
    rng = np.random.default_rng([seed, index, stream])
    draw = CASES[case].draw
    return [draw(rng) for _ in range(n)]


def iter_training_episodes(train_on: str, seed: int) -> Iterator[Episode]:
    """Training episodes for ``search --train-on`` (``layouts`` or a case's name), drawn as
    needed from the cases' training streams; with ``layouts`` the cases take turns, so every
    prefix holds each of them. A case's draws are the same alone as taking turns."""
    if train_on not in TRAIN_ON[1:]:
        raise ValueError(f"train_on must be one of {TRAIN_ON[1:]}, got {train_on!r}")
    names = list(CASES) if train_on == "layouts" else [train_on]
    rngs = [np.random.default_rng([seed, list(CASES).index(c), TRAIN_STREAM]) for c in names]
    for k in itertools.count():
        yield CASES[names[k % len(names)]].draw(rngs[k % len(names)])


def training_episodes(train_on: str, n: int, seed: int) -> list[Episode]:
    """The first ``n`` of :func:`iter_training_episodes`."""
    return list(itertools.islice(iter_training_episodes(train_on, seed), n))
