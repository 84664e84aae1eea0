"""The PPO meta-controller: stable-baselines3 wiring, checkpoints that resume, the card, loading."""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from leaps_mj.atomic import write_text
from leaps_mj.search.latent_env import LatentEnvConfig, LatentProgramEnv, decode_ahead

CARD_SCHEMA = 1
CHECKPOINT = "checkpoint.zip"  # SB3's own format, in the run directory
CARD = "card.json"  # beside it: config, VAE fingerprint, timesteps done, wall time, curve
SHIPPED = "meta_controller"  # leaps_mj/weights/meta_controller.{zip,json}


@dataclass(frozen=True)
class PPOConfig:
    """PPO on the latent env (SB3 defaults where not named)."""

    timesteps: int = 20_000
    """Program episodes to train on (one decision each)."""
    seed: int = 0
    """Seeds the policy, the envs and their episodes."""
    n_envs: int = 8
    """DummyVecEnv copies, in one process: their latents are decoded in one batch."""
    n_steps: int = 64
    """Decisions per env per rollout: a rollout is n_envs x n_steps episodes."""
    batch_size: int = 128
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.0
    """One decision per episode: nothing to discount."""
    ent_coef: float = 0.0
    log_std_init: float = 0.0
    """Initial policy std in latent units (1: samples look like the prior's)."""
    net_arch: tuple[int, ...] = (64, 64)
    checkpoint_every: int = 2048
    """Timesteps between checkpoints (each written atomically)."""
    env: LatentEnvConfig = field(default_factory=LatentEnvConfig)

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"PPOConfig.seed must be >= 0, got {self.seed}")
        ints = ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every")
        for name in ints:
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("learning_rate", "gamma", "ent_coef", "log_std_init"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"PPOConfig.{name} must be finite, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net_arch"] = list(self.net_arch)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PPOConfig:
        d = dict(d)
        env = d.pop("env", {})
        if env.get("goal") is not None:
            env["goal"] = tuple(env["goal"])
        return cls(**{**d, "net_arch": tuple(d["net_arch"])}, env=LatentEnvConfig(**env))


def _make_vec_env(vae, cfg: PPOConfig):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    class BatchDecodeVecEnv(DummyVecEnv):
        """DummyVecEnv that decodes every env's latent in one batch before stepping them (most
        of a step's time is the decode; the programs are the same up to float rounding)."""

        def step_async(self, actions: np.ndarray) -> None:
            super().step_async(actions)
            decode_ahead([e.unwrapped for e in self.envs], self.actions)

    return make_vec_env(
        lambda: LatentProgramEnv(vae, cfg.env),
        n_envs=cfg.n_envs,
        seed=cfg.seed,
        vec_env_cls=BatchDecodeVecEnv,
    )


def _callback(run_dir: Path, cfg: PPOConfig, card: dict, progress: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class Logger(BaseCallback):
        """Per-rollout return and success (curve), TensorBoard scalars, atomic checkpoints."""

        def __init__(self):
            super().__init__()
            self.returns: list[float] = []
            self.successes: list[float] = []
            self.last_save = 0
            self.bar = None
            self.t0 = time.perf_counter()

        def _on_training_start(self) -> None:
            if progress:
                from tqdm import tqdm

                self.bar = tqdm(
                    total=cfg.timesteps, initial=self.num_timesteps, unit="ep", desc="train-ppo"
                )
            self.last_save = self.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                card["env_primitives"] = card.get("env_primitives", 0) + int(info["primitives"])
                self.returns.append(float(info["return"]))
                self.successes.append(float(info["success"]))
            if self.bar is not None:
                self.bar.update(len(self.locals["infos"]))
            return True

        def _on_rollout_end(self) -> None:
            if self.returns:
                point = {
                    "timesteps": int(self.num_timesteps),
                    "return": float(np.mean(self.returns)),
                    "success": float(np.mean(self.successes)),
                }
                card["curve"].append(point)
                self.logger.record("rollout/program_return", point["return"])
                self.logger.record("rollout/program_success", point["success"])
                if self.bar is not None:
                    self.bar.set_postfix(ret=f"{point['return']:.1f}", ok=f"{point['success']:.2f}")
                self.returns, self.successes = [], []
            if self.num_timesteps - self.last_save >= cfg.checkpoint_every:
                self.save()

        def save(self) -> None:
            card["timesteps_done"] = int(self.num_timesteps)
            card["seconds"] = card.get("seconds_before", 0.0) + time.perf_counter() - self.t0
            tmp = run_dir / (CHECKPOINT + ".tmp.zip")
            self.model.save(tmp)
            os.replace(tmp, run_dir / CHECKPOINT)
            write_text(run_dir / CARD, json.dumps(card, indent=1))
            self.last_save = self.num_timesteps

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return Logger()


@dataclass(frozen=True)
class TrainedMetaController:
    run_dir: Path
    card: dict[str, Any]


def train_ppo(
    vae,
    run_dir: str | Path,
    cfg: PPOConfig,
    *,
    vae_path: str = "shipped",
    resume: bool = False,
    progress: bool = True,
) -> TrainedMetaController:
    """Trains the meta-controller; writes RUN/checkpoint.zip, RUN/card.json and TensorBoard logs.

    With ``resume`` it continues RUN/checkpoint.zip (the card's config must equal ``cfg`` but for
    ``timesteps``, which may grow).

    Raises:
        FileExistsError: RUN holds a run and ``resume`` is off.
        CheckpointError: ``resume`` and no whole checkpoint or card in RUN.
        CheckpointMismatch: the checkpoint was trained with another config or VAE.
    """
    import torch
    from stable_baselines3 import PPO

    from leaps_mj.errors import CheckpointError
    from leaps_mj.vae.checkpoint import CheckpointMismatch, check_fingerprint, fingerprint

    run_dir = Path(run_dir)
    ckpt = run_dir / CHECKPOINT
    if resume:
        if not ckpt.exists():
            raise CheckpointError(f"{ckpt}: no checkpoint to resume")
        load_sb3_policy(ckpt, "a meta-controller checkpoint")  # refuses a damaged file first
        card = read_card(run_dir / CARD)
        saved = {**card["config"], "timesteps": cfg.timesteps}
        ours = cfg.to_dict()
        if saved != ours:
            key = next(k for k in sorted(set(saved) | set(ours)) if saved.get(k) != ours.get(k))
            raise CheckpointMismatch(
                f"{run_dir}: config field {key} is {saved.get(key, '<missing>')!r} in the run but "
                f"{ours.get(key, '<missing>')!r} here"
            )
        check_fingerprint(card["vae"], vae, str(run_dir))
        card["seconds_before"] = card.get("seconds", 0.0)
    else:
        if ckpt.exists():
            raise FileExistsError(f"{run_dir}: holds a run already (resume=True continues it)")
        run_dir.mkdir(parents=True, exist_ok=True)
        card = {
            "schema_version": CARD_SCHEMA,
            "config": cfg.to_dict(),
            "vae": {**fingerprint(vae), "path": vae_path},
            "timesteps_done": 0,
            "env_primitives": 0,  # arena primitives run in training: the budget it used
            "seconds": 0.0,
            "curve": [],
        }
    torch.set_num_threads(1)
    env = _make_vec_env(vae, cfg)
    tb = str(run_dir / "tb")
    if resume:
        model = PPO.load(ckpt, env=env, device="cpu", tensorboard_log=tb)
    else:
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=cfg.n_steps,
            batch_size=cfg.batch_size,
            n_epochs=cfg.n_epochs,
            learning_rate=cfg.learning_rate,
            gamma=cfg.gamma,
            ent_coef=cfg.ent_coef,
            policy_kwargs={"net_arch": list(cfg.net_arch), "log_std_init": cfg.log_std_init},
            seed=cfg.seed,
            device="cpu",
            tensorboard_log=tb,
            verbose=0,
        )
    callback = _callback(run_dir, cfg, card, progress)
    remaining = cfg.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=callback, reset_num_timesteps=not resume, tb_log_name="ppo")
    callback.model = model
    callback.num_timesteps = model.num_timesteps
    card["config"] = cfg.to_dict()
    callback.save()
    env.close()
    return TrainedMetaController(run_dir, card)


# --- using a trained meta-controller -------------------------------------------------------


class MetaController:
    """A trained policy that maps a start observation to a latent program."""

    def __init__(self, model, card: dict[str, Any], source: str):
        self.model = model
        self.card = card
        self.source = source

    def latents(self, observations: np.ndarray) -> np.ndarray:
        """Deterministic latents (n, D) for start observations (n, obs_dim)."""
        z, _ = self.model.predict(np.asarray(observations, np.float32), deterministic=True)
        b = self.card["config"]["env"]["bound"]
        return np.clip(np.asarray(z, np.float64), -b, b)


def shipped_meta_controller_path() -> Path:
    return Path(str(resources.files("leaps_mj") / "weights" / (SHIPPED + ".zip")))


def load_meta_controller(path: str | Path | None, vae) -> MetaController:
    """Loads a meta-controller (a run directory, its checkpoint.zip, or a shipped .zip with its
    .json card beside it) and checks it was trained with ``vae``.

    Raises:
        CheckpointError: no checkpoint or card there, not an SB3 policy, a card that is not one,
            or trained with another VAE (CheckpointMismatch: the message names what differs).
    """
    from leaps_mj.errors import CheckpointError
    from leaps_mj.vae.checkpoint import check_fingerprint

    path = shipped_meta_controller_path() if path is None else Path(path)
    if path.is_dir():
        zip_path, card_path = path / CHECKPOINT, path / CARD
    else:
        zip_path = path
        card_path = path.with_suffix(".json") if path.name != CHECKPOINT else path.parent / CARD
    for p in (zip_path, card_path):
        if not p.is_file():
            raise CheckpointError(f"{p}: no such file (a meta-controller is a .zip and its card)")
    check_sb3_zip(zip_path, "a meta-controller")  # before its card: a VAE has a card too
    card = read_card(card_path)
    check_fingerprint(card.get("vae", {}), vae, str(path))
    model = load_sb3_policy(zip_path, "a meta-controller")
    want = (vae.config.latent_dim,)
    if model.action_space.shape != want:
        raise CheckpointError(
            f"{zip_path}: its actions have shape {model.action_space.shape}, the VAE's latents "
            f"{want}"
        )
    return MetaController(model, card, str(path))


def read_card(card_path: Path) -> dict[str, Any]:
    """A meta-controller's card (JSON), with the keys loading and resuming read.

    Raises:
        CheckpointError: no such file, not JSON, or a key missing (named).
    """
    from leaps_mj.errors import CheckpointError
    from leaps_mj.vae.checkpoint import require_keys

    try:
        card = json.loads(card_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CheckpointError(f"{card_path}: no such file (the run's card)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{card_path}: not a meta-controller card ({e})") from None
    require_keys(card, ("config", "vae", "curve"), str(card_path))
    require_keys(card["vae"], (), f"{card_path}: vae")
    require_keys(card["config"], ("env",), f"{card_path}: config")
    require_keys(card["config"]["env"], ("mode", "bound"), f"{card_path}: config.env")
    return card


class _Inert:
    """An optimizer for a policy that only acts (see :func:`load_sb3_policy`)."""

    def __init__(self, params, lr=None, **kwargs):
        self.state = {}

    def load_state_dict(self, state, *args, **kwargs) -> None:
        self.saved = state

    def state_dict(self) -> dict:
        return getattr(self, "saved", {})

    def zero_grad(self, *args, **kwargs) -> None:
        raise RuntimeError("this policy was loaded for acting, not training")

    step = zero_grad


def check_sb3_zip(path: str | Path, what: str) -> None:
    """Refuses, with a CheckpointError naming what is wrong, a file that is not a whole
    stable-baselines3 save: not a zip, truncated, a CRC that fails, a leaps_mj checkpoint
    (``torch.save``'s zip), a member missing, or weights that are not ``torch.save``'s."""
    import zipfile

    from leaps_mj.errors import CheckpointError
    from leaps_mj.vae.checkpoint import check_zip, is_torch_zip

    names = check_zip(path, what)
    if is_torch_zip(names):
        raise CheckpointError(f"{path}: a leaps_mj checkpoint (a VAE: search --vae), not {what}")
    missing = [m for m in ("data", "policy.pth") if m not in names]
    if missing:
        raise CheckpointError(f"{path}: not {what} (no {missing[0]!r} in the archive)")
    with zipfile.ZipFile(path) as z:
        for name in (n for n in names if n.endswith(".pth")):
            with z.open(name) as member:
                head = member.read(4)
            # what torch.save writes: a zip itself, or (before torch 1.6) a pickle
            if not (head == b"PK\x03\x04" or head[:1] == b"\x80"):
                raise CheckpointError(
                    f"{path}: not {what} (its {name} is not torch weights: damaged, or not "
                    "written by torch.save)"
                )


def load_sb3_policy(path: str | Path, what: str):
    """A stable-baselines3 PPO from its .zip for acting (``predict``), refused with a
    CheckpointError when the file is not one (:func:`check_sb3_zip`, or weights that do not
    load). Its optimizer is a stand-in that takes the saved state and does nothing:
    building torch's Adam imports ``torch._dynamo`` (1.3 s of a search's start), and a policy
    that only acts never steps it (``train-ppo --resume`` loads its checkpoint as SB3 does)."""
    import pickle
    import zipfile

    from stable_baselines3 import PPO
    from stable_baselines3.common.save_util import load_from_zip_file

    from leaps_mj.errors import CheckpointError

    check_sb3_zip(path, what)
    try:
        data, _, _ = load_from_zip_file(path, device="cpu", load_data=True)
        kwargs = dict((data or {}).get("policy_kwargs") or {}) | {"optimizer_class": _Inert}
        return PPO.load(path, device="cpu", custom_objects={"policy_kwargs": kwargs})
    except (
        ValueError,
        KeyError,
        TypeError,
        AttributeError,
        RuntimeError,
        EOFError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
    ) as e:
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        if first.startswith("Weights only load failed"):  # torch's advice is not for this file
            first = "its weights hold more than tensors, or are damaged"
        raise CheckpointError(f"{path}: not {what} ({first})") from None


def heldout_report(mc: MetaController, vae, cfg):
    """The ``eval`` yardstick for the meta-controller alone: for each start, the program it
    decodes for that start's observation runs from it (no search)."""
    from leaps_mj.dsl.printer import canonical, to_text
    from leaps_mj.search.evaluate import EvalReport, corner_starts, score_episode
    from leaps_mj.sim.env import ArenaEnv
    from leaps_mj.sim.observation import ObservationBuilder
    from leaps_mj.sim.rollout import rollout

    env = ArenaEnv(obs_mode="vector")
    pairs = corner_starts(env.layout, cfg)
    obs = ObservationBuilder(env.layout)
    z = mc.latents(np.stack([obs.vector(s, g) for g, s in pairs]))
    programs = [canonical(p) for p in vae.decode(z.astype(np.float32))]
    scores = [
        score_episode(rollout(p, env, goal=g, start=s, mode=cfg.mode), g, s, env.layout)
        for p, (g, s) in zip(programs, pairs, strict=True)
    ]
    lengths = [len(p) for p in programs]
    report = EvalReport("<meta-controller: one program per start>", cfg, scores)
    return report, {
        "mean_tokens": float(np.mean(lengths)),
        "distinct_programs": len({to_text(p) for p in programs}),
    }
