"""Programs <-> padded token tensors, and the torch versions of the DSL's parameter maps."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import ParseError, parse_lenient, parse_tokens
from leaps_mj.dsl.tokens import HAS_PARAM, PARAM_HI, PARAM_IS_TANH, PARAM_LO, VOCAB_SIZE, Tok

# Torch copies of the per-token constants of leaps_mj.dsl.tokens (the one place they are defined).
T_PARAM_LO = torch.from_numpy(PARAM_LO.copy())  # (V,) float32
T_PARAM_SPAN = torch.from_numpy((PARAM_HI - PARAM_LO).astype(np.float32))  # (V,)
T_HAS_PARAM = torch.from_numpy(HAS_PARAM.copy())  # (V,) bool
# tanh(x) = 2 sigmoid(2x) - 1: on TURN's range [-1, 1] the tanh map is the sigmoid map of 2x.
T_RAW_SCALE = torch.from_numpy(np.where(PARAM_IS_TANH, 2.0, 1.0).astype(np.float32))  # (V,)


def raw_to_unit(ids: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
    """Raw network outputs -> position in the token's range, in (0, 1); 0 for tokens without one."""
    unit = torch.sigmoid(raw * T_RAW_SCALE.to(raw.device)[ids])
    return torch.where(T_HAS_PARAM.to(raw.device)[ids], unit, torch.zeros_like(unit))


def unit_to_value(ids: torch.Tensor, unit: torch.Tensor) -> torch.Tensor:
    """Position in the range -> physical value (lo + (hi - lo) * unit); 0 without a parameter."""
    dev = unit.device
    return T_PARAM_LO.to(dev)[ids] + T_PARAM_SPAN.to(dev)[ids] * unit


def value_to_unit(ids: torch.Tensor, value: torch.Tensor) -> torch.Tensor:
    """Physical value -> position in the token's range (0 for tokens without a parameter)."""
    dev = value.device
    span = T_PARAM_SPAN.to(dev)[ids]
    unit = (value - T_PARAM_LO.to(dev)[ids]) / torch.where(span > 0, span, torch.ones_like(span))
    return torch.where(T_HAS_PARAM.to(dev)[ids], unit, torch.zeros_like(unit))


def to_bounded(ids: torch.Tensor, raw: torch.Tensor) -> torch.Tensor:
    """The DSL's raw -> bounded map (MOVE sigmoid, TURN tanh, thresholds bounded sigmoid)."""
    return unit_to_value(ids, raw_to_unit(ids, raw))


class TokenBatch(NamedTuple):
    """Programs as padded tensors: the tokens, then EOS, then PAD."""

    ids: torch.Tensor  # int64 (B, T)
    params: torch.Tensor  # float32 (B, T), physical units, 0 where a token has none
    lengths: torch.Tensor  # int64 (B,), tokens including the EOS


def encode_programs(programs: Sequence[Program], max_tokens: int) -> TokenBatch:
    """Token tensors of programs, padded to the longest (+ EOS); raises ValueError if one is
    too long or uses a token the VAE's vocabulary does not hold (a probe)."""
    seqs = [p.to_tokens() for p in programs]
    return encode_token_seqs([s.ids for s in seqs], [s.params for s in seqs], max_tokens)


def encode_token_seqs(
    ids: Sequence[np.ndarray], params: Sequence[np.ndarray], max_tokens: int
) -> TokenBatch:
    """Like :func:`encode_programs` from token arrays (no EOS in them)."""
    lengths = np.array([len(s) for s in ids], np.int64)
    for i, s in enumerate(ids):
        if len(s) and int(np.max(s)) >= VOCAB_SIZE:
            name = Tok(int(np.max(s))).name
            raise ValueError(f"program {i} uses {name}, which the VAE's vocabulary does not hold")
    if len(lengths) and lengths.max() > max_tokens:
        i = int(lengths.argmax())
        raise ValueError(f"program {i} has {lengths[i]} tokens, more than max_tokens={max_tokens}")
    width = int(lengths.max(initial=0)) + 1
    out_ids = np.zeros((len(ids), width), np.int64)  # PAD = 0
    out_params = np.zeros((len(ids), width), np.float32)
    for b, (s, p) in enumerate(zip(ids, params, strict=True)):
        out_ids[b, : len(s)] = s
        out_ids[b, len(s)] = Tok.EOS
        out_params[b, : len(s)] = p
    return TokenBatch(
        torch.from_numpy(out_ids), torch.from_numpy(out_params), torch.from_numpy(lengths + 1)
    )


def trim(batch: TokenBatch) -> TokenBatch:
    """Drops the all-PAD columns past the longest sequence of the batch."""
    width = int(batch.lengths.max())
    return TokenBatch(batch.ids[:, :width], batch.params[:, :width], batch.lengths)


def index(batch: TokenBatch, rows: torch.Tensor | np.ndarray) -> TokenBatch:
    """A sub-batch (trimmed)."""
    rows = torch.as_tensor(rows)
    return trim(TokenBatch(batch.ids[rows], batch.params[rows], batch.lengths[rows]))


class Decoded(NamedTuple):
    """Raw decoder output for a batch."""

    ids: np.ndarray  # int64 (B, T): tokens, EOS, PAD (unmasked decodes may lack the EOS)
    params: np.ndarray  # float32 (B, T): physical values


def to_programs(decoded: Decoded, strict: bool = True) -> list[Program]:
    """Programs from decoded tokens: strict parse (masked decodes) or lenient (never fails)."""
    out = []
    # Python lists: the parsers read element by element, and numpy scalars are slow at that.
    for ids, params in zip(decoded.ids.tolist(), decoded.params.tolist(), strict=True):
        if strict:
            out.append(parse_tokens(ids, params))
        else:
            out.append(parse_lenient(ids, params).program)
    return out


def strictly_valid(decoded: Decoded) -> np.ndarray:
    """bool (B,): each row parses with the strict token parser (an EOS is required)."""
    ok = np.zeros(len(decoded.ids), bool)
    for b, (ids, params) in enumerate(zip(decoded.ids, decoded.params, strict=True)):
        if Tok.EOS not in ids:
            continue
        try:
            parse_tokens(ids, params)
        except ParseError:
            continue
        ok[b] = True
    return ok
