"""Rerun recordings read back with the SDK's reader and hold the logged entities."""

from __future__ import annotations

import math

import pytest
from rerun.chunk import RrdReader

from leaps_mj.dsl.parser import parse
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout
from leaps_mj.viz.rerun_log import write_rrd


@pytest.fixture(scope="module")
def trajs():
    env = ArenaEnv(obs_mode="vector")
    prog = parse(
        "WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.4 { MOVE 0.15 } ELSE { TURN 0.4 } }"
    )
    return [rollout(prog, env, seed=s, explain=True, mode="cyclic") for s in (2, 3)], env.layout


def _entities(path):
    store = RrdReader(str(path)).stream().collect()
    chunks = list(store.stream())
    return chunks, {str(c.entity_path) for c in chunks}


def test_rrd_holds_arena_agent_trail_rewards_and_statements(trajs, tmp_path):
    ts, layout = trajs
    path = write_rrd(ts, tmp_path / "run.rrd", layout)
    chunks, entities = _entities(path)
    for e in ("/arena/walls", "/arena/obstacles", "/arena/goals"):
        assert e in entities
    for n in (0, 1):
        for leaf in (
            "agent",
            "heading",
            "trail",
            "return",
            "statement",
            "events",
            "program",
            "reward/potential",
            "reward/goal",
            "reward/idle",
        ):
            assert f"/episode_{n}/{leaf}" in entities
    rows = {str(c.entity_path): c.num_rows for c in chunks if not c.is_static}
    assert sum(n for e, n in rows.items() if e == "/episode_0/agent") == ts[0].steps + 1
    statements = [c for c in chunks if str(c.entity_path) == "/episode_0/statement"]
    batch = statements[0].to_record_batch()
    text_col = [n for n in batch.schema.names if n.endswith("TextLog:text")][0]
    first = batch.column(text_col).to_pylist()[0]
    first = first[0] if isinstance(first, list) else first
    assert first.startswith("step 1: ") and "because NOT NEAR_GOAL 0.200" in first
    assert not list(tmp_path.glob(".*tmp"))


def _column(chunks, entity: str, suffix: str) -> list:
    out = []
    for c in chunks:
        if str(c.entity_path) == entity:
            batch = c.to_record_batch()
            name = [n for n in batch.schema.names if n.endswith(suffix)][0]
            out += batch.column(name).to_pylist()
    return out


def test_rrd_holds_the_probes_rays_and_their_readings_at_every_step(trajs, tmp_path):
    """Each step draws the three rays from the agent to what each rangefinder met, labelled with
    the reading, and logs the readings as scalars; they are the trajectory's sensor readings."""
    ts, layout = trajs
    chunks, entities = _entities(write_rrd(ts, tmp_path / "run.rrd", layout))
    assert {"/episode_0/rays", "/episode_0/ray_ahead", "/episode_0/ray_left"} <= entities
    t = ts[0]
    assert t.rays.shape == (t.steps + 1, 3)
    strips = _column(chunks, "/episode_0/rays", "LineStrips2D:strips")
    labels = _column(chunks, "/episode_0/rays", "LineStrips2D:labels")
    assert len(strips) == t.steps + 1
    for i in (0, t.steps):
        x, y, th = t.poses[i]
        for k, (name, strip, label) in enumerate(
            zip(("ahead", "left", "right"), strips[i], labels[i], strict=True)
        ):
            (x0, y0), (x1, y1) = strip
            assert (x0, y0) == pytest.approx((x, y), abs=1e-6)
            assert math.hypot(x1 - x0, y1 - y0) == pytest.approx(t.rays[i, k], abs=1e-5)
            assert label == f"{name} {t.rays[i, k]:.3f}"
            assert t.rays[i, k] == pytest.approx(layout.probe_distance(x, y, th, k), abs=1e-9)
    ahead = [
        v[0] if isinstance(v, list) else v
        for v in _column(chunks, "/episode_0/ray_ahead", "Scalars:scalars")
    ]
    assert ahead == pytest.approx(list(t.rays[:, 0]))
