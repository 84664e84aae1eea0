"""The DRL baseline: an SB3 PPO policy acting on primitives, judged with the same yardstick."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np

from leaps_mj.search.evaluate import EvalConfig, EvalReport, corner_starts, score_episode

SHIPPED = "ppo_neural.zip"  # leaps_mj/weights/
RESULT_SCHEMA = 1
"""Of a neural baseline's ``result.json``."""
TRAINED_FILES = ("policy.zip", "training_curve.png")
"""What a run that trains a policy writes beside its result.json."""


@dataclass(frozen=True)
class NeuralConfig:
    """PPO MlpPolicy on ``leaps_mj/Arena-v0`` with vector observations."""

    env_steps: int = 300_000
    """Primitives to train on (the budget the pipeline is compared at)."""
    seed: int = 0
    n_envs: int = 8
    n_steps: int = 256
    batch_size: int = 256
    goals: tuple[tuple[float, float], ...] | None = None
    """Train on one corner (a fixed goal) or None: a random corner per episode."""

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"NeuralConfig.seed must be >= 0, got {self.seed}")
        for name in ("env_steps", "n_envs", "n_steps", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"NeuralConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.goals is not None and len(self.goals) != 1:
            raise ValueError("the neural baseline trains on one corner or on all of them")


def train_neural(cfg: NeuralConfig, progress: bool = False):
    """Trains the policy; returns (model, seconds, curve) with the curve as rollout means."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv

    from leaps_mj.sim.env import ArenaEnv

    torch.set_num_threads(1)
    goal = cfg.goals[0] if cfg.goals else None
    env = make_vec_env(
        lambda: ArenaEnv(obs_mode="vector", goal=goal),
        n_envs=cfg.n_envs,
        seed=cfg.seed,
        vec_env_cls=DummyVecEnv,
    )
    curve: list[dict] = []

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.rets, self.wins, self.acc = [], [], np.zeros(cfg.n_envs)

        def _on_step(self) -> bool:
            self.acc += self.locals["rewards"]
            for i, done in enumerate(self.locals["dones"]):
                if done:
                    self.rets.append(self.acc[i])
                    self.wins.append(bool(self.locals["infos"][i].get("success")))
                    self.acc[i] = 0.0
            return True

        def _on_rollout_end(self) -> None:
            if self.rets:
                curve.append(
                    {
                        "timesteps": int(self.num_timesteps),
                        "return": float(np.mean(self.rets)),
                        "success": float(np.mean(self.wins)),
                    }
                )
                self.rets, self.wins = [], []

    model = PPO(
        "MlpPolicy",
        env,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )
    # A logger with no outputs: SB3's default one makes an empty /tmp/SB3-<date> folder per run.
    model.set_logger(Logger(folder=None, output_formats=[]))
    t0 = time.perf_counter()
    model.learn(cfg.env_steps, callback=Curve(), progress_bar=progress)
    return model, time.perf_counter() - t0, curve


def shipped_neural_path() -> Path:
    return Path(str(resources.files("leaps_mj") / "weights" / SHIPPED))


def load_policy(path: str):
    """A policy for ``leaps_mj/Arena-v0`` (vector observations), refused if it is not one.

    Raises:
        CheckpointError: Not a stable-baselines3 PPO policy, or one with other spaces.
    """
    from leaps_mj.errors import CheckpointError
    from leaps_mj.search.ppo import load_sb3_policy
    from leaps_mj.sim.env import ArenaEnv

    model = load_sb3_policy(path, "a stable-baselines3 PPO policy")
    env = ArenaEnv(obs_mode="vector")
    for name in ("observation_space", "action_space"):
        theirs, ours = getattr(model, name), getattr(env, name)
        if theirs.shape != ours.shape:
            raise CheckpointError(
                f"{path}: its {name} has shape {theirs.shape}, leaps_mj/Arena-v0's {ours.shape}"
            )
    return model


def neural_result(
    cfg: NeuralConfig,
    goals,
    report: EvalReport,
    policy: str,
    seconds: float | None,
    curve: list,
    trained: bool,
) -> dict:
    """A neural baseline's ``result.json``: its config, budget, training curve and held-out
    report (its episodes left out)."""
    heldout = report.to_json()
    heldout.pop("episodes")
    return {
        "schema_version": RESULT_SCHEMA,
        "method": "ppo-neural",
        "goals": [list(g) for g in goals],
        "seed": cfg.seed,
        "config": asdict(cfg),
        "policy": policy,
        "env_steps": cfg.env_steps if trained else None,
        "seconds": seconds,
        "curve": curve,
        "heldout": heldout,
    }


class _Episode(NamedTuple):
    """What the yardstick reads of an episode (a Trajectory has the same fields)."""

    episode_return: float
    success: bool
    crashed: bool
    steps: int
    path_length: float
    poses: np.ndarray | None = None


def policy_episode(model, env, goal, start) -> _Episode:
    """One deterministic episode of an SB3 policy on primitives from ``start`` to ``goal``."""
    obs, _ = env.reset(options={"goal": list(goal), "start": list(start)})
    poses, total, info, done = [tuple(start)], 0.0, {}, False
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(action)
        total += r
        poses.append(info["pose"])
        done = term or trunc
    xy = np.asarray(poses)[:, :2]
    return _Episode(
        episode_return=total,
        success=bool(info.get("success")),
        crashed=bool(info.get("crashed")),
        steps=len(poses) - 1,
        path_length=float(np.hypot(*np.diff(xy, axis=0).T).sum()),
        poses=np.asarray(poses, float),
    )


def evaluate_policy(model, cfg: EvalConfig) -> EvalReport:
    """The ``eval`` yardstick for a policy on primitives: the same starts as for a program."""
    from leaps_mj.sim.env import ArenaEnv

    env = ArenaEnv(obs_mode="vector", arena=cfg.arena.arena() if cfg.arena is not None else None)
    scores = [
        score_episode(policy_episode(model, env, goal, start), goal, start, env.layout)
        for goal, start in corner_starts(env.layout, cfg)
    ]
    return EvalReport("<neural policy: SB3 PPO MlpPolicy on primitives>", cfg, scores)
