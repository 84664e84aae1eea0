"""Episodes run for figures: the meta-controller's own programs on fresh starts."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import numpy as np

from leaps_mj.search.latent_env import LatentEnvConfig, LatentProgramEnv
from leaps_mj.search.ppo import MetaController, load_meta_controller
from leaps_mj.search.search import HELDOUT_OFFSET
from leaps_mj.sim.variants import BASE
from leaps_mj.viz import plots


class FinalPose(NamedTuple):
    """Where a meta-controller's own program ended an episode, and whether it reached the goal."""

    final: tuple[float, float, float]
    success: bool


def meta_controller_finals(mc: MetaController, vae, seeds: Iterable[int]) -> list[FinalPose]:
    """The meta-controller's own program (one latent per start, no search) from the start each
    seed draws: the reference's PPO quiver plot."""
    env_cfg = mc.card["config"]["env"]
    env = LatentProgramEnv(vae, LatentEnvConfig(mode=env_cfg["mode"], bound=env_cfg["bound"]))
    out = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        _, _, _, _, info = env.step(mc.latents(obs[None])[0])
        out.append(FinalPose(tuple(info["final"]), bool(info["success"])))
    return out


def meta_controller_figures(vae, run_dir: Path, card: dict, episodes: int, seed: int) -> None:
    """``training_curve.png`` and ``final_poses.png`` of a meta-controller run: the final poses
    of its own programs on ``episodes`` fresh episodes, from starts training never drew."""
    plots.training_curve(card["curve"], run_dir / "training_curve.png", "meta-controller (PPO)")
    mc = load_meta_controller(run_dir, vae)
    finals = meta_controller_finals(mc, vae, (seed + HELDOUT_OFFSET + i for i in range(episodes)))
    if finals:
        wins = np.array([f.success for f in finals])
        plots.final_poses(
            np.array([f.final for f in finals]),
            wins,
            BASE.layout,
            run_dir / "final_poses.png",
            f"meta-controller, {episodes} fresh episodes: {100 * np.mean(wins):.1f}% success",
        )
