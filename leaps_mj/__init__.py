"""leaps_mj: interpretable programmatic control policies on a MuJoCo arena."""

import os

# Headless rendering by default; must happen before MuJoCo is first imported. A user's choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"

ENVS: dict[str, str] = {"leaps_mj/Arena-v0": "leaps_mj.sim.env:ArenaEnv"}
"""Gymnasium ids and their entry points, registered on import (MuJoCo loads on first make)."""


def _register_envs() -> None:
    import gymnasium

    for env_id, entry_point in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_envs()
