"""Executes a program against any world that measures conditions and applies primitives."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

from leaps_mj.dsl.ast import Action, Cond, If, Program, Stmt, While, own_tokens
from leaps_mj.dsl.tokens import PARAM_RANGES, PROBES, READINGS, Tok


class World(Protocol):
    """What the interpreter needs of a simulator (the arena env implements it)."""

    def measure(self, kind: Tok) -> float:
        """The quantity a condition compares with its threshold at the current pose.

        NEAR_GOAL: distance to the goal point; FACING_GOAL: abs angle (rad) between heading and the
        direction to the goal; NEAR_OBSTACLE: distance to the obstacle surface; NEAR_BORDER:
        distance to the nearest border; BLOCKED_AHEAD, _LEFT, _RIGHT: distance from the centre
        along the probe's ray to the first surface (inf when it hits none). A condition holds
        when the value is below its threshold.
        """
        ...

    def primitive(self, move: float, turn: float) -> bool:
        """Executes one primitive (turn, then move); returns True once the episode is over."""
        ...


MODES = ("once", "cyclic")


@dataclass(frozen=True)
class InterpreterConfig:
    """How a program is run."""

    mode: str = "once"
    """``once``: the program runs once from the top (the reference). ``cyclic``: it runs again from
    the top whenever it ends, as a PLC scan cycle, until the episode ends."""
    while_cap: int = 10
    """Most iterations of a WHILE loop each time it is entered."""
    max_steps: int = 50
    """Primitive budget of one run (the arena's episode also ends at 50 primitive steps)."""
    max_evals: int = 10_000
    """Budget of condition evaluations: bounds nested loops that execute no primitive."""
    explain: bool = False
    """Record a StepRecord per primitive (statement, source line, conditions that led there)."""
    coverage: bool = False
    """Record where the run went (:class:`Coverage`): what decides which edits of the program
    could have changed it."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("while_cap", "max_steps", "max_evals"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


class EndReason(StrEnum):
    PROGRAM_END = "program_end"  # once mode: the program ran out (the episode is truncated)
    WORLD_DONE = "world_done"  # the world said the episode is over (goal, crash, time limit)
    STEP_BUDGET = "step_budget"  # InterpreterConfig.max_steps primitives were executed
    NO_PROGRESS = "no_progress"  # cyclic mode: a whole pass executed no primitive
    EVAL_BUDGET = "eval_budget"  # InterpreterConfig.max_evals condition evaluations were used


@dataclass(frozen=True)
class CondEval:
    """One evaluated condition: what was measured and how it came out (after NOTs)."""

    keyword: str  # "WHILE" or "IF"
    cond: Cond
    value: float
    outcome: bool
    line: int

    def explain(self) -> str:
        """E.g. ``NOT NEAR_GOAL 0.220: distance 0.613 >= 0.220``, ``BLOCKED_AHEAD 0.150: ray
        0.094 < 0.150``."""
        name = "NOT " * self.cond.nots + self.cond.kind.name
        quantity = PARAM_RANGES[self.cond.kind].quantity
        t = self.cond.threshold
        if math.isinf(self.value):  # a probe's ray that hits nothing
            measured = f"{quantity} hits nothing"
        else:
            rel = "<" if self.value < t else ">="
            measured = f"{quantity} {self.value:.3f} {rel} {t:.3f}"
        return f"{name} {t:.3f}: {measured}" + ("" if self.outcome else " (false)")


@dataclass(frozen=True)
class StepRecord:
    """Why one primitive ran: its statement and the enclosing conditions, innermost last."""

    step: int  # 0-based index of the primitive in the run
    action: Action
    because: tuple[CondEval, ...]
    passes: int  # which pass over the program (always 0 in once mode)

    def explain(self) -> str:
        text = f"{self.action.kind.name} {self.action.param:.3f}"
        if self.because:
            text += "  because " + "; ".join(c.explain() for c in self.because)
        return text


COVERAGE_KINDS: tuple[Tok, ...] = (*READINGS, *PROBES)
"""The quantities :class:`Coverage` measures at each block entry, in this order."""

BlockPath = tuple[tuple[int, str], ...]
"""A block of a program: () is its body, each (i, branch) steps into statement i's ``body``,
``then`` or ``orelse`` (as :func:`leaps_mj.search.mutate.blocks` lists them)."""


@dataclass
class Coverage:
    """Where one run went, enough to tell which edits could not have changed it.

    Attributes:
        blocks: block path -> (entries, lowest, highest): how often the block was entered and the
            least and greatest of each COVERAGE_KINDS quantity measured at those entries. A
            condition tested at the top of that block would have held at some entry exactly when
            the lowest value is below its threshold (the highest at or above it, under an odd
            number of NOTs).
        ifs: (block path, index) of an IF -> [times its condition held, times it did not].
        whiles: (block path, index) of a WHILE -> [its body ever ran, some entry ran it other
            than exactly once].
        evals: Condition evaluations of the run.
        end: Why it stopped.
    """

    blocks: dict[BlockPath, tuple[int, list[float], list[float]]] = field(default_factory=dict)
    ifs: dict[tuple[BlockPath, int], list[int]] = field(default_factory=dict)
    whiles: dict[tuple[BlockPath, int], list[bool]] = field(default_factory=dict)
    evals: int = 0
    end: EndReason | None = None


@dataclass(frozen=True)
class RunResult:
    steps: int
    steps_in_control: int  # primitives executed inside a WHILE or IF body
    steps_outside: int  # primitives executed at the top level
    tokens_used: int  # tokens of the statements that were reached at least once
    condition_evals: int
    passes: int  # passes over the program started
    end: EndReason
    trace: tuple[StepRecord, ...] | None  # None unless InterpreterConfig.explain
    coverage: Coverage | None = None  # None unless InterpreterConfig.coverage


class _Stop(Exception):
    def __init__(self, reason: EndReason):
        self.reason = reason


class _Run:
    """State of one run; the hot path is _block/_act/_test."""

    def __init__(self, world: World, cfg: InterpreterConfig):
        self.world = world
        self.cfg = cfg
        self.steps = 0
        self.in_control = 0
        self.evals = 0
        self.passes = 0
        self.reached: dict[int, Stmt] = {}
        self.trace: list[StepRecord] | None = [] if cfg.explain else None
        self.because: list[CondEval] = []

    def _test(self, keyword: str, cond: Cond, line: int) -> bool:
        if self.evals >= self.cfg.max_evals:
            raise _Stop(EndReason.EVAL_BUDGET)
        self.evals += 1
        value = self.world.measure(cond.kind)
        outcome = (value < cond.threshold) != (cond.nots % 2 == 1)
        if self.trace is not None:
            self.because.append(CondEval(keyword, cond, value, outcome, line))
        return outcome

    def _act(self, s: Action, nested: bool) -> None:
        if self.steps >= self.cfg.max_steps:
            raise _Stop(EndReason.STEP_BUDGET)
        if self.trace is not None:
            self.trace.append(StepRecord(self.steps, s, tuple(self.because), self.passes - 1))
        self.steps += 1
        self.in_control += nested
        if s.kind == Tok.TURN:
            done = self.world.primitive(0.0, s.param)
        else:
            done = self.world.primitive(s.param, 0.0)
        if done:
            raise _Stop(EndReason.WORLD_DONE)

    def _block(self, body: tuple[Stmt, ...], nested: bool) -> None:
        for s in body:
            self.reached[id(s)] = s
            if type(s) is Action:
                self._act(s, nested)
            elif type(s) is While:
                for _ in range(self.cfg.while_cap):
                    holds = self._test("WHILE", s.cond, s.line)
                    if holds:
                        self._block(s.body, True)
                    if self.trace is not None:
                        self.because.pop()
                    if not holds:
                        break
            else:
                assert type(s) is If
                holds = self._test("IF", s.cond, s.line)
                if holds:
                    self._block(s.then, True)
                elif s.orelse is not None:
                    self._block(s.orelse, True)
                if self.trace is not None:
                    self.because.pop()

    def run(self, program: Program) -> EndReason:
        try:
            while True:
                self.passes += 1
                before = self.steps
                self._top(program.body)
                if self.cfg.mode == "once":
                    return EndReason.PROGRAM_END
                if self.steps == before:
                    return EndReason.NO_PROGRESS
        except _Stop as stop:
            return stop.reason

    def _top(self, body: tuple[Stmt, ...]) -> None:
        self._block(body, False)


class _CoverRun(_Run):
    """A run that records its :class:`Coverage` (a separate class: the plain hot path pays
    nothing for it)."""

    def __init__(self, world: World, cfg: InterpreterConfig):
        super().__init__(world, cfg)
        self.coverage = Coverage()

    def _top(self, body: tuple[Stmt, ...]) -> None:
        self._cover(body, False, ())

    def _cover(self, body: tuple[Stmt, ...], nested: bool, path: BlockPath) -> None:
        values = [self.world.measure(k) for k in COVERAGE_KINDS]
        seen = self.coverage.blocks.get(path)
        if seen is None:
            self.coverage.blocks[path] = (1, values, list(values))
        else:
            lo, hi = seen[1], seen[2]
            self.coverage.blocks[path] = (
                seen[0] + 1,
                [min(a, b) for a, b in zip(lo, values, strict=True)],
                [max(a, b) for a, b in zip(hi, values, strict=True)],
            )
        for i, s in enumerate(body):
            self.reached[id(s)] = s
            if type(s) is Action:
                self._act(s, nested)
            elif type(s) is While:
                rec = self.coverage.whiles.setdefault((path, i), [False, False])
                ran = 0
                try:
                    for _ in range(self.cfg.while_cap):
                        holds = self._test("WHILE", s.cond, s.line)
                        if holds:
                            ran += 1
                            rec[0] = True
                            self._cover(s.body, True, (*path, (i, "body")))
                        if self.trace is not None:
                            self.because.pop()
                        if not holds:
                            break
                finally:  # a run that stops inside the loop stops the same way with its body
                    if ran != 1:
                        rec[1] = True
            else:
                assert type(s) is If
                rec = self.coverage.ifs.setdefault((path, i), [0, 0])
                holds = self._test("IF", s.cond, s.line)
                rec[0 if holds else 1] += 1
                if holds:
                    self._cover(s.then, True, (*path, (i, "then")))
                elif s.orelse is not None:
                    self._cover(s.orelse, True, (*path, (i, "orelse")))
                if self.trace is not None:
                    self.because.pop()


def run_program(program: Program, world: World, cfg: InterpreterConfig | None = None) -> RunResult:
    """Runs ``program`` on ``world`` until the program, the budget or the episode ends."""
    cfg = cfg or InterpreterConfig()
    r = _CoverRun(world, cfg) if cfg.coverage else _Run(world, cfg)
    end = r.run(program)
    coverage = None
    if isinstance(r, _CoverRun):
        coverage = r.coverage
        coverage.evals, coverage.end = r.evals, end
    return RunResult(
        steps=r.steps,
        steps_in_control=r.in_control,
        steps_outside=r.steps - r.in_control,
        tokens_used=sum(own_tokens(s) for s in r.reached.values()),
        condition_evals=r.evals,
        passes=r.passes,
        end=end,
        trace=tuple(r.trace) if r.trace is not None else None,
        coverage=coverage,
    )
