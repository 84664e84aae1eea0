"""leaps_mj: interpretable programmatic control policies on a MuJoCo arena."""

import os
import signal
import sys

# Headless rendering by default; must happen before MuJoCo is first imported. A user's choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")


def _interrupted_while_starting(signum, frame) -> None:
    """Ctrl-C while the ``leaps-mj`` command is still importing: the one line and status 130 a
    Ctrl-C gets later (the boundary is not up yet, and a traceback is no answer to a key)."""
    sys.stderr.write("leaps-mj: interrupted\n")
    sys.stderr.flush()
    os._exit(130)


def _is_the_command() -> bool:
    """Whether this process is ``leaps-mj`` (or ``python -m leaps_mj.cli``) starting up."""
    return os.path.basename(sys.argv[0]) == "leaps-mj" or sys.argv[:1] == ["-m"]


if _is_the_command() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
    signal.signal(signal.SIGINT, _interrupted_while_starting)  # console() puts it back

__version__ = "0.1.0"

ENVS: dict[str, str] = {"leaps_mj/Arena-v0": "leaps_mj.sim.env:ArenaEnv"}
"""Gymnasium ids and their entry points, registered on import (MuJoCo loads on first make)."""


def _register_envs() -> None:
    import gymnasium

    for env_id, entry_point in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)


_register_envs()
