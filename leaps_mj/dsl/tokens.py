"""The DSL's vocabulary, parameter ranges and the raw<->bounded parameter maps (defined once)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

# The VAE's vocabulary (MODEL_TOKENS): bump whenever it, its order or one of its parameter
# ranges changes. Checkpoints record it.
VOCAB_VERSION = 1


class Tok(IntEnum):
    """Token ids. The order is part of the vocabulary version."""

    PAD = 0
    EOS = 1
    MOVE = 2
    TURN = 3
    NEAR_GOAL = 4
    FACING_GOAL = 5
    NEAR_OBSTACLE = 6
    NEAR_BORDER = 7
    WHILE = 8
    IF = 9
    ELSE = 10
    DO = 11
    NOT = 12
    END = 13
    BLOCKED_AHEAD = 14
    BLOCKED_LEFT = 15
    BLOCKED_RIGHT = 16


ACTIONS: frozenset[Tok] = frozenset({Tok.MOVE, Tok.TURN})
PROBES: tuple[Tok, ...] = (Tok.BLOCKED_AHEAD, Tok.BLOCKED_LEFT, Tok.BLOCKED_RIGHT)
"""The egocentric probes, in the order of the arena's rangefinders (ahead, left, right): true
when the distance from the agent's centre along its ray to the first surface is below p."""
READINGS: tuple[Tok, ...] = (Tok.NEAR_GOAL, Tok.FACING_GOAL, Tok.NEAR_OBSTACLE, Tok.NEAR_BORDER)
"""The reference's four conditions: distances and an angle, never a direction."""
CONDITIONS: frozenset[Tok] = frozenset(READINGS + PROBES)
PARAMETERISED: frozenset[Tok] = ACTIONS | CONDITIONS
SPECIALS: frozenset[Tok] = frozenset({Tok.PAD, Tok.EOS})

MODEL_TOKENS: tuple[Tok, ...] = tuple(t for t in Tok if t not in PROBES)
"""The tokens the VAE encodes and decodes (vocabulary version 1): the language without the
probes, which come after every one of them, so a model's token ids are the language's."""
VOCAB_SIZE = len(MODEL_TOKENS)
"""Token ids of the VAE's vocabulary (ids 0 .. VOCAB_SIZE - 1)."""
LANGUAGE_SIZE = len(Tok)
"""Token ids of the language (the grammar's tables)."""
assert tuple(Tok)[:VOCAB_SIZE] == MODEL_TOKENS


@dataclass(frozen=True)
class ParamRange:
    """Closed range of a token's parameter and the map from an unbounded raw value into it.

    Attributes:
        lo: Smallest allowed value (physical units).
        hi: Largest allowed value.
        squash: ``"sigmoid"`` (lo + (hi - lo) * sigmoid(raw)) or ``"tanh"`` (tanh(raw), only for
            the symmetric range [-1, 1]).
        unit: Unit shown to people (``"m"``-like arena units or ``"rad"``).
        quantity: What the condition measures, for explanations (``"distance"``, ``"angle"``).
    """

    lo: float
    hi: float
    squash: str = "sigmoid"
    unit: str = ""
    quantity: str = ""

    def contains(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def to_bounded(self, raw: float) -> float:
        """Maps an unbounded raw value (a network output) into the open range (lo, hi)."""
        if self.squash == "tanh":
            return math.tanh(raw)
        return self.lo + (self.hi - self.lo) * _sigmoid(raw)

    def to_raw(self, value: float, eps: float = 1e-6) -> float:
        """Inverse of :meth:`to_bounded`; values at or past the bounds are pulled in by ``eps``."""
        if self.squash == "tanh":
            return math.atanh(min(max(value, -1.0 + eps), 1.0 - eps))
        u = (value - self.lo) / (self.hi - self.lo)
        u = min(max(u, eps), 1.0 - eps)
        return math.log(u / (1.0 - u))


def _sigmoid(x: float) -> float:
    if x >= 0:
        return 1.0 / (1.0 + math.exp(-x))
    e = math.exp(x)
    return e / (1.0 + e)


PROBE_LO, PROBE_HI = 0.05, 0.40
"""The probes' range of p (arena units): see docs/dsl.md for the measurement behind it."""

PARAM_RANGES: dict[Tok, ParamRange] = {
    Tok.MOVE: ParamRange(0.05, 0.35, "sigmoid", "", "distance"),
    Tok.TURN: ParamRange(-1.0, 1.0, "tanh", "rad", "angle"),
    Tok.NEAR_GOAL: ParamRange(0.10, 0.45, "sigmoid", "", "distance"),
    Tok.FACING_GOAL: ParamRange(0.30, 1.20, "sigmoid", "rad", "angle"),
    Tok.NEAR_OBSTACLE: ParamRange(0.08, 0.30, "sigmoid", "", "distance"),
    Tok.NEAR_BORDER: ParamRange(0.08, 0.25, "sigmoid", "", "distance"),
    Tok.BLOCKED_AHEAD: ParamRange(PROBE_LO, PROBE_HI, "sigmoid", "", "ray"),
    Tok.BLOCKED_LEFT: ParamRange(PROBE_LO, PROBE_HI, "sigmoid", "", "ray"),
    Tok.BLOCKED_RIGHT: ParamRange(PROBE_LO, PROBE_HI, "sigmoid", "", "ray"),
}

# Per-token arrays (indexed by token id) so models can map whole batches at once. Tokens
# without a parameter get lo = hi = 0 and the sigmoid kind; their parameter is always 0.
PARAM_LO = np.array([PARAM_RANGES[t].lo if t in PARAM_RANGES else 0.0 for t in Tok], np.float32)
PARAM_HI = np.array([PARAM_RANGES[t].hi if t in PARAM_RANGES else 0.0 for t in Tok], np.float32)
PARAM_IS_TANH = np.array([t in PARAM_RANGES and PARAM_RANGES[t].squash == "tanh" for t in Tok])
HAS_PARAM = np.array([t in PARAM_RANGES for t in Tok])


def to_bounded(tok: Tok, raw: float) -> float:
    """Maps a raw network output for ``tok`` into its physical range (MOVE, TURN, thresholds)."""
    return PARAM_RANGES[tok].to_bounded(raw)


def to_raw(tok: Tok, value: float) -> float:
    """Inverse of :func:`to_bounded`."""
    return PARAM_RANGES[tok].to_raw(value)


def to_bounded_array(ids: np.ndarray, raw: np.ndarray) -> np.ndarray:
    """Vectorised :func:`to_bounded` over token ids; tokens without a parameter give 0."""
    sig = 1.0 / (1.0 + np.exp(-raw))
    out = np.where(
        PARAM_IS_TANH[ids], np.tanh(raw), PARAM_LO[ids] + (PARAM_HI - PARAM_LO)[ids] * sig
    )
    return np.where(HAS_PARAM[ids], out, 0.0).astype(np.float32)
