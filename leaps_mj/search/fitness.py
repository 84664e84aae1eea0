"""What a search optimises: the fitness of a program on its training episodes, and its config."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.interpreter import MODES
from leaps_mj.sim.cases import TRAIN_ON

PHYSICS = ("kinematic", "mujoco")


@dataclass(frozen=True)
class FitnessConfig:
    """What a search optimises: the mean over a fixed set of training starts (common random
    numbers: every candidate meets the same starts)."""

    per_corner: int = 64
    """Training starts per goal corner searched."""
    blocked_share: float = 0.5
    """Share of each corner's training starts whose straight path the obstacle blocks: a few
    random starts often hold none, and the search would never be paid for the detour."""
    success_bonus: float = 20.0
    """Fitness = mean return + success_bonus x success rate: the return barely separates a near
    miss from a success (the goal bonus is earned only on arrival)."""
    token_penalty: float = 0.05
    """Fitness lost per token of the program: a length prior, so that of two programs that do
    equally well the shorter wins."""
    mode: str = "cyclic"
    """``once`` (the reference) or ``cyclic`` program semantics."""
    seed: int = 0
    """Seeds the training starts."""
    physics: str = "kinematic"
    """``kinematic``: candidates run by the arena's substep rules in closed form
    (:mod:`leaps_mj.sim.kinematic`), compiled (:mod:`leaps_mj.sim.compiled`; episodes whose
    coverage a refinement asks for run in Python); ``mujoco``: by MuJoCo itself. The closed form
    is a model of MuJoCo's result, hundreds of times cheaper; the best program is scored by
    MuJoCo either way."""
    train_on: str = "corners"
    """Where training episodes come from: ``corners`` (the arena's goal corners), ``layouts``
    (every generalisation case in turn: goals anywhere, moved, extra and resized arenas,
    passages) or one case alone by its name (``goals``: goal points anywhere in the free space;
    ``extra``, ...); see :mod:`leaps_mj.sim.cases`."""

    def __post_init__(self) -> None:
        if self.per_corner < 1:
            raise ValueError(f"per_corner must be >= 1, got {self.per_corner}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if not 0.0 <= self.blocked_share <= 1.0:
            raise ValueError(f"blocked_share must be in [0, 1], got {self.blocked_share}")
        for name in ("success_bonus", "token_penalty"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {self.physics!r}")
        if self.train_on not in TRAIN_ON:
            raise ValueError(f"train_on must be one of {TRAIN_ON}, got {self.train_on!r}")


@dataclass(frozen=True)
class ProgramScore:
    """A program's record on the training starts."""

    fitness: float
    mean_return: float
    success_rate: float


@dataclass
class Found:
    """A program a search stage found, with its latent (None once edited or tuned) and score."""

    program: Program
    z: np.ndarray | None
    score: ProgramScore
