"""Decoding follows the model's device: every tensor it makes names that device.

These machines have no GPU, so the test cannot move the model; instead a TorchFunctionMode
records every factory call during decoding. A factory call without ``device=`` would put its
tensor on the CPU whatever the model's device, and fail on a GPU at the first mixed operation."""

from __future__ import annotations

import numpy as np
import torch
from torch.overrides import TorchFunctionMode

from leaps_mj.vae.checkpoint import load_vae

FACTORIES = {
    torch.zeros,
    torch.ones,
    torch.full,
    torch.empty,
    torch.tensor,
    torch.as_tensor,
    torch.arange,
    torch.randn,
    torch.rand,
    torch.randint,
    torch.eye,
    torch.linspace,
}


class FactoryCalls(TorchFunctionMode):
    """Records (factory name, device argument) for each tensor made from scratch; torch.from_numpy
    (always the CPU, and not seen by modes) is recorded through a patch."""

    def __init__(self, monkeypatch) -> None:
        super().__init__()
        self.calls: list[tuple[str, object]] = []
        original = torch.from_numpy

        def from_numpy(a):
            self.calls.append(("from_numpy", None))
            return original(a)

        monkeypatch.setattr(torch, "from_numpy", from_numpy)

    def __torch_function__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in FACTORIES:
            self.calls.append((func.__name__, kwargs.get("device")))
        return func(*args, **kwargs)


def test_the_recorder_sees_a_factory_without_a_device(monkeypatch):
    """The test below could not fail if the mode missed factory calls."""
    with FactoryCalls(monkeypatch) as rec:
        torch.zeros(3)
        torch.from_numpy(np.zeros(2))
    assert rec.calls == [("zeros", None), ("from_numpy", None)]


def test_every_tensor_made_while_decoding_names_the_models_device(monkeypatch):
    model = load_vae()
    device = next(model.parameters()).device
    z = np.random.default_rng(0).standard_normal((5, model.config.latent_dim))
    with FactoryCalls(monkeypatch) as rec:
        model.decode(z)
        model.decode(z, greedy=False, rng=np.random.default_rng(1))
        model.decode(torch.zeros(2, model.config.latent_dim, device=device), max_tokens=12)
    assert rec.calls, "decoding made no tensor at all: the recorder is not seeing calls"
    stray = [(name, dev) for name, dev in rec.calls if dev is None or torch.device(dev) != device]
    assert stray == []
