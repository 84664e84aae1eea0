"""The token grammar as a small state machine: which tokens may follow a prefix (decoding mask).

The strict token grammar (see :mod:`leaps_mj.dsl.parser`)::

    program := stmt* [EOS PAD*]
    stmt    := MOVE | TURN | WHILE cond DO stmt* END
             | IF cond stmt* END | IF cond stmt* ELSE stmt* END
    cond    := NOT* CONDITION

A prefix is summarised by a *phase* (where in a statement we are), the *depth* (open blocks) and a
stack of one bit per open block: 1 when the block is an IF's then-branch (END or ELSE may close it),
0 for a WHILE body or an ELSE branch (only END). All transitions are looked up in tables indexed by
``(phase, top-of-stack kind, token)``, so a whole batch steps with a few numpy gathers.

The mask also keeps a length budget: a program has at most ``max_tokens`` tokens before its EOS,
and a token is allowed only if the shortest completion after it still fits. So a masked decode of
``max_tokens + 1`` steps always closes its blocks and ends in EOS: every masked decode parses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from leaps_mj.dsl.tokens import CONDITIONS, LANGUAGE_SIZE, Tok

# Phases of the state machine.
STMT = 0  # at a statement boundary: a statement, a block closer, or (at depth 0) EOS
WHILE_COND = 1  # after WHILE (and any NOTs): NOT or a condition
WHILE_DO = 2  # after the WHILE's condition: DO
IF_COND = 3  # after IF (and any NOTs): NOT or a condition
DONE = 4  # after EOS: PAD only
N_PHASES = 5

# Kind of the innermost open block (the "top" index of the tables).
TOP_NONE = 0  # depth 0
TOP_CLOSE = 1  # WHILE body or ELSE branch: END closes it
TOP_THEN = 2  # IF then-branch: END or ELSE
N_TOPS = 3

# Fewest tokens needed after reaching a phase, on top of one END per open block: a condition, a
# DO and the WHILE's own END; a DO and END; a condition and the IF's END.
PHASE_EXTRA = np.array([0, 3, 2, 2, 0], np.int64)

# Costs below this are "free" (EOS, PAD): they fit any budget, even after the last program token.
_FREE = -(10**6)


def _build_tables() -> tuple[np.ndarray, ...]:
    shape = (N_PHASES, N_TOPS, LANGUAGE_SIZE)
    valid = np.zeros(shape, bool)
    next_phase = np.zeros(shape, np.int64)
    pop = np.zeros(shape, np.int64)  # 1: close the innermost block
    push = np.full(shape, -1, np.int64)  # -1: none, else the bit pushed

    def rule(phase: int, tops: tuple[int, ...], tok: Tok, nxt: int, p: int = 0, q: int = -1):
        for top in tops:
            valid[phase, top, tok] = True
            next_phase[phase, top, tok] = nxt
            pop[phase, top, tok] = p
            push[phase, top, tok] = q

    every = (TOP_NONE, TOP_CLOSE, TOP_THEN)
    for tok in (Tok.MOVE, Tok.TURN):
        rule(STMT, every, tok, STMT)
    rule(STMT, every, Tok.WHILE, WHILE_COND)
    rule(STMT, every, Tok.IF, IF_COND)
    rule(STMT, (TOP_CLOSE, TOP_THEN), Tok.END, STMT, p=1)
    rule(STMT, (TOP_THEN,), Tok.ELSE, STMT, p=1, q=0)  # then-branch becomes an else-branch
    rule(STMT, (TOP_NONE,), Tok.EOS, DONE)
    for phase in (WHILE_COND, IF_COND):
        rule(phase, every, Tok.NOT, phase)
    for tok in CONDITIONS:
        rule(WHILE_COND, every, tok, WHILE_DO)
        rule(IF_COND, every, tok, STMT, q=1)  # open the then-branch
    rule(WHILE_DO, every, Tok.DO, STMT, q=0)  # open the WHILE body
    rule(DONE, every, Tok.PAD, DONE)

    # Completion cost after the token, relative to the current depth.
    depth_delta = np.where(push >= 0, 1, 0) - pop
    cost_delta = depth_delta + PHASE_EXTRA[next_phase]
    cost_delta[:, :, Tok.EOS] = _FREE
    cost_delta[:, :, Tok.PAD] = _FREE
    return valid, next_phase, pop, push, cost_delta


VALID, NEXT_PHASE, POP, PUSH, COST_DELTA = _build_tables()
"""Transition tables indexed ``[phase, top, token]``: whether the token may follow, the next
phase, whether it closes the innermost block, which stack bit it pushes (-1 none), and the change
of the shortest completion (in tokens) relative to the current depth."""


_OPENERS = np.array([Tok.WHILE, Tok.IF])


class GrammarError(ValueError):
    """A token that the grammar does not allow at that point was stepped."""


@dataclass(frozen=True)
class GrammarConfig:
    """Limits the mask enforces on top of the grammar."""

    max_tokens: int = 64
    """Most program tokens before EOS; a decode runs ``max_tokens + 1`` steps (the last is EOS)."""
    max_depth: int | None = None
    """Most nested blocks (None: only the length budget bounds nesting)."""
    vocab_size: int = LANGUAGE_SIZE
    """Token ids the mask covers: a model's vocabulary is the language's first ids
    (``tokens.VOCAB_SIZE`` for the VAE: no probe), so its mask is the language's cut there."""

    def __post_init__(self) -> None:
        if self.max_tokens < 0:
            raise ValueError(f"max_tokens must be >= 0, got {self.max_tokens}")
        if self.max_depth is not None and self.max_depth < 0:
            raise ValueError(f"max_depth must be >= 0 or None, got {self.max_depth}")
        if not int(Tok.END) < self.vocab_size <= LANGUAGE_SIZE:  # every statement, one condition
            raise ValueError(f"vocab_size must be in ({int(Tok.END)}, {LANGUAGE_SIZE}]")
        # The stack is one bit per open block in an int64; each block takes >= 3 tokens.
        if self.max_tokens // 3 > 62:
            raise ValueError(f"max_tokens {self.max_tokens} too large for the int64 block stack")


class GrammarState(NamedTuple):
    """State of a batch of prefixes; arrays of shape (B,)."""

    phase: np.ndarray  # int64[B]
    depth: np.ndarray  # int64[B], open blocks
    stack: np.ndarray  # int64[B], bit i = kind of block i (1: IF then-branch)
    t: int  # tokens stepped so far (same for the whole batch)


class BatchGrammar:
    """Steps the grammar for a batch of sequences at once and gives the mask of allowed tokens.

    Example::

        g = BatchGrammar(GrammarConfig(max_tokens=64))
        state = g.initial(batch_size)
        for _ in range(g.steps):
            mask = g.mask(state)              # bool[B, vocab_size]
            tok = pick(logits, mask)          # int64[B], mask[b, tok[b]] must hold
            state = g.step(state, tok)
    """

    def __init__(self, config: GrammarConfig | None = None) -> None:
        self.config = config or GrammarConfig()

    @property
    def steps(self) -> int:
        """Decode length: the program tokens plus the closing EOS."""
        return self.config.max_tokens + 1

    def initial(self, batch_size: int) -> GrammarState:
        z = np.zeros(batch_size, np.int64)
        return GrammarState(phase=z.copy(), depth=z.copy(), stack=z.copy(), t=0)

    def _top(self, state: GrammarState) -> np.ndarray:
        bit = (state.stack >> np.maximum(state.depth - 1, 0)) & 1  # (B,)
        return np.where(state.depth == 0, TOP_NONE, np.where(bit == 1, TOP_THEN, TOP_CLOSE))

    def mask(self, state: GrammarState) -> np.ndarray:
        """Allowed next tokens, bool[B, vocab_size]; every row has at least one True."""
        top = self._top(state)
        v = self.config.vocab_size
        allowed = VALID[state.phase, top, :v]  # (B, V), a copy (fancy indexing)
        remaining = self.config.max_tokens - state.t - 1  # program tokens left after this one
        cost = state.depth[:, None] + COST_DELTA[state.phase, top, :v]  # (B, V)
        allowed = allowed & (cost <= remaining)
        if self.config.max_depth is not None:
            # WHILE and IF are the only tokens whose statement opens a block.
            at_max = state.depth >= self.config.max_depth  # (B,)
            allowed[:, _OPENERS] &= ~at_max[:, None]
        return allowed

    def step(self, state: GrammarState, tokens: np.ndarray, check: bool = True) -> GrammarState:
        """Advances every sequence by one token; ``check`` raises GrammarError on a masked token."""
        tokens = np.asarray(tokens, np.int64)
        top = self._top(state)
        if check:
            ok = self.mask(state)[np.arange(len(tokens)), tokens]
            if not ok.all():
                b = int(np.flatnonzero(~ok)[0])
                raise GrammarError(
                    f"token {Tok(int(tokens[b])).name} not allowed at position {state.t} "
                    f"(sequence {b}, phase {int(state.phase[b])}, depth {int(state.depth[b])})"
                )
        depth = state.depth - POP[state.phase, top, tokens]
        push = PUSH[state.phase, top, tokens]
        pushed = push >= 0
        one = np.int64(1)
        stack = state.stack & ~(one << depth)  # clear the bit of the closed (or next) slot
        stack = np.where(pushed, stack | (np.maximum(push, 0) << depth), stack)
        depth = depth + pushed
        phase = NEXT_PHASE[state.phase, top, tokens]
        return GrammarState(phase=phase, depth=depth, stack=stack, t=state.t + 1)

    def accepts(self, state: GrammarState) -> np.ndarray:
        """bool[B]: the prefix is a complete program (with or without its EOS)."""
        return ((state.phase == STMT) & (state.depth == 0)) | (state.phase == DONE)


def prefix_mask(ids: list[int] | np.ndarray, config: GrammarConfig | None = None) -> np.ndarray:
    """The mask after one prefix, bool[vocab_size] (steps the batch machine with B = 1)."""
    g = BatchGrammar(config)
    state = g.initial(1)
    for tok in ids:
        state = g.step(state, np.array([tok]))
    return g.mask(state)[0]


def is_valid_prefix(ids: list[int] | np.ndarray, config: GrammarConfig | None = None) -> bool:
    """True when the tokens can still be completed into a program within the length budget."""
    g = BatchGrammar(config)
    state = g.initial(1)
    for tok in ids:
        if not g.mask(state)[0, int(tok)]:
            return False
        state = g.step(state, np.array([tok]), check=False)
    return True
