"""Refinement: enumerated rule insertions, raced on the training starts, inside a search."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leaps_mj.dsl.ast import Cond, If, walk
from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import canonical, to_line
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.cem import CEMConfig
from leaps_mj.search.edits import (
    Drop,
    Guard,
    Unwrap,
    carried,
    deletion_edits,
    insertion_edits,
    insertions,
    pruning_edits,
    prunings,
    replacements,
    structure,
    unchanged,
)
from leaps_mj.search.evaluate import evaluate
from leaps_mj.search.fitness import FitnessConfig, Found
from leaps_mj.search.pool import FitnessPool
from leaps_mj.search.refine import RefineConfig, _race, _same, prune, refine, refine_all
from leaps_mj.search.result import result_json
from leaps_mj.search.search import SearchConfig, choice_config, run_search
from leaps_mj.search.training import training_starts
from leaps_mj.search.tuning import TuneConfig, tune
from leaps_mj.sim.arena import load_arena
from leaps_mj.vae.checkpoint import load_vae
from tests.dsl.strategies import FakeWorld, programs

LAYOUT = load_arena().layout
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SEEKER = parse("IF NOT FACING_GOAL 0.506 { TURN -0.584 } ELSE { MOVE 0.213 }")
# One guard and one leaf: the sidestep that examples/two_rules.prog adds to the seeker.
TINY = RefineConfig(
    rounds=2,
    per_corner=8,
    race=((2, 8), (4, 4)),
    finalists=1,
    round_tuning=TuneConfig(evals=48, sigma=0.15),
    thresholds={Tok.NEAR_OBSTACLE: (0.09,)},
    turns=(1.0,),
    moves=(0.06,),
    prune_beam=4,  # on 8 starts many prunings of a 64-token program tie
    choose_per_corner=16,
    choice_tuning=TuneConfig(evals=128, sigma=0.05),  # two CMA-ES generations on 16 starts
)


def test_every_block_is_guarded_by_every_rule_of_the_grid():
    cfg = RefineConfig()
    conds, leaves = cfg.rules()
    assert len(conds) == 2 * 13 and len(leaves) == 4 + 3 + 12 + 12
    cands = insertions(SEEKER, cfg)
    # three blocks (the body and both branches) x 18 guards x 31 leaves, all distinct
    assert len(cands) == 3 * 26 * 31 == len({to_line(p) for p in cands})
    ifs = sum(isinstance(s, If) for s in walk(SEEKER.body))
    assert all(sum(isinstance(s, If) for s in walk(p.body)) == ifs + 1 for p in cands)
    sidestep = parse(
        "IF NOT FACING_GOAL 0.506 { TURN -0.584 } ELSE { IF NEAR_OBSTACLE 0.09 "
        "{ TURN 1.0; TURN 1.0; MOVE 0.06 } ELSE { MOVE 0.213 } }"
    )
    assert sidestep in cands


def test_every_block_is_replaced_by_every_leaf_of_the_grid():
    cfg = RefineConfig()
    _, leaves = cfg.rules()
    cands = replacements(SEEKER, cfg)
    # three blocks x 31 leaves; none is the program itself
    assert len(cands) == 3 * 31 == len({to_line(p) for p in cands})
    assert SEEKER not in cands
    assert parse("TURN 1.0; MOVE 0.06") in cands  # the whole body replaced: the rule removed
    assert parse("IF NOT FACING_GOAL 0.506 { TURN -0.584 } ELSE { MOVE 0.06 }") in cands
    short = replacements(SEEKER, RefineConfig(max_tokens=1, turns=(1.0,), moves=(0.06,)))
    assert sorted(to_line(p) for p in short) == ["MOVE 0.060", "TURN 1.000"]  # the token limit


def test_every_action_can_be_dropped_from_a_block_that_keeps_another_statement():
    program = parse("TURN 0.5; IF NOT FACING_GOAL 0.5 { TURN -0.5; MOVE 0.1 } ELSE { MOVE 0.2 }")
    made = deletion_edits(program, RefineConfig())
    assert sorted(to_line(p) for p, _ in made) == sorted(
        [
            "IF NOT FACING_GOAL 0.500 { TURN -0.500; MOVE 0.100 } ELSE { MOVE 0.200 }",
            "TURN 0.500; IF NOT FACING_GOAL 0.500 { MOVE 0.100 } ELSE { MOVE 0.200 }",
            "TURN 0.500; IF NOT FACING_GOAL 0.500 { TURN -0.500 } ELSE { MOVE 0.200 }",
        ]
    )  # the IF is no action, and the ELSE's only statement stays
    assert [e for _, e in made] == [
        Drop((), 0),
        Drop(((1, "then"),), 0),
        Drop(((1, "then"),), 1),
    ]
    assert not deletion_edits(SEEKER, RefineConfig())  # every block holds one statement


def test_refine_lists_the_deletions_unless_told_not_to():
    fit = FitnessConfig(per_corner=TINY.per_corner, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    program = parse("TURN 0.5; IF NOT FACING_GOAL 0.5 { TURN -0.5; MOVE 0.1 } ELSE { MOVE 0.2 }")
    n_ins = len(insertions(program, TINY))
    with FitnessPool(pairs, fit, workers=1) as pool:
        start = Found(program, None, pool.score([program])[0])
        on = refine(start, pool, replace(TINY, rounds=1, prune_tolerance=-1), seed=0)
        off = refine(start, pool, replace(TINY, rounds=1, prune_tolerance=-1, drop=False), seed=0)
    assert on.rounds[0].candidates == n_ins + 3 and off.rounds[0].candidates == n_ins


def test_refine_lists_the_replacements_when_asked():
    fit = FitnessConfig(per_corner=TINY.per_corner, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    cfg = replace(TINY, rounds=1, replace=True)
    ins = {to_line(p) for p in insertions(SEEKER, cfg)}
    new = [p for p in replacements(SEEKER, cfg) if to_line(p) not in ins]
    with FitnessPool(pairs, fit, workers=1) as pool:
        r = refine(Found(SEEKER, None, pool.score([SEEKER])[0]), pool, cfg, seed=0)
    assert new and r.rounds[0].candidates == len(ins) + len(new)


def test_candidates_stay_within_the_token_limit():
    # the shortest rule (IF c {action} ELSE {...}) adds 5 tokens, a NOT one more
    cands = insertions(SEEKER, RefineConfig(max_tokens=len(SEEKER) + 5))
    assert len(cands) == 3 * 13 * 7 and all(len(p) == len(SEEKER) + 5 for p in cands)
    assert not insertions(SEEKER, RefineConfig(max_tokens=len(SEEKER) + 4))


def test_config_is_checked():
    for bad in (
        {"rounds": -1},
        {"race": ((4, 0),)},
        {"race": ()},
        {"race": ((8, 4), (4, 2))},
        {"race": ((4, 4), (8, 8))},
        {"finalists": 0},
        {"programs": 0},
        {"chains": 0},
        {"prune_beam": 0},
    ):
        with pytest.raises(ValueError):
            RefineConfig(**bad)


def test_the_race_runs_each_heat_on_the_survivors_of_the_last():
    fit = FitnessConfig(per_corner=4, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    cands = insertions(SEEKER, TINY)[:6]
    with FitnessPool(pairs, fit, workers=1) as pool:
        kept, _ = _race(cands, pool, ((1, 4), (2, 2)))
        # 6 candidates on 1 start, the best 4 on one more: nothing runs twice
        assert pool.evaluations == 6 * 1 + 4 * 1
        first = pool.score(cands, 1)
        survivors = sorted(range(6), key=lambda i: -first[i].fitness)[:4]
        second = {i: pool.score([cands[i]], 2)[0].fitness for i in survivors}
        assert pool.evaluations == 10  # all cached
    expect = sorted(survivors, key=lambda i: -second[i])[:2]
    assert [to_line(p) for p in kept] == [to_line(cands[i]) for i in expect]


def test_tuning_on_a_prefix_runs_the_tuned_programs_on_it_alone():
    fit = FitnessConfig(per_corner=4, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    with FitnessPool(pairs, fit, workers=1) as pool:
        found = Found(SEEKER, None, pool.score([SEEKER])[0])
        tuned = tune(found, pool, TuneConfig(evals=40, sigma=0.3), seed=0, n=2)
        assert len(pool.runs[to_line(SEEKER)][0]) == 4
        others = [r for t, (r, _) in pool.runs.items() if t != to_line(SEEKER)]
        assert others and all(len(r) == 2 for r in others)
        assert tuned is not found  # it found better parameters; scored on those 2 starts:
        assert tuned.score == pool.score([tuned.program], 2)[0]
        assert tuned.score.fitness > pool.score([SEEKER], 2)[0].fitness


def test_refine_adds_the_sidestep_and_repeats_across_workers():
    fit = FitnessConfig(per_corner=TINY.per_corner, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    programs = []
    for workers in (1, 2):
        with FitnessPool(pairs, fit, workers=workers) as pool:
            start = pool.score([SEEKER])[0]
            r = refine(Found(SEEKER, None, start), pool, TINY, seed=0)
        programs.append(to_line(r.best.program))
        assert r.start.score == start and r.training_starts == len(pairs)
        assert r.best.score.fitness > start.fitness
        assert r.rounds[0].accepted and r.rounds[0].chain == 0
        assert r.best.score.fitness == max(x.best for x in r.rounds)
        assert r.evaluations == r.rounds[-1].evaluations > 0
        for c in {x.chain for x in r.rounds}:
            chain = [x for x in r.rounds if x.chain == c]
            assert [x.round for x in chain] == list(range(len(chain)))
            # a chain stops at the first round that finds nothing better
            assert all(x.accepted for x in chain[:-1])
    assert programs[0] == programs[1]
    assert "NEAR_OBSTACLE" in programs[0]


def test_a_search_with_refinement_records_it_and_is_judged_on_the_final_program():
    vae = load_vae()
    cfg = SearchConfig(
        goals=((1.0, 1.0),),
        seed=0,
        fitness=FitnessConfig(per_corner=4),
        budget=100,
        heldout_per_corner=5,
        workers=1,
        refine=TINY,
    )
    from leaps_mj.search.cem import CEMConfig

    cfg = replace(cfg, cem=CEMConfig(iterations=1, population=4))
    r = run_search(vae, cfg)
    doc = json.loads(json.dumps(result_json(r)))
    block = doc["refine"]
    assert block["training_starts"] == TINY.per_corner and block["rounds"]
    assert block["start"]["line"] == to_line(r.cem.best.program)  # no first tuning
    assert doc["config"]["refine"]["rounds"] == 2
    assert r.evaluations > len(r.pairs)  # both pools counted
    fresh = evaluate(r.program, cfg.heldout_config())
    assert fresh.overall() == r.heldout.overall()
    if block["improved"]:
        assert doc["best"]["line"] == block["best"]["line"]
        assert r.heldout_cem_best is not r.heldout  # CEM's own best, judged alike


SMALL_SEARCH = SearchConfig(
    goals=((0.0, 1.0),),
    seed=3,
    fitness=FitnessConfig(per_corner=4),
    cem=CEMConfig(iterations=2, population=4),
    budget=200,
    heldout_per_corner=0,
    workers=1,
)


def test_a_search_refines_several_starts_and_keeps_the_fittest_end():
    from leaps_mj.search.cem import cem
    from leaps_mj.search.training import training_episodes

    vae = load_vae()
    cfg = replace(SMALL_SEARCH, refine=replace(TINY, rounds=1, programs=3))
    r = run_search(vae, cfg)
    assert [x.origin for x in r.refinements] == [0, 1, 2]
    assert r.refinements[0].start.program == r.cem.best.program
    # the others start from the best of one population around the same (prior) mean, each
    # drawn from its own stream
    pairs, _ = training_episodes(LAYOUT, cfg.goals, cfg.fitness)
    with FitnessPool(pairs, cfg.fitness, workers=1) as pool:
        for k in (1, 2):
            one = replace(cfg.cem, iterations=1)
            rng = np.random.default_rng([cfg.seed, 2, k])
            got = cem(vae.decode, pool, np.zeros(vae.config.latent_dim), one, rng).best
            assert r.refinements[k].start.program == got.program
    # the ends are tuned and chosen between on more of the training streams' starts than they
    # ran on, success counted first
    more = choice_config(cfg)
    assert more == replace(
        cfg.fitness, per_corner=TINY.choose_per_corner, success_bonus=TINY.choose_success_bonus
    )
    pairs, _ = training_episodes(LAYOUT, cfg.goals, more)
    with FitnessPool(pairs, more, workers=1) as pool:
        on_more = pool.score([x.best.program for x in r.refinements])
        assert [x.chosen_on for x in r.refinements] == on_more
        # the two fittest there are tuned there (first of equals)
        top = sorted(np.argsort([-s.fitness for s in on_more], kind="stable")[:2].tolist())
        assert [k for k, x in enumerate(r.refinements) if x.tuned is not None] == top
        tuned = pool.score([r.refinements[k].tuned.program for k in top])
    assert [r.refinements[k].tuned.score for k in top] == tuned
    # a tuning keeps the program unless it found a fitter one there
    for x in r.refinements:
        if x.tuned is not None:
            assert x.tuned.program == x.best.program or x.tuned.score.fitness > x.chosen_on.fitness
    assert r.refined is r.refinements[top[int(np.argmax([s.fitness for s in tuned]))]]
    rpairs, _ = training_episodes(LAYOUT, cfg.goals, replace(cfg.fitness, per_corner=8))
    if r.refined.tuned.program != r.refined.best.program:
        assert r.final.program == r.refined.tuned.program
        with FitnessPool(rpairs, replace(cfg.fitness, per_corner=8), workers=1) as pool:
            assert r.final.score == pool.score([r.final.program])[0]  # the stage's starts
        assert r.final_starts == len(rpairs)
    elif r.refined.origin > 0 or r.refined.best is not r.refined.start:
        assert r.final is r.refined.best and r.final_starts == len(rpairs)
    else:  # CEM's best, unbeaten
        assert r.final is r.cem.best and r.final_starts == len(r.pairs)
    assert all(x.origin == k for k, res in enumerate(r.refinements) for x in res.rounds)
    doc = json.loads(json.dumps(result_json(r)))
    assert [x["origin"] for x in doc["refined_programs"]] == [0, 1, 2]
    assert [x["chosen_on"]["fitness"] for x in doc["refined_programs"]] == [
        s.fitness for s in on_more
    ]
    assert [x["tuned"] is not None for x in doc["refined_programs"]] == [k in top for k in range(3)]
    assert [doc["refined_programs"][k]["tuned"]["fitness"]["fitness"] for k in top] == [
        s.fitness for s in tuned
    ]
    assert doc["refine"]["origin"] == r.refined.origin
    assert doc["best"]["line"] == to_line(r.final.program)


def test_one_refined_program_is_tuned_on_the_choice_starts_too():
    vae = load_vae()
    cfg = replace(SMALL_SEARCH, refine=replace(TINY, rounds=1, programs=1))
    r = run_search(vae, cfg)
    (only,) = r.refinements
    assert r.refined is only and only.chosen_on is not None and only.tuned is not None
    if only.tuned.program != only.best.program:
        assert r.final.program == only.tuned.program
    # no tuning: one program is kept as it ends, with no episodes on the choice's starts
    off = run_search(
        vae, replace(cfg, refine=replace(cfg.refine, choice_tuning=TuneConfig(evals=0)))
    )
    assert off.refined.best.program == only.best.program
    assert off.refined.tuned is None and off.refined.chosen_on is None
    assert off.final.program == (
        only.best.program if only.best is not only.start else r.cem.best.program
    )
    assert off.evaluations < r.evaluations
    # and several are chosen between untuned
    two = run_search(
        vae, replace(cfg, refine=replace(cfg.refine, choice_tuning=TuneConfig(evals=0), programs=2))
    )
    assert all(x.tuned is None and x.chosen_on is not None for x in two.refinements)
    on = [x.chosen_on.fitness for x in two.refinements]
    assert two.refined is two.refinements[int(np.argmax(on))]


def test_without_more_starts_the_fittest_end_on_its_own_starts_is_kept():
    vae = load_vae()
    cfg = replace(SMALL_SEARCH, refine=replace(TINY, rounds=1, programs=2, choose_per_corner=0))
    r = run_search(vae, cfg)
    assert all(x.chosen_on is None and x.tuned is None for x in r.refinements)
    ends = [x.best.score.fitness for x in r.refinements]
    assert r.refined is r.refinements[int(np.argmax(ends))]


def test_a_search_on_layouts_tunes_and_chooses_on_more_layout_episodes():
    """The choice's episodes are the training streams drawn further, layouts and all."""
    from leaps_mj.search.training import training_episodes

    cfg = replace(
        SMALL_SEARCH,
        goals=LAYOUT.goals,
        fitness=FitnessConfig(per_corner=2, train_on="layouts"),
        refine=replace(
            TINY, rounds=1, programs=2, per_corner=2, choose_per_corner=4, choice_tuned=1
        ),
    )
    r = run_search(load_vae(), cfg)
    assert all(x.chosen_on is not None for x in r.refinements)
    assert sum(x.tuned is not None for x in r.refinements) == 1
    more = choice_config(cfg)
    pairs, arenas = training_episodes(LAYOUT, cfg.goals, more)
    assert len(pairs) == 16 and {v.name for v in arenas if v} >= {"moved", "extra", "passage"}
    assert pairs[:8] == training_episodes(LAYOUT, cfg.goals, replace(more, per_corner=2))[0]


def test_every_rule_can_be_pruned_to_either_branch():
    p = parse(
        "IF FACING_GOAL 0.5 { MOVE 0.1 } ELSE { WHILE NEAR_GOAL 0.2 DO { TURN 0.3 } }; TURN 0.4"
    )
    got = sorted(to_line(q) for q in prunings(p, RefineConfig()))
    assert got == sorted(
        [
            "MOVE 0.100; TURN 0.400",
            "WHILE NEAR_GOAL 0.200 DO { TURN 0.300 }; TURN 0.400",
            "IF FACING_GOAL 0.500 { MOVE 0.100 } ELSE { TURN 0.300 }; TURN 0.400",
            "IF FACING_GOAL 0.500 { MOVE 0.100 } ELSE { }; TURN 0.400",
        ]
    )
    assert prunings(parse("MOVE 0.1; TURN 0.2"), RefineConfig()) == []


def test_pruning_removes_what_does_not_pay_and_keeps_what_does():
    fit = FitnessConfig(per_corner=8, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    # examples/two_rules.prog, and the same with a guard inside its ELSE that never holds there
    live = parse(
        "IF NOT FACING_GOAL 0.506 { TURN -0.584 } ELSE { IF NEAR_OBSTACLE 0.087 { TURN 1.0; "
        "TURN 0.976; MOVE 0.286 } ELSE { MOVE 0.056 } }"
    )
    dead = parse(
        "IF NOT FACING_GOAL 0.506 { TURN -0.584 } ELSE { IF NEAR_OBSTACLE 0.087 { TURN 1.0; "
        "TURN 0.976; MOVE 0.286 } ELSE { IF NEAR_OBSTACLE 0.085 { TURN 1.0 } "
        "ELSE { MOVE 0.056 } } }"
    )
    with FitnessPool(pairs, fit, workers=1) as pool:
        start = Found(dead, None, pool.score([dead])[0])
        strict = prune(start, pool, RefineConfig(prune_tolerance=0.0))
        assert to_line(strict.program) == to_line(live)
        assert strict.score.fitness > start.score.fitness  # the same episodes, fewer tokens
        assert prune(start, pool, RefineConfig(prune_tolerance=-1.0)) is start
        # with room enough every rule goes, down to a rule-free program
        loose = prune(start, pool, RefineConfig(prune_tolerance=1e9))
        assert "IF" not in to_line(loose.program)
        narrow = prune(start, pool, RefineConfig(prune_tolerance=1e9, prune_beam=1))
        assert "IF" not in to_line(narrow.program)  # one program a step still gets there


def test_chains_part_after_the_first_round_and_the_best_end_wins():
    fit = FitnessConfig(per_corner=TINY.per_corner, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    cfg = replace(TINY, turns=(1.0, -1.0), moves=(0.06, 0.3))
    with FitnessPool(pairs, fit, workers=1) as pool:
        found = Found(SEEKER, None, pool.score([SEEKER])[0])
        one = refine(found, pool, replace(cfg, chains=1), seed=0)
        two = refine(found, pool, replace(cfg, chains=2), seed=0)
    assert {x.chain for x in one.rounds} == {0}
    assert {x.chain for x in two.rounds} == {0, 1}
    heads = [x for x in two.rounds if x.round == 0]
    assert len({structure(parse(h.program)) for h in heads}) == 2  # distinct structures
    assert heads[0].best >= heads[1].best  # best first
    # the second structure's finalists join the first round's: its head is no worse
    assert heads[0].best >= one.rounds[0].best
    assert two.best.score.fitness == max(x.best for x in two.rounds)


def test_refinements_side_by_side_are_refinements_one_after_another():
    """refine_all runs each program's refinement whole in a worker, on a cache of its own:
    the same rounds, programs and episodes as each refined alone, serial or parallel."""
    fit = FitnessConfig(per_corner=TINY.per_corner, seed=0)
    pairs = training_starts(LAYOUT, LAYOUT.goals[-1:], fit)
    progs = [SEEKER, parse("IF NOT FACING_GOAL 0.3 { TURN 0.5 } ELSE { MOVE 0.2 }")]
    alone = []
    for p in progs:
        with FitnessPool(pairs, fit, workers=1) as pool:
            alone.append(refine(Found(p, None, None), pool, TINY, seed=0, origin=len(alone)))
    for workers in (1, 2):
        seen = []
        with FitnessPool(pairs, fit, workers=workers) as pool:
            founds = [Found(p, None, None) for p in progs]
            both = refine_all(founds, pool, TINY, seed=0, on_round=seen.append)
            assert pool.evaluations == sum(r.evaluations for r in alone)
        for a, b in zip(alone, both, strict=True):
            assert to_line(a.best.program) == to_line(b.best.program)
            assert a.best.score == b.best.score and a.origin == b.origin
            assert [x.program for x in a.rounds] == [x.program for x in b.rounds]
            assert a.evaluations == b.evaluations
        assert sorted((x.origin, x.round, x.chain) for x in seen) == sorted(
            (x.origin, x.round, x.chain) for r in alone for x in r.rounds
        )


# --- copying the episodes an edit cannot change ------------------------------------------------

WIDE = RefineConfig(
    rounds=1,
    thresholds={
        Tok.NEAR_GOAL: (0.3,),
        Tok.FACING_GOAL: (0.4,),
        Tok.NEAR_OBSTACLE: (0.15,),
        Tok.NEAR_BORDER: (0.1,),
    },
    turns=(0.5,),
    moves=(),
)
"""Every condition kind, either sign, one leaf: whether an edit is cleared does not depend on
what its rule does, only on where its condition holds."""


@settings(max_examples=40, deadline=None)
@given(program=programs, mode=st.sampled_from(["once", "cyclic"]), x=st.floats(0.1, 0.8))
def test_an_edit_its_coverage_calls_unchanged_runs_exactly_as_the_program(program, mode, x):
    # The fake world has no physics: a program that any run of it tells apart from its edit
    # would show in the poses. Each edit the coverage clears must give the very same run.
    def run(p, coverage=False):
        w = FakeWorld(x=x, y=0.25, limit=30)
        cfg = InterpreterConfig(mode=mode, coverage=coverage, while_cap=3)
        return w.poses, run_program(p, w, cfg)

    program = canonical(program)
    poses, base = run(program, coverage=True)
    plain_poses, plain = run(program)  # recording where it went changes nothing of the run
    assert plain_poses == poses and (plain.end, plain.steps) == (base.end, base.steps)
    cleared = 0
    edits = insertion_edits(program, WIDE) + pruning_edits(program, WIDE)
    edits += deletion_edits(program, WIDE)
    for edited, edit in edits:
        if unchanged(edit, base.coverage):
            cleared += 1
            other_poses, other = run(edited, coverage=True)
            assert other_poses == poses and other.end == base.end, (to_line(edited), edit)
            if isinstance(edit, Unwrap):  # a pruning's coverage is the program's, renumbered
                mine, theirs = carried(base.coverage, edit, program), other.coverage
                assert (mine.blocks, mine.ifs, mine.whiles) == (
                    theirs.blocks,
                    theirs.ifs,
                    theirs.whiles,
                ), (to_line(edited), edit)
                assert mine.evals >= theirs.evals
    assert cleared <= len(edits)


def test_a_guard_is_cleared_where_its_condition_never_held_and_only_there():
    r = run_program(
        parse("MOVE 0.1; IF NEAR_GOAL 0.2 { TURN 0.5 } ELSE { MOVE 0.1 }"),
        FakeWorld(),
        InterpreterConfig(coverage=True),
    )
    cov = r.coverage
    entries, lo, hi = cov.blocks[()]
    assert entries == 1 and cov.ifs[((), 1)] == [0, 1]  # the IF ran once, its test failed
    assert ((1, "then"),) not in cov.blocks and cov.blocks[((1, "orelse"),)][0] == 1
    far = Cond(Tok.NEAR_GOAL, 0.2, 0)  # the goal is ~0.99 away at the top of the body
    assert unchanged(Guard((), far), cov)
    assert not unchanged(Guard((), Cond(Tok.NEAR_GOAL, 0.2, 1)), cov)  # NOT held there
    assert unchanged(Guard(((1, "then"),), Cond(Tok.NEAR_GOAL, 2.0, 0)), cov)  # never run
    assert unchanged(Unwrap((), 1, "orelse"), cov)  # the THEN branch never ran
    assert not unchanged(Unwrap((), 1, "then"), cov)


def test_copied_episodes_score_as_if_run_and_are_not_run():
    fit = FitnessConfig(per_corner=3, seed=1)
    pairs = training_starts(LAYOUT, LAYOUT.goals[:2], fit)
    base = canonical(parse((EXAMPLES / "two_rules.prog").read_text()))
    made = insertion_edits(base, WIDE) + pruning_edits(base, WIDE) + deletion_edits(base, WIDE)
    assert any(isinstance(e, Drop) for _, e in made)
    cands = [p for p, _ in made]
    with FitnessPool(pairs, fit, workers=1) as fresh, FitnessPool(pairs, fit, workers=1) as pool:
        same = _same(pool, base, [e for _, e in made])
        before = pool.evaluations
        assert pool.score(cands, same=same) == fresh.score(cands)
        copied = sum(int(m.sum()) for _, m in same)
        assert copied > 0 and pool.evaluations - before == fresh.evaluations - copied
