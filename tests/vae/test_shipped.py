"""The shipped VAE (leaps_mj/weights/vae.pt) fits this code's vocabulary and decodes well."""

from __future__ import annotations

import json

import numpy as np

from leaps_mj.dsl.sampler import ProgramSampler
from leaps_mj.vae.checkpoint import load_checkpoint, load_vae, shipped_weights_path, vocabulary


def test_shipped_weights_match_the_vocabulary() -> None:
    """Fails when the vocabulary changed after training: rerun scripts/train_shipped.sh."""
    path = shipped_weights_path()
    assert path.exists(), f"{path} missing: run scripts/train_shipped.sh"
    data = load_checkpoint(path)  # raises CheckpointMismatch naming the field on a mismatch
    assert data["vocabulary"] == vocabulary()
    assert "optimizer_state" not in data
    assert path.stat().st_size < 8_000_000
    info = json.loads(path.with_suffix(".json").read_text())
    assert info["model_config"] == data["model_config"]


def test_shipped_vae_decodes_and_reconstructs() -> None:
    vae = load_vae()
    rng = np.random.default_rng(0)
    z = rng.standard_normal((64, vae.config.latent_dim)).astype(np.float32)
    assert len(vae.decode(z)) == 64  # strict parse of every masked decode
    sampler = ProgramSampler()
    programs = [sampler.sample(rng) for _ in range(50)]  # fresh draws, not the training set
    back = vae.decode(vae.encode(programs))
    pairs = zip(programs, back, strict=True)
    exact = np.mean([np.array_equal(a.to_tokens().ids, b.to_tokens().ids) for a, b in pairs])
    assert exact >= 0.8, exact
