"""The meta-controller's env passes both checkers; a tiny PPO run trains, resumes and loads."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from leaps_mj.dsl.printer import canonical
from leaps_mj.search.latent_env import LatentEnvConfig, LatentProgramEnv
from leaps_mj.search.ppo import PPOConfig, load_meta_controller, train_ppo
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout
from leaps_mj.vae.checkpoint import CheckpointMismatch
from leaps_mj.vae.model import ProgramVAE, VAEConfig

TINY = VAEConfig(latent_dim=8, embed_dim=8, hidden_dim=32, max_tokens=24)


@pytest.fixture
def vae():
    torch.set_num_threads(1)
    torch.manual_seed(0)
    return ProgramVAE(TINY).eval()


def test_latent_env_passes_gymnasium_and_sb3_checkers(vae):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the [-3, 3] box is not normalised: a recommendation
        check_env(LatentProgramEnv(vae), skip_render_check=True)
        sb3_check_env(LatentProgramEnv(vae))


def test_a_step_is_one_program_episode_from_the_start_observed(vae):
    env = LatentProgramEnv(vae, LatentEnvConfig(mode="cyclic"))
    obs, info = env.reset(seed=4)
    z = np.random.default_rng(0).standard_normal(TINY.latent_dim).astype(np.float32)
    obs2, reward, terminated, truncated, step = env.step(z)
    assert terminated and not truncated and np.array_equal(obs, obs2)
    program = canonical(vae.decode(z[None])[0])  # the text the env reports is what ran
    t = rollout(
        program, ArenaEnv(obs_mode="vector"), goal=info["goal"], start=info["pose"], mode="cyclic"
    )
    assert reward == pytest.approx(t.episode_return) == pytest.approx(step["return"])
    assert step["success"] == t.success and step["tokens"] == len(program)
    assert step["start"] == tuple(info["pose"])
    # shaping is named, off by default, and never part of the reported return
    shaped = LatentProgramEnv(vae, LatentEnvConfig(mode="cyclic", token_penalty=1.0))
    shaped.reset(seed=4)
    _, r2, *_, info2 = shaped.step(z)
    assert r2 == pytest.approx(reward - len(program)) and info2["return"] == step["return"]


def test_the_training_vec_env_decodes_in_one_batch_what_each_env_would_alone(vae):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from leaps_mj.search.ppo import _make_vec_env

    cfg = PPOConfig(n_envs=4, seed=3)
    batched, alone = _make_vec_env(vae, cfg), _make_vec_env(vae, cfg)
    batched.reset(), alone.reset()
    rng = np.random.default_rng(1)
    calls = []
    decode = vae.decode
    vae.decode = lambda z, **kw: calls.append(len(z)) or decode(z, **kw)
    try:
        for _ in range(3):  # episodes end after one step: the vec envs reset themselves
            actions = rng.uniform(-4, 4, (4, TINY.latent_dim)).astype(np.float32)  # some clip
            *_, infos = batched.step(actions)
            assert calls[-1:] == [4]
            DummyVecEnv.step_async(alone, actions)  # the plain vec env: each env decodes alone
            *_, solo = alone.step_wait()
            assert calls[-4:] == [1, 1, 1, 1]
            assert [i["program"] for i in infos] == [i["program"] for i in solo]
            assert [i["return"] for i in infos] == [i["return"] for i in solo]
    finally:
        vae.decode = decode


def test_tiny_ppo_trains_resumes_loads_and_checks_its_vae(vae, tmp_path):
    cfg = PPOConfig(
        timesteps=32, n_envs=2, n_steps=8, batch_size=8, n_epochs=1, checkpoint_every=16
    )
    run = train_ppo(vae, tmp_path / "run", cfg, progress=False)
    assert run.card["timesteps_done"] == 32 and len(run.card["curve"]) == 2
    assert (tmp_path / "run" / "checkpoint.zip").is_file()
    assert list((tmp_path / "run" / "tb").iterdir())
    with pytest.raises(FileExistsError):
        train_ppo(vae, tmp_path / "run", cfg, progress=False)
    more = train_ppo(
        vae,
        tmp_path / "run",
        PPOConfig(**{**cfg.__dict__, "timesteps": 48}),
        resume=True,
        progress=False,
    )
    assert more.card["timesteps_done"] == 48 and len(more.card["curve"]) == 3
    card = json.loads((tmp_path / "run" / "card.json").read_text())
    assert card["timesteps_done"] == 48
    mc = load_meta_controller(tmp_path / "run", vae)
    z = mc.latents(np.zeros((3, 10), np.float32))
    assert z.shape == (3, TINY.latent_dim) and np.all(np.abs(z) <= 3.0)
    torch.manual_seed(1)
    other = ProgramVAE(TINY).eval()
    with pytest.raises(CheckpointMismatch, match="another VAE"):
        load_meta_controller(tmp_path / "run", other)
    wider = ProgramVAE(VAEConfig(**{**TINY.to_dict(), "latent_dim": 4})).eval()
    with pytest.raises(CheckpointMismatch, match="latent_dim is 8"):
        load_meta_controller(tmp_path / "run", wider)
    with pytest.raises(CheckpointMismatch, match="n_steps"):
        train_ppo(
            vae,
            tmp_path / "run",
            PPOConfig(**{**cfg.__dict__, "n_steps": 4}),
            resume=True,
            progress=False,
        )


def test_a_policy_loaded_for_acting_acts_as_sb3_loads_it_and_cannot_be_trained():
    from stable_baselines3 import PPO

    from leaps_mj.search.ppo import load_sb3_policy, shipped_meta_controller_path

    path = shipped_meta_controller_path()
    ours, theirs = load_sb3_policy(path, "a meta-controller"), PPO.load(path, device="cpu")
    obs = np.random.default_rng(0).standard_normal((8, *theirs.observation_space.shape))
    obs = obs.astype(np.float32)
    assert np.array_equal(
        ours.predict(obs, deterministic=True)[0], theirs.predict(obs, deterministic=True)[0]
    )
    with pytest.raises(RuntimeError, match="for acting"):
        ours.policy.optimizer.step()
