"""leaps_mj: interpretable programmatic control policies on a MuJoCo arena."""

import os

# Headless rendering by default; must happen before MuJoCo is first imported. A user's choice wins.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
