"""Neighbours of a program in program space: subtree, statement, condition and parameter edits."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import PARAM_RANGES, Tok

Path = tuple[tuple[int, str], ...]
"""Where a block lives: () is the program's body; ((i, "body"),) the body of its i-th statement;
branches are "body" (WHILE), "then" and "orelse" (IF)."""


@dataclass(frozen=True)
class MutationConfig:
    """How neighbours are drawn (Carvalho et al., ICLR 2024: replace a subtree with a grammar
    sample; here also delete, insert, edit a condition, or nudge a parameter)."""

    max_tokens: int = 64
    """Neighbours longer than this are redrawn (the VAE's budget: programs stay encodable)."""
    subtree_tokens: int = 12
    """Longest grammar sample that replaces or is inserted as a subtree."""
    param_sigma: float = 0.1
    """Gaussian nudge of a parameter, as a fraction of its range."""
    weights: tuple[float, float, float, float, float] = (0.3, 0.15, 0.15, 0.15, 0.25)
    """Odds of: replace a statement, delete one, insert one, edit a condition, nudge a parameter."""
    probe_rate: float = 3 / 7
    """Chance that a condition an edit draws (in a subtree, or in place of another) is a probe:
    3/7 draws the seven conditions uniformly, 0 the reference's four only, draw for draw."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.probe_rate <= 1.0:
            raise ValueError(f"MutationConfig.probe_rate must be in [0, 1], got {self.probe_rate}")


def blocks(body: tuple[Stmt, ...], path: Path = ()) -> list[tuple[Path, tuple[Stmt, ...]]]:
    """Every block of a program (its body and each WHILE/IF branch), depth first."""
    out = [(path, body)]
    for i, s in enumerate(body):
        if isinstance(s, While):
            out += blocks(s.body, (*path, (i, "body")))
        elif isinstance(s, If):
            out += blocks(s.then, (*path, (i, "then")))
            if s.orelse is not None:
                out += blocks(s.orelse, (*path, (i, "orelse")))
    return out


def set_block(body: tuple[Stmt, ...], path: Path, new: tuple[Stmt, ...]) -> tuple[Stmt, ...]:
    """``body`` with the block at ``path`` replaced by ``new``."""
    if not path:
        return new
    (i, branch), rest = path[0], path[1:]
    s = body[i]
    inner = set_block(getattr(s, branch), rest, new)
    # built directly (dataclasses.replace is generic and slow; a race builds thousands)
    if branch == "body":
        edited = While(s.cond, inner, s.line)
    elif branch == "then":
        edited = If(s.cond, inner, s.orelse, s.line)
    else:
        edited = If(s.cond, s.then, inner, s.line)
    return (*body[:i], edited, *body[i + 1 :])


class Mutator:
    """Draws neighbours of programs with an injected rng."""

    def __init__(self, config: MutationConfig | None = None):
        self.config = c = config or MutationConfig()
        self._small = ProgramSampler(
            SamplerConfig(min_tokens=1, max_tokens=c.subtree_tokens, probe_rate=c.probe_rate)
        )
        w = np.asarray(c.weights, float)
        self._odds = w / w.sum()

    def random_program(self, rng: np.random.Generator) -> Program:
        """A grammar sample of the dataset's distribution (a hill climb's starting point)."""
        return ProgramSampler(SamplerConfig(max_tokens=self.config.max_tokens)).sample(rng)

    def neighbour(self, program: Program, rng: np.random.Generator) -> Program:
        for _ in range(100):
            out = self._edit(program, rng)
            if out is not None and 0 < len(out) <= self.config.max_tokens and out != program:
                return out
        return self.random_program(rng)

    def _edit(self, program: Program, rng: np.random.Generator) -> Program | None:
        op = int(rng.choice(len(self._odds), p=self._odds))
        sites = blocks(program.body)
        if op == 2:  # insert a subtree anywhere, an empty block included
            path, block = sites[int(rng.integers(len(sites)))]
            i = int(rng.integers(len(block) + 1))
            new = (*block[:i], *self._subtree(rng), *block[i:])
            return Program(set_block(program.body, path, new))
        stmts = [(p, b, i) for p, b in sites for i in range(len(b))]
        if not stmts:
            return None
        path, block, i = stmts[int(rng.integers(len(stmts)))]
        s = block[i]
        if op == 0:  # replace the statement (and its subtree) with a grammar sample
            new = (*block[:i], *self._subtree(rng), *block[i + 1 :])
        elif op == 1:  # delete it
            new = (*block[:i], *block[i + 1 :])
        elif op == 3:  # edit its condition
            if isinstance(s, Action):
                return None
            new = (*block[:i], replace(s, cond=self._cond(s.cond, rng)), *block[i + 1 :])
        else:  # nudge a parameter: an action's, or a condition's threshold
            if isinstance(s, Action):
                s2 = replace(s, param=self._nudge(s.kind, s.param, rng))
            else:
                s2 = replace(
                    s,
                    cond=replace(s.cond, threshold=self._nudge(s.cond.kind, s.cond.threshold, rng)),
                )
            new = (*block[:i], s2, *block[i + 1 :])
        return Program(set_block(program.body, path, new))

    def _subtree(self, rng: np.random.Generator) -> tuple[Stmt, ...]:
        return self._small.sample(rng).body

    def _cond(self, cond: Cond, rng: np.random.Generator) -> Cond:
        u = rng.random()
        if u < 1 / 3:  # negate
            return replace(cond, nots=0 if cond.negated else 1)
        if u < 2 / 3:  # another condition, its threshold drawn afresh
            kind = self._small.condition_kind(rng)  # the sampler's, at this probe rate
            r = PARAM_RANGES[kind]
            return Cond(kind, round(float(rng.uniform(r.lo, r.hi)), 3), cond.nots % 2)
        return replace(cond, threshold=self._nudge(cond.kind, cond.threshold, rng))

    def _nudge(self, tok: Tok, value: float, rng: np.random.Generator) -> float:
        r = PARAM_RANGES[tok]
        v = value + rng.normal(0.0, self.config.param_sigma) * (r.hi - r.lo)
        return round(min(max(v, r.lo), r.hi), 3)
