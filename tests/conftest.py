"""Test set-up: import leaps_mj before any test module imports MuJoCo.

MuJoCo picks its OpenGL backend from MUJOCO_GL when it is first imported; leaps_mj sets the
default (egl) on import, so it has to come first for the render test to find a context.
"""

import leaps_mj  # noqa: F401
