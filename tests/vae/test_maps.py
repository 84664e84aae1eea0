"""The torch parameter maps are the DSL's maps (built from its constants and agreeing with them)."""

from __future__ import annotations

import numpy as np
import torch

from leaps_mj.dsl.tokens import PARAM_RANGES, Tok, to_bounded_array
from leaps_mj.vae.data import raw_to_unit, to_bounded, unit_to_value, value_to_unit


def test_torch_map_agrees_with_the_dsl_scalar_and_array_maps() -> None:
    rng = np.random.default_rng(0)
    ids = rng.integers(0, len(Tok), size=2000)
    raw = rng.normal(0.0, 3.0, size=2000).astype(np.float32)
    got = to_bounded(torch.from_numpy(ids), torch.from_numpy(raw)).numpy()
    np.testing.assert_allclose(got, to_bounded_array(ids, raw), atol=2e-6)
    for i, r, g in zip(ids, raw, got, strict=True):
        tok = Tok(int(i))
        want = PARAM_RANGES[tok].to_bounded(float(r)) if tok in PARAM_RANGES else 0.0
        assert abs(g - want) < 2e-6, (tok, r)


def test_unit_maps_invert_and_match_to_raw() -> None:
    for tok, r in PARAM_RANGES.items():
        values = torch.linspace(r.lo + 1e-3, r.hi - 1e-3, 50)
        ids = torch.full((50,), int(tok))
        unit = value_to_unit(ids, values)
        assert (unit > 0).all() and (unit < 1).all()
        torch.testing.assert_close(unit_to_value(ids, unit), values)
        raw = torch.tensor([r.to_raw(float(v)) for v in values])
        torch.testing.assert_close(raw_to_unit(ids, raw), unit, atol=1e-5, rtol=0)


def test_tokens_without_a_parameter_map_to_zero() -> None:
    ids = torch.tensor([int(t) for t in Tok if t not in PARAM_RANGES])
    raw = torch.randn(len(ids))
    assert (to_bounded(ids, raw) == 0).all()
    assert (value_to_unit(ids, raw) == 0).all()
