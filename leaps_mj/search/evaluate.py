"""The yardstick: a program on the same starts for every goal corner (common random numbers)."""

from __future__ import annotations

import functools
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from multiprocessing import get_all_start_methods, get_context

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.interpreter import MODES
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.paths import goal_box, path_map, shortest_path_length
from leaps_mj.sim.geometry import Layout, goal_distance
from leaps_mj.sim.primitives import REWARD
from leaps_mj.sim.rollout import SCHEMA_VERSION, rollout
from leaps_mj.sim.starts import sample_start
from leaps_mj.sim.variants import BASE, Variant, sample_free_goal
from leaps_mj.workers import end_workers, ignore_ctrl_c


@dataclass(frozen=True)
class EvalConfig:
    """How a program is evaluated."""

    per_corner: int = 25
    """Start states per goal corner."""
    seed: int = 0
    """Seeds the starts: the same seed gives every program the same starts."""
    mode: str = "once"
    """``once`` or ``cyclic`` program semantics."""
    workers: int = 0
    """Processes; 0 picks one per core when there are enough episodes to pay for starting them."""
    goals: tuple[tuple[float, float], ...] | None = None
    """The goal corners to judge on (None: every corner of the arena). A corner keeps its own
    start stream whichever others are chosen, so a one-corner figure matches the all-corner one."""
    arena: Variant | None = None
    """The arena variant to judge in (None: the packaged arena). On a variant with ``free``
    goals every episode draws its own goal: ``per_corner`` x 4 episodes, summarised overall."""

    def __post_init__(self) -> None:
        if self.goals is not None:
            object.__setattr__(self, "goals", tuple(tuple(map(float, g)) for g in self.goals))
            if not self.goals:
                raise ValueError("goals must name at least one corner")
        if self.per_corner < 1:
            raise ValueError(f"per_corner must be >= 1, got {self.per_corner}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")


@dataclass(frozen=True)
class EpisodeScore:
    goal: tuple[float, float]
    start: tuple[float, float, float]
    episode_return: float
    success: bool
    crashed: bool
    steps: int
    return_bound: float  # 50 + 10 x start distance to the goal point
    path_length: float
    shortest_path: float  # collision-free, from the start to the goal region
    blocked: bool  # the obstacle stands between the start and the goal region


@dataclass(frozen=True)
class Summary:
    episodes: int
    success_rate: float
    mean_return: float
    std_return: float
    mean_return_fraction: float  # mean of return / its upper bound
    path_ratio: float | None  # successful episodes: mean path length / shortest path
    clear_success: float | None  # success rate on starts with a straight path to the goal
    blocked_success: float | None  # success rate on starts that need a detour
    median_path_ratio: float | None = None  # the same ratio's median: robust to starts that
    # begin a hair from the goal region, whose tiny shortest path inflates the mean
    crash_rate: float | None = None  # share of episodes that ended on an obstacle; the other
    # failures ran out of steps (or the program ended, in once mode)


def return_bound(start: tuple[float, ...], goal: tuple[float, float]) -> float:
    """Upper bound of an episode's return: the bonus plus the whole potential."""
    return REWARD.goal_bonus + REWARD.potential_scale * goal_distance(start[0], start[1], goal)


@functools.lru_cache(maxsize=65536)  # the same starts recur for every program evaluated
def shortest_path(start: tuple[float, ...], goal: tuple[float, float], layout: Layout) -> float:
    """Shortest collision-free path of the disc's centre from ``start`` to the goal region.

    The obstacles are grown by the agent's radius; the goal region is clipped to where the
    centre can be (the walls keep it one radius in). Any number of box obstacles (see
    :mod:`leaps_mj.search.paths`).
    """
    return shortest_path_length(tuple(start[:2]), tuple(goal), layout)


def straight_distance(start: tuple[float, ...], goal: tuple[float, float], layout: Layout) -> float:
    """Straight-line distance from ``start`` to the goal region (clipped as in shortest_path)."""
    x0, y0, x1, y1 = goal_box(goal, layout)
    dx = max(x0 - start[0], 0.0, start[0] - x1)
    dy = max(y0 - start[1], 0.0, start[1] - y1)
    return math.hypot(dx, dy)


def is_blocked(start: tuple[float, ...], goal: tuple[float, float], layout: Layout) -> bool:
    """Whether an obstacle stands in the straight path from ``start`` to the goal region: the
    shortest path is then a detour, longer than the straight line (or there is none). Asked of
    the free space alone, without the shortest path's visibility graph (the same answer, tested:
    training draws ask it of thousands of layouts)."""
    return not path_map(layout).clear(tuple(start[:2]), tuple(goal), layout)


FREE_GOAL_STREAM = 0xF6EE
"""Episodes on a variant with free goals draw goal and start from (seed, FREE_GOAL_STREAM)."""


def corner_starts(layout: Layout, cfg: EvalConfig) -> list[tuple[tuple[float, float], tuple]]:
    """(goal, start) pairs: ``per_corner`` starts for each corner, from (seed, corner) streams;
    on a variant with free goals, ``per_corner`` x 4 (goal, start) pairs from one stream."""
    if cfg.arena is not None and cfg.arena.free_goals:
        rng = np.random.default_rng([cfg.seed, FREE_GOAL_STREAM])
        pairs = []
        for _ in range(cfg.per_corner * 4):
            goal = sample_free_goal(rng, layout)
            pairs.append((goal, sample_start(rng, goal, layout)))
        return pairs
    pairs = []
    for c, goal in enumerate(layout.goals):
        if cfg.goals is not None and goal not in cfg.goals:
            continue
        rng = np.random.default_rng([cfg.seed, c])
        pairs += [(goal, sample_start(rng, goal, layout)) for _ in range(cfg.per_corner)]
    return pairs


def score_episode(t, goal, start, layout: Layout) -> EpisodeScore:
    """The yardstick's record of one episode (a Trajectory from ``start`` towards ``goal``)."""
    return EpisodeScore(
        goal=tuple(goal),
        start=tuple(start),
        episode_return=t.episode_return,
        success=t.success,
        crashed=t.crashed,
        steps=t.steps,
        return_bound=return_bound(start, goal),
        path_length=t.path_length,
        shortest_path=shortest_path(start, goal, layout),
        blocked=is_blocked(start, goal, layout),
    )


def _score(program: Program, pairs, mode: str, arena: Variant | None = None) -> list[EpisodeScore]:
    from leaps_mj.sim.env import ArenaEnv

    env = ArenaEnv(obs_mode="vector", arena=arena.arena() if arena is not None else None)
    return [
        score_episode(rollout(program, env, goal=g, start=s, mode=mode), g, s, env.layout)
        for g, s in pairs
    ]


def summarize(scores: list[EpisodeScore]) -> Summary:
    rets = np.array([s.episode_return for s in scores])
    fracs = np.array([s.episode_return / s.return_bound for s in scores])
    ok = [s for s in scores if s.success]
    ratios = [s.path_length / s.shortest_path for s in ok]
    ratio = float(np.mean(ratios)) if ok else None

    def rate(group: list[EpisodeScore]) -> float | None:
        return float(np.mean([s.success for s in group])) if group else None

    return Summary(
        episodes=len(scores),
        success_rate=float(np.mean([s.success for s in scores])) if scores else math.nan,
        mean_return=float(rets.mean()) if scores else math.nan,
        std_return=float(rets.std()) if scores else math.nan,
        mean_return_fraction=float(fracs.mean()) if scores else math.nan,
        path_ratio=ratio,
        clear_success=rate([s for s in scores if not s.blocked]),
        blocked_success=rate([s for s in scores if s.blocked]),
        median_path_ratio=float(np.median(ratios)) if ok else None,
        crash_rate=float(np.mean([s.crashed for s in scores])) if scores else None,
    )


@dataclass(frozen=True)
class EvalReport:
    program: str
    config: EvalConfig
    episodes: list[EpisodeScore]

    @property
    def free_goals(self) -> bool:
        """Every episode had its own goal (no per-corner figures)."""
        return self.config.arena is not None and self.config.arena.free_goals

    def per_corner(self) -> dict[tuple[float, float], Summary]:
        corners: dict[tuple[float, float], list[EpisodeScore]] = {}
        for s in self.episodes:
            corners.setdefault(s.goal, []).append(s)
        return {g: summarize(v) for g, v in corners.items()}

    def overall(self) -> Summary:
        return summarize(self.episodes)

    def to_json(self) -> dict:
        return {
            "schema_version": SCHEMA_VERSION,
            "program": self.program,
            "config": config_json(self.config),
            "mode": self.config.mode,
            "corners": [
                {"goal": list(g), **asdict(s)} for g, s in sorted(self.per_corner().items())
            ]
            if not self.free_goals
            else [],
            "overall": asdict(self.overall()),
            # A walled-off start has no path: null, as JSON has no infinity.
            "episodes": [
                asdict(s) | ({"shortest_path": None} if math.isinf(s.shortest_path) else {})
                for s in self.episodes
            ],
        }


def config_json(cfg: EvalConfig) -> dict:
    """The config as JSON, the arena in its file form."""
    doc = asdict(cfg)
    doc["arena"] = cfg.arena.to_dict() if cfg.arena is not None else None
    return doc


def evaluate(program: Program, cfg: EvalConfig | None = None) -> EvalReport:
    """Runs ``program`` from ``per_corner`` starts for every goal corner and scores each episode.

    Episodes are split across processes (one per core) when there are enough of them; the
    result does not depend on how many processes ran it.
    """
    cfg = cfg or EvalConfig()
    layout = (cfg.arena or BASE).layout
    if cfg.goals is not None:
        unknown = [g for g in cfg.goals if g not in layout.goals]
        if unknown:
            raise ValueError(f"goal {unknown[0]} is not a corner of the arena {layout.goals}")
    pairs = corner_starts(layout, cfg)
    # ~1,000 episodes/s on one core: below a few thousand, starting processes costs more.
    workers = cfg.workers or ((os.cpu_count() or 1) if len(pairs) >= 2000 else 1)
    workers = max(1, min(workers, len(pairs)))
    if workers == 1:
        scores = _score(program, pairs, cfg.mode, cfg.arena)
    else:
        chunks = [pairs[i::workers] for i in range(workers)]
        # fork: workers inherit the loaded modules (and need no __main__ guard in the caller).
        method = "fork" if "fork" in get_all_start_methods() else "spawn"
        pool = ProcessPoolExecutor(
            workers, mp_context=get_context(method), initializer=ignore_ctrl_c
        )
        try:
            parts = list(
                pool.map(
                    _score, [program] * workers, chunks, [cfg.mode] * workers, [cfg.arena] * workers
                )
            )
        except BaseException:  # Ctrl-C, an error: the workers go now (leaps_mj.workers)
            end_workers(pool)
            raise
        pool.shutdown()
        scores = [None] * len(pairs)
        for i, part in enumerate(parts):
            scores[i::workers] = part
    return EvalReport(to_text(program), cfg, scores)
