"""Runs a program on the arena env from a start: program + arena + start -> Trajectory."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from leaps_mj.dsl.ast import Action, Program
from leaps_mj.dsl.interpreter import Coverage, InterpreterConfig, StepRecord, run_program
from leaps_mj.dsl.printer import stmt_head, to_text
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim.primitives import REWARD_PARTS, PrimitiveOutcome
from leaps_mj.sim.variants import Variant, arena_variant

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Trajectory:
    """One episode of a program, as data: what reports, videos and Rerun logs replay.

    Attributes:
        program: The program's canonical text.
        mode: ``once`` or ``cyclic``.
        goal: The goal point.
        start: The start pose (x, y, theta).
        poses: (T + 1, 3): the start, then the pose after each primitive.
        actions: (T, 2): [move, turn] of each primitive.
        rewards: (T,) reward of each primitive.
        reward_parts: name (``reward/potential``, ...) -> (T,) array.
        substeps: per primitive, (k, 3) poses after each MuJoCo substep; None if not recorded.
        trace: per primitive, why it ran (statement, line, conditions); None if not explained.
        success, crashed: How the episode ended; ``truncated`` when neither and it stopped.
        end: Why the interpreter stopped (EndReason value).
        steps_in_control, steps_outside, tokens_used: The interpreter's counts.
        arena: The arena variant it ran in (None: the packaged arena), so a replay draws it.
        coverage: Where the program went (an interpreter ``Coverage``), when the interpreter
            config asked for it; else None.
        rays: (T + 1, 3): the probes' rangefinders (ahead, left, right) at each pose of
            ``poses``, inf where a ray hits nothing; None for a trajectory made without them.
    """

    program: str
    mode: str
    goal: tuple[float, float]
    start: tuple[float, float, float]
    poses: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    reward_parts: dict[str, np.ndarray]
    substeps: tuple[np.ndarray, ...] | None
    trace: tuple[StepRecord, ...] | None
    success: bool
    crashed: bool
    end: str
    steps_in_control: int
    steps_outside: int
    tokens_used: int
    arena: Variant | None = None
    coverage: Coverage | None = None
    rays: np.ndarray | None = None

    @property
    def steps(self) -> int:
        return len(self.rewards)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())

    @property
    def final(self) -> tuple[float, float, float]:
        return tuple(float(v) for v in self.poses[-1])

    @property
    def truncated(self) -> bool:
        return not (self.success or self.crashed)

    @property
    def outcome(self) -> str:
        return "goal" if self.success else "crash" if self.crashed else "truncated"

    @property
    def path_length(self) -> float:
        """Length of the polyline through the poses (the centre's path, primitive by primitive)."""
        return float(np.hypot(*np.diff(self.poses[:, :2], axis=0).T).sum())

    def statement(self, step: int) -> str:
        """The statement that ran at ``step``, e.g. ``TURN 0.226`` (line appended when known)."""
        if self.trace is not None:
            a = self.trace[step].action
            return stmt_head(a) + (f"  (line {a.line})" if a.line else "")
        move, turn = self.actions[step]
        return stmt_head(Action(Tok.TURN, turn) if move == 0.0 else Action(Tok.MOVE, move))

    def to_json(self, with_trace: bool = True) -> dict:
        doc = {
            "return": self.episode_return,
            "success": self.success,
            "crashed": self.crashed,
            "truncated": self.truncated,
            "steps": self.steps,
            "steps_in_control": self.steps_in_control,
            "steps_outside": self.steps_outside,
            "tokens_used": self.tokens_used,
            "end": self.end,
            "start": list(self.start),
            "final": list(self.final),
            "goal": list(self.goal),
            "path_length": self.path_length,
            "trajectory": self.poses.tolist(),
            "rewards": self.rewards.tolist(),
            "reward_parts": {k: v.tolist() for k, v in self.reward_parts.items()},
        }
        if self.arena is not None:
            doc["arena"] = self.arena.to_dict()
        if with_trace:
            doc["trace"] = [trace_json(r, self, i) for i, r in enumerate(self.trace or ())]
        return doc


def trace_json(record: StepRecord, traj: Trajectory, i: int) -> dict:
    a = record.action
    return {
        "step": record.step + 1,
        "line": a.line,
        "statement": stmt_head(a),
        "because": [
            {
                "keyword": c.keyword,
                "line": c.line,
                "condition": ("NOT " * c.cond.nots + c.cond.kind.name),
                "threshold": c.cond.threshold,
                "value": c.value if math.isfinite(c.value) else None,  # a ray meeting nothing
                "holds": c.outcome,
            }
            for c in record.because
        ],
        "reward": float(traj.rewards[i]),
        "reward_parts": {k: float(v[i]) for k, v in traj.reward_parts.items()},
        "pose": traj.poses[i + 1].tolist(),
    }


class _Recorder:
    """The interpreter's world: forwards to the env and keeps each primitive, its outcome and
    the probes' readings after it."""

    def __init__(self, env):
        self.env = env
        self.measure = env.measure  # the hot path: no extra call layer for conditions
        self.actions: list[tuple[float, float]] = []
        self.outcomes: list[PrimitiveOutcome] = []
        self.rays: list[tuple[float, float, float]] = [env.probe_readings()]

    def primitive(self, move: float, turn: float) -> bool:
        done = self.env.primitive(move, turn)
        self.actions.append((move, turn))
        self.outcomes.append(self.env.last_outcome)
        self.rays.append(self.env.probe_readings())
        return done


def rollout(
    program: Program,
    env,
    *,
    seed: int | None = None,
    goal: Sequence[float] | None = None,
    start: Sequence[float] | None = None,
    mode: str = "once",
    explain: bool = False,
    interpreter: InterpreterConfig | None = None,
) -> Trajectory:
    """Resets ``env`` (an ArenaEnv, or its gym wrapper) and runs ``program`` until the episode ends.

    Args:
        program: What to run.
        env: The arena env; its own limit (50 primitives) ends the episode.
        seed: Seeds the reset (random goal corner and start where they are not given).
        goal: A fixed goal point; else a random corner.
        start: A fixed start (x, y, theta); else drawn from the arena's start distribution.
        mode: ``once`` (the reference) or ``cyclic``.
        explain: Record why each primitive ran. MuJoCo's substep poses are kept when the env
            was made with ``record_substeps=True`` (for smooth video).
        interpreter: Overrides the interpreter config (mode and explain still apply).
    """
    env = env.unwrapped
    options = {}
    if goal is not None:
        options["goal"] = list(goal)
    if start is not None:
        options["start"] = list(start)
    env.reset(seed=seed, options=options or None)
    start_pose = tuple(float(v) for v in env.pose)
    goal_pt = tuple(float(v) for v in env.goal)
    cfg = replace(interpreter or InterpreterConfig(), mode=mode, explain=explain)
    world = _Recorder(env)
    result = run_program(program, world, cfg)
    outs = world.outcomes
    poses = np.array([start_pose] + [o.pose for o in outs], np.float64).reshape(-1, 3)
    actions = np.array(world.actions, np.float64).reshape(-1, 2)
    last = outs[-1] if outs else None
    return Trajectory(
        program=to_text(program),
        mode=mode,
        goal=goal_pt,
        start=start_pose,
        poses=poses,
        actions=actions,
        rewards=np.array([o.reward for o in outs], np.float64),
        reward_parts={k: np.array([o.parts[k] for o in outs], np.float64) for k in REWARD_PARTS},
        substeps=tuple(o.substeps for o in outs) if env.config.record_substeps else None,
        trace=result.trace,
        success=bool(last is not None and last.success),
        crashed=bool(last is not None and last.crashed),
        end=str(result.end),
        steps_in_control=result.steps_in_control,
        steps_outside=result.steps_outside,
        tokens_used=result.tokens_used,
        arena=arena_variant(env.arena),
        coverage=result.coverage,
        rays=np.array(world.rays, np.float64).reshape(-1, 3),
    )
