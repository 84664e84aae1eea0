"""Executes one primitive (turn, then move) with MuJoCo and scores it: the one reward path."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from leaps_mj.sim.arena import Arena
from leaps_mj.sim.geometry import Layout

_mj_step = mujoco.mj_step  # module-level so the benchmark can record the calls

REWARD_PARTS = ("reward/potential", "reward/goal", "reward/crash", "reward/bounce", "reward/idle")


@dataclass(frozen=True)
class DriveConfig:
    """How a primitive drives the unicycle's joints (velocity driving, integrated by MuJoCo)."""

    speed: float = 1.0
    """Forward speed of a MOVE (arena units/s). With the model's 0.01 s timestep a substep covers
    at most 0.01, half the agent's radius: a contact is caught within that of first touch.
    MOVE d takes ceil(d / 0.01) substeps at d / (substeps * timestep), so it ends exactly at d."""
    turn_rate: float = 10.0
    """Yaw rate of a TURN (rad/s): TURN a takes ceil(|a| / 0.1) substeps."""
    stop_fraction: float = 1e-3
    """A MOVE ends early once a wall has cut its forward speed below this fraction of the
    commanded speed: the wall has stopped it."""

    def __post_init__(self) -> None:
        if not (self.speed > 0 and self.turn_rate > 0):
            raise ValueError(f"speed and turn_rate must be > 0, got {self}")


@dataclass(frozen=True)
class RewardConfig:
    """Reward of one primitive: potential, goal bonus, crash, bounce and idle parts."""

    potential_scale: float = 10.0
    """Times (previous - current) Euclidean distance from the centre to the goal point."""
    goal_bonus: float = 50.0
    """When the primitive ends inside the goal region (and did not crash)."""
    crash_penalty: float = -20.0
    """When the agent touched an obstacle during the primitive (the episode ends)."""
    bounce_penalty: float = -2.0
    """Once per MOVE that a wall stopped or deflected; a TURN at a wall is not a bounce."""
    idle_penalty: float = -0.1
    """When the centre moved less than ``idle_distance`` (a pure TURN is idle)."""
    idle_distance: float = 1e-3
    """Threshold of the idle penalty (arena units)."""


class PrimitiveOutcome(NamedTuple):
    """Everything one primitive did, as ``env.last_outcome`` keeps it."""

    reward: float
    """Sum of ``parts``."""
    parts: dict[str, float]
    """The reward by name: ``reward/potential``, ``reward/goal``, ``reward/crash``,
    ``reward/bounce``, ``reward/idle``."""
    success: bool
    """Ended inside the goal region (and did not crash)."""
    crashed: bool
    """Touched an obstacle; the motion stopped there."""
    bounced: bool
    """A wall stopped the MOVE or made it slide."""
    pose: tuple[float, float, float]
    """(x, y, theta) after the primitive, theta in [-pi, pi]."""
    distance_to_goal: float
    """From the centre to the goal point, after the primitive."""
    moved: float
    """Displacement of the centre during the primitive."""
    n_substeps: int
    """``mj_step`` substeps integrated."""
    substeps: np.ndarray | None
    """(n_substeps, 3) poses (x, y, theta wrapped) after each substep, when recorded; else None."""

    @property
    def terminated(self) -> bool:
        return self.success or self.crashed


DRIVE = DriveConfig()
REWARD = RewardConfig()


def execute_primitive(
    arena: Arena,
    data: mujoco.MjData,
    move: float,
    turn: float,
    goal: tuple[float, float],
    drive: DriveConfig = DRIVE,
    reward: RewardConfig = REWARD,
    record: bool = False,
) -> PrimitiveOutcome:
    """Turns by ``turn`` rad, then moves ``move`` forward, with MuJoCo, and scores the result.

    The motion is MuJoCo's: the yaw or forward joint velocities are set once and ``mj_step``
    integrates them, contacts included; no pose is written. A MOVE stops at the first substep
    whose contact sensor reports the obstacle (a crash), or once a wall has stopped it; a wall
    met at an angle makes the frictionless disc slide along it. A bounce is a MOVE whose velocity
    a wall changed (stopped or deflected it): leaving a wall the agent rests on is not one.
    ``move`` must be >= 0; the caller bounds both values.

    Args:
        arena: The compiled arena and its ids.
        data: This episode's MuJoCo state; the agent must be at rest (zero joint velocities).
        move: Distance to drive forward (arena units).
        turn: Angle to turn, counter-clockwise (rad).
        goal: The goal point (gx, gy).
        drive: Speeds.
        reward: Reward weights.
        record: Keep the pose after every substep in ``substeps`` (a TURN then goes substep by
            substep too, with the same result).
    """
    m = arena.model
    qpos, qvel, sens = data.qpos, data.qvel, data.sensordata
    s_obstacle, s_wall = arena.sensor_obstacle, arena.sensor_wall
    dt = arena.timestep
    x0, y0, _ = qpos.tolist()
    trace: list[list[float]] | None = [] if record else None
    n = 0
    crashed = bounced = False

    if turn != 0.0:
        k = math.ceil(abs(turn) / (drive.turn_rate * dt))
        qvel[2] = turn / (k * dt)
        # A disc turning about its own axis cannot start a contact: one call integrates it.
        if trace is None:
            _mj_step(m, data, k)
        else:
            for _ in range(k):
                _mj_step(m, data)
                trace.append(qpos.tolist())
        n += k
        qvel[2] = 0.0

    if move > 0.0:
        yaw = float(qpos[2])
        ux, uy = math.cos(yaw), math.sin(yaw)
        k = math.ceil(move / (drive.speed * dt))
        v = move / (k * dt)
        cvx, cvy = v * ux, v * uy
        tol = drive.stop_fraction * v
        qvel[0] = cvx
        qvel[1] = cvy
        # One substep at a time: the contact sensors are read after each (0.2 us; the step
        # itself is 2.4-3.4 us), so a crash stops the motion at the substep that touched.
        for _ in range(k):
            _mj_step(m, data)
            n += 1
            if trace is not None:
                trace.append(qpos.tolist())
            if sens[s_obstacle] > 0.0:
                crashed = True
                break
            if sens[s_wall] > 0.0:
                vx, vy, _ = qvel.tolist()
                if abs(vx - cvx) + abs(vy - cvy) > tol:
                    bounced = True
                if vx * ux + vy * uy <= tol:
                    break
        qvel[0] = 0.0
        qvel[1] = 0.0

    x1, y1, yaw1 = qpos.tolist()
    substeps = None
    if trace is not None:
        for row in trace:
            row[2] = math.remainder(row[2], math.tau)
        substeps = np.array(trace, dtype=np.float64).reshape(-1, 3)
    return score_primitive(
        arena.layout, x0, y0, x1, y1, yaw1, goal, crashed, bounced, n, reward, substeps
    )


def reward_terms(
    layout: Layout,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    goal: tuple[float, float],
    crashed: bool,
    bounced: bool,
    reward: RewardConfig = REWARD,
) -> tuple[float, float, float, float, float, bool, float, float]:
    """The reward of a primitive that went from (x0, y0) to (x1, y1): the five parts in
    ``REWARD_PARTS`` order, then success, the distance to the goal and the displacement (the
    one reward formula; :func:`score_primitive` names the parts)."""
    gx, gy = goal
    dist1 = math.hypot(gx - x1, gy - y1)
    moved = math.hypot(x1 - x0, y1 - y0)
    success = not crashed and layout.in_goal(x1, y1, goal)
    return (
        reward.potential_scale * (math.hypot(gx - x0, gy - y0) - dist1),
        reward.goal_bonus if success else 0.0,
        reward.crash_penalty if crashed else 0.0,
        reward.bounce_penalty if bounced else 0.0,
        reward.idle_penalty if moved < reward.idle_distance else 0.0,
        success,
        dist1,
        moved,
    )


def score_primitive(
    layout: Layout,
    x0: float,
    y0: float,
    x1: float,
    y1: float,
    yaw1: float,
    goal: tuple[float, float],
    crashed: bool,
    bounced: bool,
    n_substeps: int,
    reward: RewardConfig = REWARD,
    substeps: np.ndarray | None = None,
) -> PrimitiveOutcome:
    """The outcome of a primitive that went from (x0, y0) to (x1, y1, yaw1): its reward parts
    and flags."""
    *parts, success, dist1, moved = reward_terms(
        layout, x0, y0, x1, y1, goal, crashed, bounced, reward
    )
    return PrimitiveOutcome(
        reward=sum(parts),
        parts=dict(zip(REWARD_PARTS, parts, strict=True)),
        success=success,
        crashed=crashed,
        bounced=bounced,
        pose=(x1, y1, math.remainder(yaw1, math.tau)),
        distance_to_goal=dist1,
        moved=moved,
        n_substeps=n_substeps,
        substeps=substeps,
    )
