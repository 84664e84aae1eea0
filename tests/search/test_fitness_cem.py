"""CEM on a synthetic fitness, tuning, training starts and the fitness pool."""

from __future__ import annotations

import numpy as np
import pytest

from leaps_mj.dsl.ast import Action, Program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.cem import CEMConfig, cem
from leaps_mj.search.evaluate import EvalConfig, corner_starts, evaluate, is_blocked
from leaps_mj.search.fitness import FitnessConfig, Found, ProgramScore
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.training import training_starts
from leaps_mj.search.tuning import TuneConfig, parameter_units, tune, with_parameters
from leaps_mj.sim.arena import load_arena

LAYOUT = load_arena().layout


class SyntheticPool:
    """Scores MOVE/TURN programs by distance of their parameters to a target."""

    def __init__(self, target: dict[Tok, float]):
        self.target = target
        self.evaluations = 0
        self.cache: set[str] = set()

    @property
    def distinct(self) -> int:
        return len(self.cache)

    def screen_size(self, per_corner: int) -> None:
        return None  # one score per program: nothing to screen

    def score(self, programs, n=None):
        out = []
        for p in programs:
            self.cache.add(to_text(p))
            self.evaluations += 1
            err = sum((s.param - self.target[s.kind]) ** 2 for s in p.body)
            out.append(ProgramScore(fitness=-err, mean_return=-err, success_rate=0.0))
        return out


def decode_two(z: np.ndarray) -> list[Program]:
    """Latent (n, 2) -> MOVE m; TURN t, parameters squashed into their ranges."""
    m = 0.05 + 0.3 / (1 + np.exp(-z[:, 0]))
    t = np.tanh(z[:, 1])
    return [
        Program((Action(Tok.MOVE, round(float(a), 3)), Action(Tok.TURN, round(float(b), 3))))
        for a, b in zip(m, t, strict=True)
    ]


def test_cem_finds_the_optimum_of_a_synthetic_fitness():
    pool = SyntheticPool({Tok.MOVE: 0.3, Tok.TURN: -0.6})
    cfg = CEMConfig(population=32, iterations=30, sigma=0.3, patience=30, screen_per_corner=0)
    res = cem(decode_two, pool, np.zeros(2), cfg, np.random.default_rng(0))
    move, turn = res.best.program.body
    assert move.param == pytest.approx(0.3, abs=0.01)
    assert turn.param == pytest.approx(-0.6, abs=0.02)
    # best-so-far never falls, and the records count the pool's work
    best = [r.best_fitness for r in res.iterations]
    assert best == sorted(best)
    assert res.iterations[-1].evaluations == pool.evaluations


def test_cem_repeats_under_a_seed_and_restarts_when_stuck():
    cfg = CEMConfig(population=8, iterations=12, patience=2, restarts=2, screen_per_corner=0)
    runs = [
        cem(
            decode_two,
            SyntheticPool({Tok.MOVE: 0.2, Tok.TURN: 0.1}),
            np.zeros(2),
            cfg,
            np.random.default_rng(5),
        )
        for _ in range(2)
    ]
    assert runs[0].iterations == runs[1].iterations
    assert to_text(runs[0].best.program) == to_text(runs[1].best.program)


def test_tuning_finds_parameters_with_the_structure_fixed():
    start = parse("MOVE 0.100; TURN 0.900")
    pool = SyntheticPool({Tok.MOVE: 0.25, Tok.TURN: -0.3})
    found = Found(start, None, pool.score([start])[0])
    cfg = TuneConfig(evals=400, sigma=0.2)
    tuned = tune(found, pool, cfg, seed=0)
    assert [s.kind for s in tuned.program.body] == [Tok.MOVE, Tok.TURN]
    assert tuned.score.fitness > found.score.fitness
    assert tuned.program.body[0].param == pytest.approx(0.25, abs=0.02)
    assert tuned.program.body[1].param == pytest.approx(-0.3, abs=0.05)


def test_parameters_round_trip_through_units():
    p = parse("IF NEAR_OBSTACLE 0.150 { TURN -0.500 } ELSE { MOVE 0.200 }")
    u = parameter_units(p)
    assert u.shape == (3,) and np.all((u >= 0) & (u <= 1))
    assert to_text(with_parameters(p, u)) == to_text(p)


def test_training_starts_are_stratified_and_fixed_by_the_seed():
    cfg = FitnessConfig(per_corner=10, blocked_share=0.5, seed=3)
    goals = LAYOUT.goals[:2]
    pairs = training_starts(LAYOUT, goals, cfg)
    assert pairs == training_starts(LAYOUT, goals, cfg)
    assert len(pairs) == 20
    for g in goals:
        mine = [s for goal, s in pairs if goal == g]
        assert sum(is_blocked(s, g, LAYOUT) for s in mine) == 5
        # every prefix keeps the share (a screening scores a prefix)
        assert sum(is_blocked(s, g, LAYOUT) for s in mine[:4]) == 2
    # a corner's starts do not depend on the other corners searched, nor meet the yardstick's
    assert training_starts(LAYOUT, goals[1:], cfg) == pairs[1::2]
    heldout = {s for _, s in corner_starts(LAYOUT, EvalConfig(per_corner=50, seed=3))}
    assert not heldout & {s for _, s in pairs}


@pytest.mark.parametrize("physics", ["kinematic", "mujoco"])
def test_pool_scores_agree_with_the_yardstick_and_across_workers(physics):
    cfg = FitnessConfig(per_corner=3, seed=0, physics=physics)
    goals = LAYOUT.goals[:1]
    pairs = training_starts(LAYOUT, goals, cfg)
    progs = [
        parse("IF NOT FACING_GOAL 0.3 { TURN 0.5 } ELSE { MOVE 0.2 }"),
        parse("MOVE 0.1"),
        parse("MOVE 0.1"),  # a cache hit
    ]
    with FitnessPool(pairs, cfg, workers=1) as serial, FitnessPool(pairs, cfg, workers=2) as par:
        a, b = serial.score(progs), par.score(progs)
        assert a == b
        assert serial.evaluations == 2 * len(pairs) and serial.distinct == 2
    from leaps_mj.sim.env import ArenaEnv
    from leaps_mj.sim.rollout import rollout

    env = ArenaEnv(obs_mode="vector")
    runs = [rollout(progs[0], env, goal=g, start=s, mode="cyclic") for g, s in pairs]
    ret = np.mean([t.episode_return for t in runs])
    succ = np.mean([t.success for t in runs])
    assert a[0].mean_return == pytest.approx(ret, abs=1e-6 if physics == "kinematic" else 0)
    penalty = cfg.token_penalty * len(progs[0])
    assert a[0].fitness == pytest.approx(ret + cfg.success_bonus * succ - penalty, abs=1e-6)


def test_kinematic_and_mujoco_pools_score_programs_alike():
    """The closed-form physics gives MuJoCo's successes and, within rounding, its returns,
    here for the example programs on 16 training starts per corner (half of them blocked)."""
    from pathlib import Path

    examples = Path(__file__).resolve().parents[2] / "examples"
    progs = [parse(p.read_text()) for p in sorted(examples.glob("*.prog"))]
    assert len(progs) >= 5
    kin = FitnessConfig(per_corner=16, seed=5, physics="kinematic")
    pairs = training_starts(LAYOUT, LAYOUT.goals, kin)
    with (
        FitnessPool(pairs, kin, workers=1) as k,
        FitnessPool(pairs, FitnessConfig(per_corner=16, seed=5, physics="mujoco"), workers=1) as m,
    ):
        for a, b in zip(k.score(progs), m.score(progs), strict=True):
            assert a.success_rate == b.success_rate
            assert a.mean_return == pytest.approx(b.mean_return, abs=1e-5)
        assert k.primitives == m.primitives


def test_eval_reports_clear_and_blocked_starts_and_one_corner():
    prog = parse("IF NOT FACING_GOAL 0.3 { TURN 0.5 } ELSE { MOVE 0.2 }")
    full = evaluate(prog, EvalConfig(per_corner=12, seed=2, mode="cyclic"))
    one = evaluate(prog, EvalConfig(per_corner=12, seed=2, mode="cyclic", goals=[(1.0, 1.0)]))
    assert [e for e in full.episodes if e.goal == (1.0, 1.0)] == one.episodes
    s = full.overall()
    blocked = [e for e in full.episodes if e.blocked]
    assert 0 < len(blocked) < len(full.episodes)
    assert s.blocked_success == pytest.approx(np.mean([e.success for e in blocked]))
    with pytest.raises(ValueError, match="not a corner"):
        evaluate(prog, EvalConfig(per_corner=2, goals=[(0.5, 0.9)]))


def _with_lines(body) -> list:
    from leaps_mj.dsl.ast import walk

    return [(type(s).__name__, s.line) for s in walk(body)]


def test_canonical_is_the_printed_text_read_back_lines_included():
    from leaps_mj.dsl.printer import canonical
    from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
    from leaps_mj.search.edits import insertions, prunings
    from leaps_mj.search.refine import RefineConfig

    rng = np.random.default_rng(4)
    sampler = ProgramSampler(SamplerConfig())
    programs = [sampler.sample(rng) for _ in range(300)]
    grid = RefineConfig(max_tokens=200)
    programs += insertions(programs[0], grid)[::7] + prunings(programs[1], grid)
    programs += [parse("IF NEAR_GOAL 0.2 { } ELSE { }; WHILE NOT FACING_GOAL 0.5 DO { }")]
    programs += [Program((Action(Tok.TURN, -0.0001), Action(Tok.MOVE, 0.12345)))]
    for p in programs:
        want = parse(to_text(p))
        got = canonical(p)
        assert got == want and to_text(got) == to_text(want)
        assert _with_lines(got.body) == _with_lines(want.body)


def _score_and_report(pool: FitnessPool, item: str, report) -> float:
    """An item of FitnessPool.each (a module-level function: it goes to the workers)."""
    program = parse(item)
    score = pool.score([program])[0]
    report(("scored", item))
    pool.score([program])  # a cache hit: the item's own pool remembers
    return score.fitness


@pytest.mark.parametrize("workers", [1, 2])
def test_each_runs_items_on_pools_of_their_own_with_their_reports_and_episodes(workers):
    cfg = FitnessConfig(per_corner=3, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[:1], cfg)
    items = ["MOVE 0.1", "IF NOT FACING_GOAL 0.3 { TURN 0.5 } ELSE { MOVE 0.2 }", "MOVE 0.1"]
    reports = []
    with FitnessPool(pairs, cfg, workers=1) as serial, FitnessPool(pairs, cfg, workers) as pool:
        want = [serial.score([parse(t)])[0].fitness for t in items]
        got = pool.each(_score_and_report, items, lambda k, m: reports.append((k, m)))
        assert got == want  # in the order of the items
        # each item ran on a pool of its own: the repeated program ran twice, and counts here
        assert pool.evaluations == 3 * len(pairs) and pool.distinct == 2
        assert sorted(reports) == [(k, ("scored", t)) for k, t in enumerate(items)]
        assert pool.score([parse(items[1])])[0].fitness == want[1]  # the pool still scores


def _interrupted(pool: FitnessPool, item: str, report) -> None:
    report(item)
    import time

    time.sleep(60)  # a long item: the interrupt must not wait for it


def test_an_interrupt_during_each_ends_the_workers_at_once():
    import time

    cfg = FitnessConfig(per_corner=2, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[:1], cfg)
    workers = []

    def stop(k, message):  # the first report: both items are running
        workers.extend(pool._pool._processes.values())
        raise KeyboardInterrupt

    with FitnessPool(pairs, cfg, workers=2) as pool:
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            pool.each(_interrupted, ["a", "b"], stop)
        # the executor's own thread reaps the killed workers too: whichever thread's waitpid
        # loses sees "no such child" and reports the worker alive until the winner records its
        # exit code, so liveness is polled, not read once
        deadline = time.monotonic() + 10
        while any(w.is_alive() for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert workers and not any(w.is_alive() for w in workers)
        assert time.perf_counter() - t0 < 30  # not the items' minute


def test_leaving_a_pool_on_an_interrupt_ends_busy_workers_without_waiting():
    """Ctrl-C pressed twice used to hang a command after "interrupted": the pool's exit waited
    for its workers, and the second interrupt broke that wait, leaving them running."""
    import time

    cfg = FitnessConfig(per_corner=2, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[:1], cfg)
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt), FitnessPool(pairs, cfg, workers=2) as pool:
        busy = pool._pool.submit(time.sleep, 60)  # a worker minutes into a scoring
        while not busy.running():
            time.sleep(0.01)
        workers = list(pool._pool._processes.values())
        raise KeyboardInterrupt
    deadline = time.monotonic() + 10
    while any(w.is_alive() for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert workers and not any(w.is_alive() for w in workers)
    assert time.perf_counter() - t0 < 30  # not the worker's minute


def test_a_second_serial_pool_over_the_same_starts_reuses_what_the_first_built():
    """each() makes a pool per item: over hundreds of layouts, building their arenas again
    would cost seconds an item."""
    from leaps_mj.search import pool

    cfg = FitnessConfig(per_corner=2, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[:1], cfg)
    with FitnessPool(pairs, cfg, workers=1) as a:
        built = pool._worker.envs
        with FitnessPool(list(pairs), cfg, workers=1) as b:
            assert pool._worker.envs is built
            assert a.score([parse("MOVE 0.1")]) == b.score([parse("MOVE 0.1")])
        with FitnessPool(pairs[:1], cfg, workers=1):  # other starts: built for them
            assert pool._worker.envs is not built


def test_serial_pools_over_other_starts_in_one_process_each_score_on_their_own():
    """A search with one worker holds several serial pools (CEM's, the refinement's, the
    choice's) and switches between them."""
    seeker = parse("IF NOT FACING_GOAL 0.5 { TURN -0.6 } ELSE { MOVE 0.2 }")
    few, many = FitnessConfig(per_corner=3, seed=0), FitnessConfig(per_corner=6, seed=5)
    fewer = training_starts(LAYOUT, LAYOUT.goals[:2], few)
    more = training_starts(LAYOUT, LAYOUT.goals, many)
    with FitnessPool(fewer, few, workers=1) as alone:
        want_few = alone.score([seeker])
    with FitnessPool(more, many, workers=1) as alone:
        want_many = alone.score([seeker, parse("MOVE 0.1")])
    with FitnessPool(fewer, few, workers=1) as a, FitnessPool(more, many, workers=1) as b:
        assert a.score([seeker]) == want_few  # b was built last
        assert b.score([seeker, parse("MOVE 0.1")]) == want_many
