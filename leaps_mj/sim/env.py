"""The Gymnasium env of the arena; it is also the interpreter's World, so programs run on it."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from leaps_mj.dsl.tokens import PARAM_RANGES, Tok
from leaps_mj.sim import starts
from leaps_mj.sim.arena import Arena, load_arena
from leaps_mj.sim.geometry import facing_error, goal_distance
from leaps_mj.sim.observation import OBS_MODES, ObservationBuilder
from leaps_mj.sim.primitives import DriveConfig, PrimitiveOutcome, RewardConfig, execute_primitive
from leaps_mj.sim.variants import free_goal_avoiding

MOVE_MAX = PARAM_RANGES[Tok.MOVE].hi  # 0.35; the env also accepts shorter moves, down to 0
TURN_MAX = PARAM_RANGES[Tok.TURN].hi  # 1 rad


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of ``ArenaEnv``; ``gymnasium.make`` keyword arguments override its fields."""

    obs_mode: str = "grid"
    """``grid``: the (16, 32, 32) float32 grid tensor; ``vector``: 10 float32 features."""
    max_steps: int = 50
    """Primitive steps per episode; the episode is truncated after this many."""
    goal: tuple[float, float] | None = None
    """A fixed goal point for every episode; None draws a corner uniformly each episode."""
    near_obstacle_prob: float = starts.NEAR_OBSTACLE_PROB
    """Share of random starts placed in the ring near the obstacle."""
    record_substeps: bool = False
    """Keep every substep's pose in ``last_outcome.substeps`` (for smooth replay; slower)."""
    render_size: int = 256
    """Side of the square frame ``render()`` returns (at most the model's offscreen 512)."""
    drive: DriveConfig = field(default_factory=DriveConfig)
    """How primitives drive the joints."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward weights."""

    def __post_init__(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")


class ArenaEnv(gym.Env):
    """The unicycle in the walled unit square: one step is one primitive (turn, then move).

    Action: ``[move_dist, turn_angle]`` in [0, 0.35] x [-1, 1] (arena units, rad); values
    outside are clipped, NaN or infinite ones raise ValueError. Reward: potential, goal bonus,
    crash, bounce and idle parts, named in ``info``. Terminated on reaching the goal or touching
    the obstacle, truncated after ``max_steps``.

    The env implements the interpreter's ``World`` protocol (``measure``, ``primitive``), and
    ``step`` and ``primitive`` share ``execute_primitive``: one reward path. Program execution
    never builds an observation.

    Attributes:
        model, data: MuJoCo's model and this env's data. Derived fields of ``data`` (``xpos``,
            ``sensordata``) lag ``qpos`` by one substep; call ``mujoco.mj_forward`` before
            reading them.
        last_outcome: The ``PrimitiveOutcome`` of the latest primitive (None after reset).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: EnvConfig | None = None,
        *,
        render_mode: str | None = None,
        arena: Arena | None = None,
        **overrides: Any,
    ):
        config = dataclasses.replace(config or EnvConfig(), **overrides)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.arena = arena if arena is not None else load_arena()
        self.layout = self.arena.layout
        self.model = self.arena.model
        self.data = self.arena.make_data()
        self._fixed_goal = (
            starts.check_goal(config.goal, self.layout) if config.goal is not None else None
        )
        self._obs = ObservationBuilder(self.layout)
        self.observation_space = self._obs.space(config.obs_mode)
        self.action_space = spaces.Box(
            np.array([0.0, -TURN_MAX], np.float32),
            np.array([MOVE_MAX, TURN_MAX], np.float32),
            dtype=np.float32,
        )
        self._measures = {
            Tok.NEAR_GOAL: self._goal_distance,
            Tok.FACING_GOAL: self._facing_error,
            Tok.NEAR_OBSTACLE: self._obstacle_distance,
            Tok.NEAR_BORDER: self._border_distance,
            Tok.BLOCKED_AHEAD: lambda: self.probe_reading(0),
            Tok.BLOCKED_LEFT: lambda: self.probe_reading(1),
            Tok.BLOCKED_RIGHT: lambda: self.probe_reading(2),
        }
        self._sensors_current = False  # whether sensordata's rangefinders are at the pose
        self._renderer: mujoco.Renderer | None = None
        self._goal: tuple[float, float] = self.layout.goals[0]
        self._pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._steps = 0
        self._return = 0.0
        self._terminated = self._truncated = False
        self._started = False
        self.last_outcome: PrimitiveOutcome | None = None

    # -- state ------------------------------------------------------------------------------

    @property
    def pose(self) -> tuple[float, float, float]:
        """(x, y, theta) of the agent, theta in [-pi, pi]."""
        return self._pose

    @property
    def goal(self) -> tuple[float, float]:
        return self._goal

    @property
    def steps(self) -> int:
        """Primitives executed this episode."""
        return self._steps

    @property
    def episode_return(self) -> float:
        """Sum of the rewards of this episode's primitives."""
        return self._return

    @property
    def done(self) -> bool:
        """Whether the episode is over (terminated or truncated)."""
        return self._terminated or self._truncated

    @property
    def terminated(self) -> bool:
        return self._terminated

    @property
    def truncated(self) -> bool:
        return self._truncated

    def distance_to_goal(self) -> float:
        return goal_distance(self._pose[0], self._pose[1], self._goal)

    # -- Gymnasium --------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts an episode.

        Options:
            goal: ``[gx, gy]``, any point inside the arena (default: the config's fixed goal,
                else a corner drawn uniformly, or a free point on a variant with ``free`` goals).
            start: ``[x, y, theta]`` (default: drawn by ``starts.sample_start``, 30% near the
                obstacle). A start outside the arena, overlapping a wall or the obstacle, or
                inside the goal region raises ValueError. With a given start and a random goal,
                the goal is drawn from the corners whose region does not hold the start.
        """
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        given_start = options.get("start")
        if options.get("goal") is not None:
            goal = starts.check_goal(options["goal"], self.layout)
        elif self._fixed_goal is not None:
            goal = self._fixed_goal
        else:
            avoid = None
            if given_start is not None:
                avoid = starts.check_start(given_start, (math.inf, math.inf), self.layout)
            if self.arena.variant is not None and self.arena.variant.free_goals:
                goal = free_goal_avoiding(rng, self.layout, avoid)
            else:
                goal = starts.sample_goal(rng, self.layout, avoid)
        if given_start is not None:
            start = starts.check_start(given_start, goal, self.layout)
        else:
            start = starts.sample_start(rng, goal, self.layout, self.config.near_obstacle_prob)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = start
        mocap = self.arena.goal_mocap
        d.mocap_pos[mocap] = (goal[0], goal[1], d.mocap_pos[mocap, 2])
        mujoco.mj_forward(m, d)
        self._sensors_current = True
        self._goal, self._pose = goal, start
        self._steps, self._return = 0, 0.0
        self._terminated = self._truncated = False
        self._started = True
        self.last_outcome = None
        info = {"pose": start, "goal": goal, "distance_to_goal": self.distance_to_goal()}
        return self.observation(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,):
            raise ValueError(f"action must be [move_dist, turn_angle], got {action!r}")
        out = self._execute(float(a[0]), float(a[1]))
        info: dict[str, Any] = dict(out.parts)
        info.update(
            success=out.success,
            crashed=out.crashed,
            bounced=out.bounced,
            pose=out.pose,
            goal=self._goal,
            distance_to_goal=out.distance_to_goal,
        )
        return self.observation(), out.reward, self._terminated, self._truncated, info

    def observation(self) -> np.ndarray:
        """The observation at the current pose (built only when called)."""
        if self.config.obs_mode == "grid":
            return self._obs.grid(self._pose, self._goal)
        return self._obs.vector(self._pose, self._goal)

    def render(self) -> np.ndarray | None:
        """The top camera's frame, (render_size, render_size, 3) uint8, row 0 = top (+y)."""
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            size = self.config.render_size
            self._renderer = mujoco.Renderer(self.model, size, size)
        mujoco.mj_forward(self.model, self.data)
        self._renderer.update_scene(
            self.data, camera=self.arena.camera, scene_option=self.arena.scene_option()
        )
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- World protocol (the interpreter) ---------------------------------------------------

    def primitive(self, move: float, turn: float) -> bool:
        """Executes one primitive (turn, then move); True once the episode is over."""
        self._execute(move, turn)
        return self._terminated or self._truncated

    def measure(self, kind: Tok) -> float:
        """The quantity a condition compares with its threshold, at the current pose."""
        try:
            return self._measures[kind]()
        except KeyError:
            raise ValueError(f"{kind!r} is not a condition token") from None

    def _goal_distance(self) -> float:
        x, y, _ = self._pose
        return goal_distance(x, y, self._goal)

    def _facing_error(self) -> float:
        return facing_error(*self._pose, self._goal)

    def _obstacle_distance(self) -> float:
        return self.layout.obstacle_distance(self._pose[0], self._pose[1])

    def _border_distance(self) -> float:
        return self.layout.border_distance(self._pose[0], self._pose[1])

    def probe_reading(self, probe: int) -> float:
        """Probe ``probe``'s rangefinder (0 ahead, 1 left, 2 right) at the current pose: the
        distance from the centre along its ray to the first surface, inf when it hits none.
        ``sensordata`` is computed at the start of each ``mj_step`` (it lags ``qpos`` by a
        substep): the positions and position sensors are brought up to the pose first (1.5 us;
        ``mj_forward`` would give the same and cost 3 times that)."""
        if not self._sensors_current:
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_sensorPos(self.model, self.data)
            self._sensors_current = True
        value = float(self.data.sensordata[self.arena.sensor_probes[probe]])
        return math.inf if value < 0.0 else value

    def probe_readings(self) -> tuple[float, float, float]:
        """The three probes' readings at the current pose (ahead, left, right)."""
        return (self.probe_reading(0), self.probe_reading(1), self.probe_reading(2))

    # -- the one path to a primitive --------------------------------------------------------

    def _execute(self, move: float, turn: float) -> PrimitiveOutcome:
        if not self._started:
            raise RuntimeError("call reset() before the first step")
        if self._terminated or self._truncated:
            raise RuntimeError("the episode is over: call reset()")
        if not (math.isfinite(move) and math.isfinite(turn)):
            raise ValueError(f"action must be finite, got move={move!r}, turn={turn!r}")
        out = execute_primitive(
            self.arena,
            self.data,
            min(max(move, 0.0), MOVE_MAX),
            min(max(turn, -TURN_MAX), TURN_MAX),
            self._goal,
            self.config.drive,
            self.config.reward,
            self.config.record_substeps,
        )
        self._sensors_current = False
        self._steps += 1
        self._return += out.reward
        self._pose = out.pose
        self._terminated = out.terminated
        self._truncated = not self._terminated and self._steps >= self.config.max_steps
        self.last_outcome = out
        return out
