"""The meta-controller's env: one step picks a latent z; its decoded program runs one episode."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from leaps_mj.dsl.interpreter import MODES
from leaps_mj.dsl.printer import canonical, to_text
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout


@dataclass(frozen=True)
class LatentEnvConfig:
    """One decision per episode: a latent program for the start observed."""

    mode: str = "cyclic"
    """``once`` (the reference) or ``cyclic`` program semantics."""
    bound: float = 3.0
    """Actions live in [-bound, bound]^D (SB3 needs a bounded box; the prior's mass is inside)."""
    goal: tuple[float, float] | None = None
    """A fixed goal corner; None draws one of the four per episode (the reference)."""
    control_flow_bonus: float = 0.0
    """Shaping (the reference's): reward per primitive run inside a WHILE or IF. Off by default;
    never part of a reported return (``info["return"]``)."""
    token_penalty: float = 0.0
    """Shaping: reward subtracted per token of the decoded program. Off by default."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not (math.isfinite(self.bound) and self.bound > 0):
            raise ValueError(f"bound must be a positive number, got {self.bound}")
        for name in ("control_flow_bonus", "token_penalty"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")


class LatentProgramEnv(gym.Env):
    """Gymnasium env whose one step is one whole program episode on the arena.

    ``reset`` draws an arena episode (goal corner and start, from the env's seeded rng) and
    observes the start in the arena's vector form; ``step(z)`` decodes z with the grammar mask,
    runs the program from that start and returns the episode's return as the reward, then ends.
    ``info`` holds the program text, return, success, tokens and steps inside control flow.
    """

    metadata = {"render_modes": []}

    def __init__(self, vae, config: LatentEnvConfig | None = None):
        self.config = config or LatentEnvConfig()
        self.vae = vae
        self.arena = ArenaEnv(obs_mode="vector", goal=self.config.goal)
        self.observation_space = self.arena.observation_space
        d = vae.config.latent_dim
        b = self.config.bound
        self.action_space = spaces.Box(-b, b, (d,), np.float32)
        self._obs: np.ndarray | None = None
        self._pair: tuple | None = None
        self._ready: tuple[bytes, Any] | None = None  # (latent, its program): decode_ahead's

    def latent(self, action: np.ndarray) -> np.ndarray:
        """The latent an action stands for (1 x D, float32, clipped to the box)."""
        z = np.asarray(action, np.float32).reshape(1, -1)
        return np.clip(z, -self.config.bound, self.config.bound)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        arena_seed = int(self.np_random.integers(2**31 - 1))
        obs, info = self.arena.reset(seed=arena_seed, options=options)
        self._obs = obs.copy()
        self._pair = (info["goal"], info["pose"])
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._pair is None:
            raise RuntimeError("call reset() before step()")
        z = self.latent(action)
        ready, self._ready = self._ready, None
        if ready is not None and ready[0] == z.tobytes():
            program = ready[1]
        else:
            program = canonical(self.vae.decode(z)[0])
        goal, start = self._pair
        t = rollout(program, self.arena, goal=goal, start=start, mode=self.config.mode)
        cfg = self.config
        tokens = len(program)
        shaped = (
            t.episode_return
            + cfg.control_flow_bonus * t.steps_in_control
            - cfg.token_penalty * tokens
        )
        info = {
            "program": to_text(program),
            "return": t.episode_return,
            "success": t.success,
            "crashed": t.crashed,
            "tokens": tokens,
            "steps_in_control": t.steps_in_control,
            "primitives": t.steps,
            "start": t.start,
            "final": t.final,
            "goal": t.goal,
        }
        self._pair = None
        return self._obs.copy(), float(shaped), True, False, info


def decode_ahead(envs: list[LatentProgramEnv], actions: np.ndarray) -> None:
    """Decodes ``actions`` (one a row) in one batch and hands ``envs[i]`` the program of row i
    for its next ``step`` (which decodes afresh if its action is another): a vector of these envs
    decodes ~6x faster so than one latent at a time on a CPU. The programs are those of
    one-at-a-time decoding up to float rounding (batched matrix products may round differently:
    a near-tie between tokens could then go the other way)."""
    first = envs[0]
    if any(e.vae is not first.vae or e.config.bound != first.config.bound for e in envs):
        raise ValueError("decode_ahead: the envs must share one VAE and bound")
    z = np.concatenate([e.latent(a) for e, a in zip(envs, actions, strict=True)])
    for env, zi, program in zip(envs, z, first.vae.decode(z), strict=True):
        env._ready = (zi.tobytes(), canonical(program))
