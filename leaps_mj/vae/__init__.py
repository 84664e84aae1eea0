"""The program VAE: tensors of programs, the model, training and evaluation.

What later stages use::

    from leaps_mj.vae import load_vae
    vae = load_vae()                  # the shipped weights (leaps_mj/weights/vae.pt)
    z = vae.encode(programs)          # torch.Tensor (B, 64): posterior means
    programs = vae.decode(z)          # list[Program]: greedy, grammar-masked, always valid
"""

from leaps_mj.vae.checkpoint import CheckpointMismatch, load_vae
from leaps_mj.vae.model import ProgramVAE, VAEConfig

__all__ = ["CheckpointMismatch", "ProgramVAE", "VAEConfig", "load_vae"]
