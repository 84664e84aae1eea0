"""Every program written before the probes came into the language still reads, prints and runs
exactly as it did: the texts and episodes in data/runs_before_probes.json were made by
:func:`runs` at commit 6f7b7da, before BLOCKED_AHEAD/LEFT/RIGHT and the rangefinders (the files
of examples/ and docs/experiments/programs/ then). MuJoCo's episodes and the compiled ones
must come out the same to the bit: the sensors and sites the probes added read, never push."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from leaps_mj.dsl.interpreter import InterpreterConfig
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.search.evaluate import EvalConfig, corner_starts
from leaps_mj.sim.compiled import arena_of, compile_program, run_episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout

DATA = Path(__file__).parent / "data" / "runs_before_probes.json"
BEFORE = json.loads(DATA.read_text())


def runs(text: str) -> dict:
    """What a program prints and does: its canonical text; 2 MuJoCo episodes a corner (final
    pose, return, primitives, outcome); and 16 compiled episodes a corner (return, success,
    primitives), in cyclic mode."""
    program = parse(text)
    env = ArenaEnv(obs_mode="vector")
    pairs = corner_starts(env.layout, EvalConfig(per_corner=2, seed=11, mode="cyclic"))
    mujoco = []
    for goal, start in pairs:
        t = rollout(program, env, goal=goal, start=start, mode="cyclic")
        mujoco.append([list(t.final), t.episode_return, t.steps, t.outcome])
    pairs = corner_starts(env.layout, EvalConfig(per_corner=16, seed=12, mode="cyclic"))
    goals = np.array([g for g, _ in pairs])
    starts = np.array([s for _, s in pairs])
    rets, wins, prims = run_episodes(
        compile_program(program), arena_of(env), goals, starts, InterpreterConfig(mode="cyclic")
    )
    compiled = [list(r) for r in zip(rets.tolist(), wins.tolist(), prims.tolist(), strict=True)]
    return {"text": to_text(program), "mujoco": mujoco, "compiled": compiled}


def test_the_record_covers_the_programs_of_that_time():
    assert len(BEFORE) >= 20
    assert {"examples/seek_goal.prog", "examples/follow_walls.prog"} <= set(BEFORE)


@pytest.mark.parametrize("name", sorted(BEFORE))
def test_a_program_written_before_the_probes_runs_as_it_did(name):
    before = BEFORE[name]
    assert runs(before["source"]) == {k: before[k] for k in ("text", "mujoco", "compiled")}
