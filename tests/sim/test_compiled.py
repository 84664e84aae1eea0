"""The compiled episode loop against the Python interpreter on the closed-form physics: the same
return (to the bit), success and primitives, under every interpreter rule and budget."""

from __future__ import annotations

import numpy as np
import pytest

from leaps_mj.dsl.ast import Action, Program
from leaps_mj.dsl.interpreter import InterpreterConfig, run_program
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim import starts
from leaps_mj.sim.compiled import arena_of, compile_program, run_episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.geometry import Box
from leaps_mj.sim.kinematic import KinematicWorld
from leaps_mj.sim.variants import build_arena


def _episodes(env: ArenaEnv, n: int, rng: np.random.Generator):
    goals = [env.layout.goals[int(rng.integers(len(env.layout.goals)))] for _ in range(n)]
    return np.array(goals), np.array([starts.sample_start(rng, g, env.layout) for g in goals])


def _python(program, env, goals, sts, cfg):
    world = KinematicWorld(env)
    out = []
    for g, s in zip(goals, sts, strict=True):
        world.reset(tuple(g.tolist()), tuple(s.tolist()))
        run_program(program, world, cfg)
        out.append((world.ret, world.success, world.steps))
    return out


def _compiled(program, env, goals, sts, cfg):
    rets, wins, steps = run_episodes(compile_program(program), arena_of(env), goals, sts, cfg)
    return list(zip(rets.tolist(), wins.tolist(), steps.tolist(), strict=True))


@pytest.mark.parametrize("mode", ["once", "cyclic"])
@pytest.mark.parametrize("extra", [False, True], ids=["base", "three boxes"])
def test_random_programs_give_the_interpreters_episodes_to_the_bit(mode, extra):
    boxes = (Box(0.2, 0.75, 0.05, 0.08), Box(0.8, 0.25, 0.1, 0.04)) if extra else ()
    env = ArenaEnv(obs_mode="vector", arena=build_arena(extra_obstacles=boxes) if extra else None)
    rng = np.random.default_rng(3 + extra)
    sampler = ProgramSampler(SamplerConfig())
    cfg = InterpreterConfig(mode=mode)
    goals, sts = _episodes(env, 12, rng)
    seen = set()
    for _ in range(60):
        program = sampler.sample(rng)
        want = _python(program, env, goals, sts, cfg)
        assert _compiled(program, env, goals, sts, cfg) == want  # exact floats, not approx
        seen |= {(w, s >= env.config.max_steps) for _, w, s in want}
    assert {(True, False), (False, True), (False, False)} <= seen  # goals, time-outs, the rest


@pytest.mark.parametrize(
    "text",
    [
        "",  # no primitive at all: cyclic mode ends on the first pass
        "IF NEAR_GOAL 0.1 { MOVE 0.2 }",  # a pass that may run nothing
        "WHILE NOT NEAR_GOAL 0.2 DO { WHILE NOT FACING_GOAL 0.3 DO { TURN 0.4 } MOVE 0.2 }",
        "WHILE NOT NEAR_GOAL 0.1 DO { IF NEAR_OBSTACLE 0.1 { TURN 1 } ELSE { IF NOT NOT "
        "NEAR_BORDER 0.12 { TURN -0.7; MOVE 0.1 } ELSE { MOVE 0.3 } } }",
        "WHILE NOT NEAR_GOAL 0.1 DO { IF NEAR_BORDER 0.08 { MOVE 0.1 } }",  # loops, no step
        "clipped",  # parameters outside the arena's ranges (a hand-made tree: parse refuses them)
    ],
)
@pytest.mark.parametrize(
    "cfg",
    [
        InterpreterConfig(mode="cyclic"),
        InterpreterConfig(mode="once"),
        InterpreterConfig(mode="cyclic", while_cap=2, max_steps=7, max_evals=30),
        InterpreterConfig(mode="cyclic", while_cap=1, max_steps=50, max_evals=5),
    ],
    ids=["cyclic", "once", "tight budgets", "tiny eval budget"],
)
def test_interpreter_rules_and_budgets_are_the_interpreters(text, cfg):
    env = ArenaEnv(obs_mode="vector")
    goals, sts = _episodes(env, 16, np.random.default_rng(11))
    program = (
        Program((Action(Tok.TURN, 3.0), Action(Tok.MOVE, 0.9), Action(Tok.MOVE, -1.0)))
        if text == "clipped"
        else parse(text)
    )
    assert _compiled(program, env, goals, sts, cfg) == _python(program, env, goals, sts, cfg)


def test_explanations_and_coverage_are_refused():
    env = ArenaEnv(obs_mode="vector")
    goals, sts = _episodes(env, 1, np.random.default_rng(0))
    code = compile_program(parse("MOVE 0.1"))
    for cfg in (InterpreterConfig(explain=True), InterpreterConfig(coverage=True)):
        with pytest.raises(ValueError, match="explanation or coverage"):
            run_episodes(code, arena_of(env), goals, sts, cfg)
