"""The hill climb's neighbours: grammar programs within the token budget, probes drawn at the
configured rate (the program-space stages take them before the models are retrained)."""

from __future__ import annotations

import numpy as np
import pytest

from leaps_mj.dsl.ast import walk
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_line
from leaps_mj.dsl.tokens import PROBES
from leaps_mj.search.mutate import MutationConfig, Mutator

START = parse("WHILE NOT NEAR_GOAL 0.2 DO { IF NEAR_OBSTACLE 0.1 { TURN 1 } MOVE 0.2 }")


def _neighbours(config: MutationConfig, n: int = 600) -> list:
    rng = np.random.default_rng(0)
    mutator = Mutator(config)
    return [mutator.neighbour(START, rng) for _ in range(n)]


def _has_probe(program) -> bool:
    return any(t in PROBES for t in program.to_tokens().ids.tolist())


def test_neighbours_use_the_probes_and_stay_programs():
    out = _neighbours(MutationConfig())
    for p in out:
        assert parse(to_line(p)) == p
        assert 0 < len(p) <= 64
    with_probe = sum(_has_probe(p) for p in out) / len(out)
    assert 0.05 < with_probe < 0.5  # an edit that draws a condition draws a probe 3/7 of the time
    kinds = {s.cond.kind for p in out for s in walk(p.body) if hasattr(s, "cond")}
    assert set(PROBES) <= kinds


def test_probe_rate_zero_keeps_the_four_conditions():
    assert not any(_has_probe(p) for p in _neighbours(MutationConfig(probe_rate=0.0)))
    with pytest.raises(ValueError, match="probe_rate must be in"):
        MutationConfig(probe_rate=1.5)
