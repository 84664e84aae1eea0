"""The program sampler: determinism, validity, limits, and the length spread the VAE needs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from leaps_mj.dsl.ast import Action, If, depth, walk
from leaps_mj.dsl.dataset import DatasetConfig, read_split, write_dataset
from leaps_mj.dsl.parser import parse, parse_tokens
from leaps_mj.dsl.printer import to_line
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import MODEL_TOKENS, PARAM_RANGES, PROBES, VOCAB_SIZE


def _draw(n: int, seed: int, config: SamplerConfig | None = None):
    sampler = ProgramSampler(config)
    rng = np.random.default_rng(seed)
    return [sampler.sample(rng) for _ in range(n)]


def test_same_seed_same_programs() -> None:
    assert _draw(30, 7) == _draw(30, 7)
    assert _draw(30, 7) != _draw(30, 8)


def test_every_sample_parses_strictly_and_prints_exactly() -> None:
    config = SamplerConfig()
    for p in _draw(300, 0, config):
        seq = p.to_tokens()
        # The token form holds float32 parameters: equal up to the printed precision.
        assert to_line(parse_tokens(seq.ids, seq.params)) == to_line(p)
        assert parse(to_line(p)) == p  # parameters sit on the printed 3-decimal grid
        assert config.min_tokens <= len(p) <= config.max_tokens
        assert depth(p.body) <= config.max_depth
        for s in walk(p.body):
            for tok, value in _params(s):
                r = PARAM_RANGES[tok]
                assert r.lo <= value <= r.hi


def _params(s):
    if hasattr(s, "param"):
        yield s.kind, s.param
    if hasattr(s, "cond"):
        yield s.cond.kind, s.cond.threshold


def test_lengths_cover_the_range_with_nesting() -> None:
    """Not mostly short programs: every quarter of [10, 64] is well represented, and nested."""
    programs = _draw(800, 1)
    lengths = np.array([len(p) for p in programs])
    counts = np.histogram(lengths, bins=[10, 24, 37, 51, 65])[0]
    assert (counts > 0.15 * len(programs)).all(), counts
    long_ = [p for p in programs if len(p) >= 40]
    assert np.mean([depth(p.body) >= 2 for p in long_]) > 0.5
    kinds = {type(s).__name__ for p in programs for s in walk(p.body)}
    assert kinds == {"Action", "While", "If"}
    assert any(s.orelse is not None for p in programs for s in walk(p.body) if hasattr(s, "orelse"))
    assert any(s.cond.nots > 0 for p in programs for s in walk(p.body) if hasattr(s, "cond"))


def test_limits_are_respected() -> None:
    config = SamplerConfig(min_tokens=3, max_tokens=12, max_depth=1)
    for p in _draw(200, 2, config):
        assert 3 <= len(p) <= 12 and depth(p.body) <= 1


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="min_tokens"):
        SamplerConfig(min_tokens=70)
    with pytest.raises(ValueError, match="p_not"):
        SamplerConfig(p_not=1.0)


def _rules(body) -> tuple[int, list[int]]:
    """Guarded rules and leaf sizes of a decision list; AssertionError if it is not one."""
    rules, leaves = 0, []
    while len(body) == 1 and isinstance(body[0], If):
        s = body[0]
        assert s.orelse is not None and all(isinstance(a, Action) for a in s.then)
        rules, leaves, body = rules + 1, [*leaves, len(s.then)], s.orelse
    assert all(isinstance(a, Action) for a in body)
    return rules, [*leaves, len(body)]


def test_decision_lists_are_if_else_chains_within_their_ranges() -> None:
    config = SamplerConfig(shape="decision-list")
    programs = _draw(400, 0, config)
    assert programs == _draw(400, 0, config)
    shapes = [_rules(p.body) for p in programs]
    assert {r for r, _ in shapes} == set(range(1, 6))
    assert {n for _, leaves in shapes for n in leaves} == {1, 2, 3}
    assert all(len(p) <= config.longest_decision_list <= config.max_tokens for p in programs)
    assert max(len(p) for p in programs) > 30
    nots = [s.cond.nots for p in programs for s in walk(p.body) if isinstance(s, If)]
    assert set(nots) == {0, 1} and 0.4 < np.mean(nots) < 0.6
    for p in programs:
        assert parse(to_line(p)) == p
        for s in walk(p.body):
            for tok, value in _params(s):
                assert PARAM_RANGES[tok].lo <= value <= PARAM_RANGES[tok].hi
    with pytest.raises(ValueError, match="max_tokens"):
        SamplerConfig(shape="decision-list", rules_max=8)
    with pytest.raises(ValueError, match="shape"):
        SamplerConfig(shape="tree")


def test_dataset_is_reproducible_unique_and_split(tmp_path) -> None:
    config = DatasetConfig(n=200, seed=3)
    a, b = tmp_path / "a", tmp_path / "b"
    stats = write_dataset(a, config)
    write_dataset(b, config)
    for name in ("train.txt", "val.txt", "test.txt", "stats.json", "config.json"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    splits = {s: read_split(a, s) for s in ("train", "val", "test")}
    assert [len(v) for v in splits.values()] == [180, 10, 10]
    texts = [to_line(p) for v in splits.values() for p in v]
    assert len(set(texts)) == 200
    assert stats["all"]["programs"] == 200
    meta = json.loads((a / "config.json").read_text())
    assert meta["config"]["seed"] == 3 and meta["schema_version"] == 1
    assert sum(stats["all"]["length_histogram"].values()) == 200
    assert set(stats["all"]["token_frequencies"]) == {t.name for t in MODEL_TOKENS} - {"PAD", "EOS"}


def test_read_split_names_the_bad_line(tmp_path) -> None:
    (tmp_path / "val.txt").write_text("MOVE 0.100\nMOVE 9.000\n")
    with pytest.raises(ValueError, match=r"val.txt:2:"):
        read_split(tmp_path, "val")


def test_a_model_reading_the_four_conditions_refuses_a_probe_line(tmp_path) -> None:
    (tmp_path / "train.txt").write_text("MOVE 0.100\nIF BLOCKED_LEFT 0.2 { TURN 0.5 }\n")
    assert len(read_split(tmp_path, "train")) == 2  # the language reads it
    with pytest.raises(ValueError, match=r"train.txt:2: BLOCKED_LEFT is not in the model's vocab"):
        read_split(tmp_path, "train", vocab_size=VOCAB_SIZE)


def test_probe_rate_draws_the_probes_and_the_default_none() -> None:
    rng = np.random.default_rng(0)
    plain = [ProgramSampler(SamplerConfig()).sample(rng) for _ in range(50)]
    assert all(int(t) < VOCAB_SIZE for p in plain for t in p.to_tokens().ids)
    rng = np.random.default_rng(0)
    probing = [ProgramSampler(SamplerConfig(probe_rate=3 / 7)).sample(rng) for _ in range(200)]
    conds = [s.cond.kind for p in probing for s in walk(p.body) if hasattr(s, "cond")]
    share = sum(k in PROBES for k in conds) / len(conds)
    assert share == pytest.approx(3 / 7, abs=0.08)
