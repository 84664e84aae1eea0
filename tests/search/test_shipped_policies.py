"""The shipped meta-controller and neural policy load, and fit what they were trained with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from leaps_mj.search.ppo import load_meta_controller, shipped_meta_controller_path
from leaps_mj.vae import load_vae
from leaps_mj.vae.checkpoint import CheckpointMismatch
from leaps_mj.vae.model import ProgramVAE

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_meta_controller_matches_the_shipped_vae_and_has_its_card():
    vae = load_vae()
    mc = load_meta_controller(None, vae)
    card = mc.card
    for key in ("command", "config", "timesteps_done", "env_primitives", "seconds", "curve"):
        assert key in card, key
    # SB3 finishes the rollout it is in: at most one rollout (n_envs x n_steps) past the target
    cfg = card["config"]
    assert 0 <= card["timesteps_done"] - cfg["timesteps"] < cfg["n_envs"] * cfg["n_steps"]
    for fig in card["figures"]:
        assert (ROOT / fig).is_file(), fig
    z = mc.latents(np.zeros((2, 10), np.float32))
    assert z.shape == (2, vae.config.latent_dim)
    assert len(vae.decode(z.astype(np.float32))) == 2


def test_shipped_meta_controller_refuses_another_vae_and_names_the_difference():
    from dataclasses import replace

    torch.manual_seed(0)
    other = ProgramVAE(replace(load_vae().config, latent_dim=16)).eval()
    with pytest.raises(CheckpointMismatch, match="latent_dim is 64.*this VAE's is 16"):
        load_meta_controller(shipped_meta_controller_path(), other)


def test_shipped_neural_policy_acts_on_the_arena():
    from stable_baselines3 import PPO

    from leaps_mj.search.neural import shipped_neural_path
    from leaps_mj.sim.env import ArenaEnv

    card = json.loads(shipped_neural_path().with_suffix(".json").read_text())
    assert card["env_steps"] > 0 and "command" in card
    model = PPO.load(shipped_neural_path(), device="cpu")
    env = ArenaEnv(obs_mode="vector")
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.shape == np.shape(action)
