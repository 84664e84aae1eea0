"""The arena as a dm_control environment (dm_env interface), for Acme and other dm_env users.

The suite's convention: a ``Physics`` built from ``assets/arena.xml`` and a ``Task`` that owns
the episode's start, the reward and the termination. One environment step is one primitive, run
by the same ``execute_primitive`` as the Gymnasium env's ``step`` (same reward parts, same
motion), so a fixed action sequence gives the same poses and returns through both faces.

    from leaps_mj.sim.suite import load
    env = load(seed=0)
    timestep = env.reset()
    timestep = env.step([0.2, 0.5])   # [move_dist, turn_angle]
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from leaps_mj.sim import starts
from leaps_mj.sim.arena import Arena, asset_path
from leaps_mj.sim.env import MOVE_MAX, TURN_MAX, EnvConfig
from leaps_mj.sim.observation import VECTOR_SIZE, ObservationBuilder
from leaps_mj.sim.primitives import PrimitiveOutcome, execute_primitive


class Physics(dm_mujoco.Physics):
    """The arena's MuJoCo physics, with the agent's pose read from its three joints."""

    def pose(self) -> tuple[float, float, float]:
        x, y, theta = self.data.qpos.tolist()
        return (x, y, math.remainder(theta, math.tau))


class ReachGoal(base.Task):
    """Reach the goal region (a corner unless given) from the arena's start distribution.

    Reward: the Gymnasium env's parts (potential, goal, crash, bounce, idle) summed. The episode
    ends on reaching the goal or touching the obstacle (discount 0), or after ``max_steps``
    primitives (discount 1: a time limit, not a failure).
    """

    def __init__(
        self,
        config: EnvConfig | None = None,
        goal: Sequence[float] | None = None,
        start: Sequence[float] | None = None,
        random: int | np.random.RandomState | None = None,
    ):
        """Args:
        config: The Gymnasium env's config (max steps, drive, reward, start mix); ``obs_mode``
            is not used: observations are the 10-feature vector.
        goal: A fixed goal point for every episode (default: a corner drawn per episode).
        start: A fixed start pose (x, y, theta) for every episode (default: drawn).
        random: Seed or RandomState for goals and starts (dm_control's convention).
        """
        super().__init__(random=random)
        self.config = config or EnvConfig(obs_mode="vector")
        self._goal_option = tuple(goal) if goal is not None else None
        self._start_option = tuple(start) if start is not None else None
        self._arena: Arena | None = None
        self._obs: ObservationBuilder | None = None
        self.goal: tuple[float, float] = (0.0, 0.0)
        self.steps = 0
        self.last_outcome: PrimitiveOutcome | None = None

    def _bind(self, physics: Physics) -> Arena:
        if self._arena is None or self._arena.model is not physics.model.ptr:
            self._arena = Arena(physics.model.ptr, str(asset_path()))
            self._obs = ObservationBuilder(self._arena.layout)
        return self._arena

    def initialize_episode(self, physics: Physics) -> None:
        arena = self._bind(physics)
        layout = arena.layout
        rng = np.random.default_rng(self.random.randint(2**32, dtype=np.uint64))
        if self._goal_option is not None:
            goal = starts.check_goal(self._goal_option, layout)
        elif self.config.goal is not None:
            goal = starts.check_goal(self.config.goal, layout)
        else:
            avoid = None
            if self._start_option is not None:
                avoid = starts.check_start(self._start_option, (math.inf, math.inf), layout)
            goal = starts.sample_goal(rng, layout, avoid)
        if self._start_option is not None:
            start = starts.check_start(self._start_option, goal, layout)
        else:
            start = starts.sample_start(rng, goal, layout, self.config.near_obstacle_prob)
        physics.data.qpos[:] = start
        physics.data.qvel[:] = 0.0
        physics.data.mocap_pos[arena.goal_mocap, :2] = goal
        self.goal = goal
        self.steps = 0
        self.last_outcome = None

    def action_spec(self, physics: Physics) -> specs.BoundedArray:
        return specs.BoundedArray(
            (2,),
            np.float64,
            minimum=[0.0, -TURN_MAX],
            maximum=[MOVE_MAX, TURN_MAX],
            name="move_dist, turn_angle",
        )

    def before_step(self, action, physics: Physics) -> None:
        """Runs the whole primitive (its MuJoCo substeps); the environment adds no step."""
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be a finite [move_dist, turn_angle], got {action!r}")
        move = min(max(float(a[0]), 0.0), MOVE_MAX)
        turn = min(max(float(a[1]), -TURN_MAX), TURN_MAX)
        arena = self._bind(physics)
        self.last_outcome = execute_primitive(
            arena, physics.data.ptr, move, turn, self.goal, self.config.drive, self.config.reward
        )
        self.steps += 1

    def observation_spec(self, physics: Physics) -> collections.OrderedDict:
        return collections.OrderedDict(
            features=specs.Array((VECTOR_SIZE,), np.float32, name="features")
        )

    def get_observation(self, physics: Physics) -> collections.OrderedDict:
        """The 10 features of the Gymnasium env's ``vector`` observation."""
        self._bind(physics)
        return collections.OrderedDict(features=self._obs.vector(physics.pose(), self.goal))

    def get_reward(self, physics: Physics) -> float:
        return 0.0 if self.last_outcome is None else float(self.last_outcome.reward)

    def get_termination(self, physics: Physics) -> float | None:
        out = self.last_outcome
        if out is not None and out.terminated:
            return 0.0
        if self.steps >= self.config.max_steps:
            return 1.0
        return None


def load(
    seed: int | None = None,
    config: EnvConfig | None = None,
    goal: Sequence[float] | None = None,
    start: Sequence[float] | None = None,
) -> control.Environment:
    """The arena as a ``dm_control.rl.control.Environment``.

    Physics is not stepped by the environment (``n_sub_steps=0``): each primitive integrates
    its own substeps in ``ReachGoal.before_step``, as in the Gymnasium env.
    """
    physics = Physics.from_xml_path(str(asset_path()))
    task = ReachGoal(config, goal=goal, start=start, random=seed)
    return control.Environment(physics, task, n_sub_steps=0, legacy_step=False)
