"""The training episodes a search scores its candidates on: drawn from streams apart from the
yardstick's, stratified so that a share of them is blocked."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from typing import NamedTuple

import numpy as np

from leaps_mj.search.evaluate import is_blocked
from leaps_mj.search.fitness import FitnessConfig
from leaps_mj.sim import cases
from leaps_mj.sim.geometry import Layout
from leaps_mj.sim.starts import sample_start
from leaps_mj.sim.variants import Variant, sample_free_goal

TRAIN_STREAM = 0x7A1
"""Training starts come from (seed, corner, TRAIN_STREAM) streams; the ``eval`` yardstick draws
from (seed, corner), so no training start is ever a held-out one. (The tag goes last and is not
zero: numpy's SeedSequence reads [s, 1, 0] as [s, 1], which would repeat a yardstick stream.)"""

Pair = tuple[tuple[float, float], tuple[float, float, float]]
"""A training episode on its arena: (goal, start pose)."""


class TrainingEpisodes(NamedTuple):
    """What :func:`training_episodes` draws: the (goal, start) pairs and the arena of each (None:
    the search's arena)."""

    pairs: list[Pair]
    arenas: list[Variant | None]


def training_episodes(
    layout: Layout,
    goals: Sequence[tuple[float, float]],
    cfg: FitnessConfig,
    arena: Variant | None = None,
) -> TrainingEpisodes:
    """The training (goal, start) pairs and the arena of each (None: ``arena``'s, the packaged
    one when that is None too). ``corners``: :func:`training_starts` in ``layout`` (on a variant
    with free goals, ``per_corner`` x 4 episodes each with its own free goal); ``layouts`` or a
    case: ``per_corner`` x 4 episodes of the generalisation cases from training streams, cases
    taking turns (one case alone: its own draws). ``blocked_share`` of them blocked wherever
    the layouts have that many."""
    if cfg.train_on == "corners" and not (arena is not None and arena.free_goals):
        pairs = training_starts(layout, goals, cfg)
        return TrainingEpisodes(pairs, [arena] * len(pairs))
    if cfg.train_on == "corners":
        rng = np.random.default_rng([cfg.seed, FREE_GOAL_TRAIN_STREAM])

        def draw() -> Iterator[cases.Episode]:
            while True:
                goal = sample_free_goal(rng, layout)
                yield cases.Episode(arena, goal, sample_start(rng, goal, layout))

        draws = draw()
    else:
        draws = cases.iter_training_episodes(cfg.train_on, cfg.seed)
    n = cfg.per_corner * 4
    chosen = _stratified(
        draws, n, cfg.blocked_share, lambda e: is_blocked(e.start, e.goal, e.arena.layout)
    )
    return TrainingEpisodes([(e.goal, e.start) for e in chosen], [e.arena for e in chosen])


FREE_GOAL_TRAIN_STREAM = 0xF6EE7A1
"""Training episodes on a variant with free goals come from (seed, FREE_GOAL_TRAIN_STREAM); its
held-out judgement draws from (seed, 0xF6EE)."""


def _stratified(draws: Iterator, n: int, share: float, blocked: Callable) -> list:
    """``n`` draws, ``round(n * share)`` of them blocked, interleaved so that every prefix keeps
    the share. A layout that has too few blocked starts (none, on an empty floor) gives up on
    the share after 20 x n draws and fills the rest with clear ones.

    Raises:
        RuntimeError: Not even clear draws fill ``n`` in 1,000 x n draws.
    """
    want_blocked = round(n * share)
    kinds: dict[bool, list] = {True: [], False: []}
    want = {True: want_blocked, False: n - want_blocked}
    for k, item in enumerate(itertools.islice(draws, 1000 * n)):
        if k == 20 * n and len(kinds[True]) < want[True]:  # so few blocked starts: take clear
            want = {True: len(kinds[True]), False: n - len(kinds[True])}
        kind = blocked(item)
        if len(kinds[kind]) < want[kind]:
            kinds[kind].append(item)
        if all(len(kinds[k]) == want[k] for k in kinds):
            break
    else:
        raise RuntimeError(f"could not draw {n} training starts")
    order = sorted(
        [((i + 0.5) / max(want[k], 1), not k, p) for k in kinds for i, p in enumerate(kinds[k])],
        key=lambda t: (t[0], t[1]),
    )
    return [p for *_, p in order]


def training_starts(
    layout: Layout, goals: Sequence[tuple[float, float]], cfg: FitnessConfig
) -> list[Pair]:
    """(goal, start) pairs: ``per_corner`` per goal, ``blocked_share`` of them blocked (as many
    as the layout has: see :func:`_stratified`).

    Each corner draws from its own stream, rejecting starts of the kind already filled, so a
    corner's starts do not depend on which other corners are searched. The list interleaves the
    corners, and within a corner blocked and clear starts in proportion, so every prefix of it
    (what a screening scores) is balanced too.
    """
    per_goal: list[list[Pair]] = []
    for goal in goals:
        goal = tuple(goal)
        rng = np.random.default_rng([cfg.seed, layout.goals.index(goal), TRAIN_STREAM])

        def draw(goal=goal, rng=rng) -> Iterator[Pair]:
            while True:
                yield (goal, sample_start(rng, goal, layout))

        per_goal.append(
            _stratified(
                draw(), cfg.per_corner, cfg.blocked_share, lambda p: is_blocked(p[1], p[0], layout)
            )
        )
    return [per_goal[g][i] for i in range(cfg.per_corner) for g in range(len(goals))]
