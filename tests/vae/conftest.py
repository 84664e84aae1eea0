"""Shared fixtures: small programs and a small model, so the VAE tests run in seconds."""

from __future__ import annotations

import pytest
import torch

from leaps_mj.vae.model import ProgramVAE

from .tiny import TINY, sample_programs


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.fixture
def programs():
    return sample_programs(32, seed=0)


@pytest.fixture
def tiny_model() -> ProgramVAE:
    torch.manual_seed(0)
    return ProgramVAE(TINY).eval()
