"""Parameter ranges and the raw<->bounded maps."""

from __future__ import annotations

import numpy as np
import pytest

from leaps_mj.dsl.tokens import PARAM_RANGES, Tok, to_bounded, to_bounded_array, to_raw


@pytest.mark.parametrize("tok", sorted(PARAM_RANGES))
def test_maps_stay_inside_the_range_and_invert(tok):
    rng = PARAM_RANGES[tok]
    raws = np.linspace(-30, 30, 241)
    values = [to_bounded(tok, r) for r in raws]
    assert all(rng.lo <= v <= rng.hi for v in values)
    assert np.all(np.diff(values) >= 0)  # monotone
    for v in np.linspace(rng.lo, rng.hi, 11)[1:-1]:
        assert to_bounded(tok, to_raw(tok, v)) == pytest.approx(v, abs=1e-9)
    assert to_bounded(tok, 0.0) == pytest.approx((rng.lo + rng.hi) / 2)


def test_spec_ranges():
    assert (PARAM_RANGES[Tok.MOVE].lo, PARAM_RANGES[Tok.MOVE].hi) == (0.05, 0.35)
    assert PARAM_RANGES[Tok.TURN].squash == "tanh"
    assert (PARAM_RANGES[Tok.FACING_GOAL].lo, PARAM_RANGES[Tok.FACING_GOAL].hi) == (0.3, 1.2)
    assert (PARAM_RANGES[Tok.NEAR_OBSTACLE].lo, PARAM_RANGES[Tok.NEAR_BORDER].hi) == (0.08, 0.25)


def test_array_map_agrees_with_the_scalar_map():
    ids = np.array([t for t in Tok], np.int64).repeat(5)
    raw = np.tile(np.array([-3.0, -0.5, 0.0, 0.7, 4.0]), len(Tok))
    out = to_bounded_array(ids, raw)
    for i, r, v in zip(ids, raw, out, strict=True):
        expected = to_bounded(Tok(i), r) if Tok(i) in PARAM_RANGES else 0.0
        assert v == pytest.approx(expected, abs=1e-6)
