"""Tiny configs and programs for the VAE tests (small enough to train in seconds)."""

from __future__ import annotations

import numpy as np

from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.vae.model import VAEConfig

TINY = VAEConfig(latent_dim=16, embed_dim=16, hidden_dim=64, max_tokens=24)
TINY_SAMPLER = SamplerConfig(min_tokens=4, max_tokens=20)


def sample_programs(n: int, seed: int):
    sampler = ProgramSampler(TINY_SAMPLER)
    rng = np.random.default_rng(seed)
    return [sampler.sample(rng) for _ in range(n)]
