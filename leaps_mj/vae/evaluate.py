"""Metrics of a VAE on a split: reconstruction accuracy, parameter error, prior validity, KL."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import parse_lenient
from leaps_mj.dsl.tokens import HAS_PARAM, MODEL_TOKENS
from leaps_mj.vae.data import TokenBatch, encode_programs, index, strictly_valid
from leaps_mj.vae.model import ProgramVAE, vae_loss

PARAM_TOKENS = tuple(t for t in MODEL_TOKENS if HAS_PARAM[t])


def json_safe(value):
    """``value`` as JSON can hold it: a float nothing measured or a diverged one (NaN, inf) is
    None (null), in nested dicts and lists too."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


@dataclass(frozen=True)
class VAEMetrics:
    """What ``leaps-mj eval-vae`` reports. Reconstructions decode the posterior mean greedily with
    the grammar mask; a position counts when it is a target token or the target's EOS."""

    programs: int
    """Programs evaluated."""
    token_acc: float
    """Greedy reconstruction: share of target positions (EOS included) decoded exactly."""
    program_acc: float
    """Greedy reconstruction: share of programs whose whole token sequence is decoded exactly."""
    token_acc_teacher_forced: float
    """Share of positions whose argmax is the target when fed the true prefix."""
    param_mae: float
    """Greedy reconstruction: mean absolute parameter error in physical units (arena units for
    MOVE and distance thresholds, rad for TURN and FACING_GOAL), over positions whose token was
    decoded exactly."""
    param_mae_by_token: dict[str, float]
    """The same per token kind."""
    loss_token: float
    """Teacher-forced cross-entropy per target token (nats), z = posterior mean."""
    loss_param: float
    """Teacher-forced parameter MSE in units of each token's range (value mapped to [0, 1]),
    z = posterior mean: the unit of the training loss ``loss/param``."""
    param_mse_physical: float
    """Teacher-forced parameter MSE in physical units (squared arena units / rad)."""
    kl: float
    """Mean KL(q(z|x) || N(0, I)) per program, summed over latent dimensions (nats)."""
    prior_samples: int
    """Latents drawn from N(0, I) to judge validity."""
    prior_valid_masked: float
    """Share of prior decodes (greedy, grammar mask) that the strict parser accepts."""
    prior_valid_unmasked: float
    """Share of prior decodes without the mask that the strict parser accepts as they are."""
    prior_unmasked_dropped: float
    """Mean tokens the lenient parser skips per unmasked prior decode."""

    def to_dict(self) -> dict:
        return asdict(self)


@torch.no_grad()
def evaluate(
    model: ProgramVAE,
    programs: Sequence[Program],
    *,
    rng: np.random.Generator,
    prior_samples: int = 1000,
    batch_size: int = 1024,
) -> VAEMetrics:
    """:class:`VAEMetrics` of ``model`` on ``programs``; ``rng`` draws the prior latents."""
    was_training = model.training
    model.eval()
    full = encode_programs(programs, model.config.max_tokens)
    sums = dict(tok=0.0, par=0.0, par_phys=0.0, kl=0.0, correct_tf=0.0, n_tok=0, n_par=0)
    recon = _Recon()
    for i in range(0, len(programs), batch_size):
        batch = index(full, torch.arange(i, min(i + batch_size, len(programs))))
        out = model(batch, sample=False)
        parts = vae_loss(out, batch, beta=0.0)
        n_tok, n_par = int(parts.token_count), int(parts.param_count)
        sums["tok"] += float(parts.token) * n_tok
        sums["par"] += float(parts.param) * n_par
        sums["kl"] += float(parts.kl) * len(batch.ids)
        sums["correct_tf"] += int(parts.token_correct)
        sums["n_tok"] += n_tok
        sums["n_par"] += n_par
        sums["par_phys"] += _physical_sq_error(out, batch)
        recon.add(batch, model.decode_tokens(out.posterior.mu))
    n = max(len(programs), 1)
    valid_m, valid_u, dropped = prior_validity(model, prior_samples, rng)
    model.train(was_training)
    return VAEMetrics(
        programs=len(programs),
        token_acc=recon.correct / max(recon.positions, 1),
        program_acc=recon.exact / n,
        token_acc_teacher_forced=sums["correct_tf"] / max(sums["n_tok"], 1),
        param_mae=recon.abs_err / max(recon.n_params, 1),
        param_mae_by_token={
            t.name: recon.abs_by[t] / recon.n_by[t] for t in PARAM_TOKENS if recon.n_by[t]
        },
        loss_token=sums["tok"] / max(sums["n_tok"], 1),
        loss_param=sums["par"] / max(sums["n_par"], 1),
        param_mse_physical=sums["par_phys"] / max(sums["n_par"], 1),
        kl=sums["kl"] / n,
        prior_samples=prior_samples,
        prior_valid_masked=valid_m,
        prior_valid_unmasked=valid_u,
        prior_unmasked_dropped=dropped,
    )


def prior_validity(
    model: ProgramVAE, n: int, rng: np.random.Generator
) -> tuple[float, float, float]:
    """Decodes n prior latents z ~ N(0, I).

    Returns:
        (share valid with the mask, share valid without it, mean tokens the lenient parser drops
        per unmasked decode).
    """
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    z = rng.standard_normal((n, model.config.latent_dim)).astype(np.float32)
    masked = model.decode_tokens(z, mask=True)
    unmasked = model.decode_tokens(z, mask=False)
    dropped = [parse_lenient(i, p).dropped for i, p in zip(*unmasked, strict=True)]
    return (
        float(strictly_valid(masked).mean()),
        float(strictly_valid(unmasked).mean()),
        float(np.mean(dropped)),
    )


def _physical_sq_error(out, batch: TokenBatch) -> float:
    from leaps_mj.vae.data import T_HAS_PARAM, to_bounded

    dev = out.param_raw.device  # the batch is data on the CPU; the model may be elsewhere
    ids = batch.ids.to(dev)
    raw = out.param_raw.gather(2, ids.unsqueeze(-1)).squeeze(-1)  # (B, T)
    err = (to_bounded(ids, raw) - batch.params.to(dev)).pow(2) * T_HAS_PARAM.to(dev)[ids]
    return float(err.sum())


class _Recon:
    """Accumulates greedy-reconstruction counts."""

    def __init__(self) -> None:
        self.correct = self.positions = self.exact = self.n_params = 0
        self.abs_err = 0.0
        self.abs_by = {t: 0.0 for t in PARAM_TOKENS}
        self.n_by = {t: 0 for t in PARAM_TOKENS}

    def add(self, batch: TokenBatch, dec) -> None:
        tgt = batch.ids.numpy()  # (B, T)
        tgt_p = batch.params.numpy()
        width = max(tgt.shape[1], dec.ids.shape[1])
        t_ids = np.zeros((len(tgt), width), np.int64)
        t_ids[:, : tgt.shape[1]] = tgt
        t_par = np.zeros((len(tgt), width), np.float32)
        t_par[:, : tgt.shape[1]] = tgt_p
        d_ids = np.zeros_like(t_ids)
        d_ids[:, : dec.ids.shape[1]] = dec.ids
        d_par = np.zeros_like(t_par)
        d_par[:, : dec.ids.shape[1]] = dec.params
        pos = np.arange(width)[None, :] < batch.lengths.numpy()[:, None]  # (B, W)
        hit = (d_ids == t_ids) & pos
        self.correct += int(hit.sum())
        self.positions += int(pos.sum())
        self.exact += int((hit | ~pos).all(1).sum())
        scored = hit & HAS_PARAM[t_ids]
        err = np.abs(d_par - t_par)
        self.abs_err += float(err[scored].sum())
        self.n_params += int(scored.sum())
        for t in PARAM_TOKENS:
            sel = scored & (t_ids == t)
            self.abs_by[t] += float(err[sel].sum())
            self.n_by[t] += int(sel.sum())


REPORT_SCHEMA = 1


def report_json(
    metrics: VAEMetrics, model_config, checkpoint: str, data: str, split: str, seed: int
) -> dict:
    """The ``leaps-mj eval-vae --json`` document (and the shipped ``vae.json``'s core): a metric
    nothing measured (no prior samples) or one that diverged is null, as JSON has no NaN."""
    return {
        "schema_version": REPORT_SCHEMA,
        "checkpoint": checkpoint,
        "data": data,
        "split": split,
        "seed": seed,
        "model_config": model_config.to_dict(),
        "metrics": json_safe(metrics.to_dict()),
    }
