"""Samples random programs from a probabilistic version of the grammar (LEAPS-style)."""

from __future__ import annotations

import bisect
from dataclasses import asdict, dataclass

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While
from leaps_mj.dsl.tokens import PARAM_RANGES, PROBES, READINGS, Tok

_READINGS = tuple(sorted(READINGS))
SHAPES = ("grammar", "decision-list")


@dataclass(frozen=True)
class SamplerConfig:
    """Production probabilities and limits of the program sampler.

    ``shape="grammar"`` (LEAPS): a statement expands into one of: WHILE, IF, IF-ELSE, a sequence
    of two statements, or an action, with the probabilities below (renormalised, so they need not
    sum to 1). A block body is one statement (which may expand into a sequence). At ``max_depth``
    the block productions are off. The program is a sequence of statements grown to a target
    length drawn uniformly from [min_tokens, max_tokens] (see :meth:`ProgramSampler.sample`).

    ``shape="decision-list"``: cyclic control laws, ``IF c1 {leaf} ELSE {IF c2 {leaf} ELSE {...
    leaf}}``: ``rules_min``-``rules_max`` guarded rules (uniform), each guard a random condition
    with a NOT at chance ``rule_p_not``, each leaf ``leaf_min``-``leaf_max`` actions (uniform;
    MOVE at chance ``p_move``). The grammar's probabilities and length target do not apply; every
    such program must fit ``max_tokens``.
    """

    shape: str = "grammar"
    """``grammar`` (LEAPS's distribution) or ``decision-list``."""
    rules_min: int = 1
    rules_max: int = 5
    """Guarded rules of a decision list."""
    leaf_min: int = 1
    leaf_max: int = 3
    """Actions in each leaf of a decision list."""
    rule_p_not: float = 0.5
    """Chance of a NOT before a decision list's guard."""

    p_while: float = 0.15
    """WHILE cond DO stmt END (LEAPS: .15)."""
    p_if: float = 0.08
    """IF cond stmt END (LEAPS: .08)."""
    p_ifelse: float = 0.04
    """IF cond stmt ELSE stmt END (LEAPS: .04)."""
    p_seq: float = 0.5
    """stmt stmt (LEAPS: .5)."""
    p_action: float = 0.2
    """MOVE or TURN (LEAPS: .2)."""
    p_move: float = 0.5
    """Share of MOVE among actions (the rest is TURN)."""
    p_not: float = 0.1
    """Chance of a NOT before a condition; each NOT may be followed by another with this chance."""
    probe_rate: float = 0.0
    """Chance that a condition drawn is a probe (BLOCKED_AHEAD, _LEFT or _RIGHT, uniform); the
    other conditions share the rest. 0 (the default) draws the reference's four only, as the
    VAE's vocabulary holds them; 3/7 draws the seven uniformly."""
    max_tokens: int = 64
    """Longest program in tokens (without EOS)."""
    min_tokens: int = 10
    """Shortest program in tokens; the target length is uniform on [min_tokens, max_tokens]."""
    max_depth: int = 4
    """Most nested blocks."""
    param_decimals: int = 3
    """Parameters are rounded to this many decimals (the printed precision), so a program's
    canonical text is exact and parse(to_line(p)) == p."""
    fill_tries: int = 10
    """Draws in a row that do not fit the target length before a program is taken as full."""
    max_tries: int = 1000
    """Programs shorter than ``min_tokens`` are drawn again, at most this many times."""

    def __post_init__(self) -> None:
        probs = (self.p_while, self.p_if, self.p_ifelse, self.p_seq, self.p_action)
        if min(probs) < 0 or sum(probs) <= 0 or self.p_action <= 0:
            raise ValueError(f"production probabilities must be >= 0 with p_action > 0: {probs}")
        for name in ("p_move", "p_not", "probe_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.p_not >= 1.0:
            raise ValueError("p_not must be < 1 (NOT chains must end)")
        if not 1 <= self.min_tokens <= self.max_tokens:
            raise ValueError(
                f"need 1 <= min_tokens <= max_tokens, got {self.min_tokens}, {self.max_tokens}"
            )
        if self.fill_tries < 1 or self.max_tries < 1:
            raise ValueError("fill_tries and max_tries must be >= 1")
        if self.max_depth < 0:
            raise ValueError(f"max_depth must be >= 0, got {self.max_depth}")
        if self.shape not in SHAPES:
            raise ValueError(f"shape must be one of {SHAPES}, got {self.shape!r}")
        if not (1 <= self.rules_min <= self.rules_max and 1 <= self.leaf_min <= self.leaf_max):
            raise ValueError(
                "need 1 <= rules_min <= rules_max and 1 <= leaf_min <= leaf_max, got "
                f"{self.rules_min}, {self.rules_max}, {self.leaf_min}, {self.leaf_max}"
            )
        if not 0.0 <= self.rule_p_not <= 1.0:
            raise ValueError(f"rule_p_not must be in [0, 1], got {self.rule_p_not}")
        if self.shape == "decision-list" and self.longest_decision_list > self.max_tokens:
            raise ValueError(
                f"a decision list of {self.rules_max} rules and {self.leaf_max}-action leaves "
                f"has up to {self.longest_decision_list} tokens, more than max_tokens "
                f"{self.max_tokens}"
            )

    @property
    def longest_decision_list(self) -> int:
        # per rule IF, NOT, condition, leaf, ELSE, END; then the last leaf
        return self.rules_max * (5 + self.leaf_max) + self.leaf_max

    def to_dict(self) -> dict:
        return asdict(self)


class _TooLong(Exception):
    pass


class ProgramSampler:
    """Draws programs; every draw satisfies the strict grammar and the config's limits.

    Example::

        sampler = ProgramSampler(SamplerConfig())
        program = sampler.sample(np.random.default_rng(0))
    """

    def __init__(self, config: SamplerConfig | None = None) -> None:
        self.config = c = config or SamplerConfig()
        p = np.array([c.p_while, c.p_if, c.p_ifelse, c.p_seq, c.p_action], np.float64)
        flat = p.copy()
        flat[:3] = 0.0  # no blocks at max depth
        # Cumulative thresholds as python floats: one rng.random() per choice is much faster
        # than rng.choice.
        self._cum_all = [float(x) for x in np.cumsum(p / p.sum())[:-1]]
        self._cum_flat = [float(x) for x in np.cumsum(flat / flat.sum())[:-1]]

    def sample(self, rng: np.random.Generator) -> Program:
        """One program with ``min_tokens <= len <= max_tokens``.

        A target length T is drawn uniformly from [min_tokens, max_tokens]; top-level statements
        are drawn from the grammar and appended while they fit into T tokens, until the program
        has T tokens or ``fill_tries`` draws in a row did not fit. Left to itself the grammar's
        branching process gives mostly short programs (its total size decays like a power law);
        the length target spreads the programs evenly over the lengths.
        """
        c = self.config
        if c.shape == "decision-list":
            return self._decision_list(rng)
        for _ in range(c.max_tries):
            target = int(rng.integers(c.min_tokens, c.max_tokens + 1))
            body: list[Stmt] = []
            n = misses = 0
            while n < target and misses < c.fill_tries:
                self._budget = target - n
                try:
                    body.extend(self._stmts(rng, 0))
                except _TooLong:
                    misses += 1
                    continue
                misses = 0
                n = target - self._budget
            if n >= c.min_tokens:
                return Program(tuple(body))
        raise RuntimeError(
            f"no program of >= {c.min_tokens} tokens after {c.max_tries} tries: "
            f"check the sampler's probabilities"
        )

    def _decision_list(self, rng: np.random.Generator) -> Program:
        c = self.config
        rules = int(rng.integers(c.rules_min, c.rules_max + 1))
        body: tuple[Stmt, ...] = self._leaf(rng)
        for _ in range(rules):
            tok = self.condition_kind(rng)
            threshold = self._param(rng, tok)
            cond = Cond(tok, threshold, int(rng.random() < c.rule_p_not))
            body = (If(cond, self._leaf(rng), body),)
        return Program(body)

    def _leaf(self, rng: np.random.Generator) -> tuple[Stmt, ...]:
        n = int(rng.integers(self.config.leaf_min, self.config.leaf_max + 1))
        return tuple(self._action(rng) for _ in range(n))

    def _action(self, rng: np.random.Generator) -> Action:
        tok = Tok.MOVE if rng.random() < self.config.p_move else Tok.TURN
        return Action(tok, self._param(rng, tok))

    # Each helper spends from self._budget and raises _TooLong once the program cannot fit, so a
    # supercritical branching process stops early instead of growing without bound.
    def _spend(self, n: int) -> None:
        self._budget -= n
        if self._budget < 0:
            raise _TooLong

    def _stmts(self, rng: np.random.Generator, depth: int) -> list[Stmt]:
        out: list[Stmt] = []
        pending = 1  # statements still to expand at this level (a sequence adds one)
        while pending:
            pending -= 1
            cum = self._cum_all if depth < self.config.max_depth else self._cum_flat
            u = rng.random()
            kind = bisect.bisect_right(cum, u)
            if kind == 3:  # sequence: this statement becomes two
                pending += 2
                continue
            out.append(self._stmt(rng, depth, int(kind)))
        return out

    def _stmt(self, rng: np.random.Generator, depth: int, kind: int) -> Stmt:
        if kind == 4:
            self._spend(1)
            return self._action(rng)
        if kind == 0:
            self._spend(3)  # WHILE, DO, END
            cond = self._cond(rng)
            return While(cond, tuple(self._stmts(rng, depth + 1)))
        self._spend(2)  # IF, END
        cond = self._cond(rng)
        then = tuple(self._stmts(rng, depth + 1))
        if kind == 1:
            return If(cond, then)
        self._spend(1)  # ELSE
        return If(cond, then, tuple(self._stmts(rng, depth + 1)))

    def _cond(self, rng: np.random.Generator) -> Cond:
        nots = 0
        while rng.random() < self.config.p_not:
            nots += 1
        self._spend(nots + 1)
        tok = self.condition_kind(rng)
        return Cond(tok, self._param(rng, tok), nots)

    def condition_kind(self, rng: np.random.Generator) -> Tok:
        """A condition token: a probe with chance ``probe_rate``, else one of the four readings
        (uniform within each). No draw for the probes at rate 0: the reference's programs,
        draw for draw."""
        if self.config.probe_rate > 0.0 and rng.random() < self.config.probe_rate:
            return PROBES[int(rng.integers(len(PROBES)))]
        return _READINGS[int(rng.integers(len(_READINGS)))]

    def _param(self, rng: np.random.Generator, tok: Tok) -> float:
        r = PARAM_RANGES[tok]
        return round(float(rng.uniform(r.lo, r.hi)), self.config.param_decimals)
