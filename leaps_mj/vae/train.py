"""Trains the program VAE on a dataset directory; checkpoints every epoch and resumes."""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from leaps_mj.atomic import write_text
from leaps_mj.dsl.dataset import read_split
from leaps_mj.vae.checkpoint import (
    CheckpointMismatch,
    check_config,
    load_checkpoint,
    model_from_checkpoint,
    save_checkpoint,
)
from leaps_mj.vae.data import TokenBatch, encode_programs, index
from leaps_mj.vae.evaluate import evaluate, json_safe
from leaps_mj.vae.model import ProgramVAE, VAEConfig, vae_loss

SCHEMA_VERSION = 1
CHECKPOINT = "checkpoint.pt"


@dataclass(frozen=True)
class TrainConfig:
    """How the VAE is trained (CleanRL-style: one flat dataclass)."""

    epochs: int = 10
    """Passes over the training split. May grow on --resume (the schedule stretches)."""
    batch_size: int = 64
    """Programs per gradient step."""
    lr: float = 5e-3
    """Peak Adam learning rate (linear warm-up, then cosine decay to lr_final)."""
    lr_final: float = 2e-5
    """Learning rate at the end of the last epoch."""
    warmup_steps: int = 2000
    """Steps of linear learning-rate warm-up (~3 epochs of the 45,000-program training split):
    with a short one, some seeds stall for good."""
    beta: float = 2e-4
    """Weight of the KL term (KL summed over latent dims, the other terms are per-token means)."""
    kl_warmup_epochs: int = 2
    """Epochs over which the KL weight rises linearly from 0 to beta."""
    param_weight: float = 10.0
    """Weight of the parameter MSE (in units of each token's range)."""
    grad_clip: float = 1.0
    """Gradient norm clip."""
    seed: int = 0
    """Seeds the initial weights, the batch order and the posterior noise of each epoch."""
    bucket: int = 64
    """Batches sorted by length within groups of this many batches (less padding)."""
    eval_programs: int = 1000
    """Validation programs decoded greedily each epoch (the full split for the final metrics)."""
    prior_samples: int = 1000
    """Prior latents decoded each epoch to judge validity."""
    num_threads: int = 2
    """torch CPU threads."""
    data: str = field(default="", compare=False)
    """Dataset directory (recorded, not compared on resume)."""

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "bucket", "num_threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup_steps", "kl_warmup_epochs", "eval_programs", "prior_samples", "seed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("lr", "lr_final", "beta", "param_weight", "grad_clip"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")


# What a checkpoint must hold to be resumed.
RESUME_KEYS = (
    "model_config",
    "train_config",
    "model_state",
    "optimizer_state",
    "epoch",
    "step",
    "history",
)

# Fields a resumed run may change.
RESUMABLE_CHANGES = ("epochs", "num_threads", "data", "eval_programs", "prior_samples")


def lr_at(step: int, total: int, c: TrainConfig) -> float:
    if step < c.warmup_steps:
        return c.lr * (step + 1) / c.warmup_steps
    frac = min(1.0, (step - c.warmup_steps) / max(1, total - c.warmup_steps))
    return c.lr_final + 0.5 * (c.lr - c.lr_final) * (1.0 + math.cos(math.pi * frac))


def batches_for_epoch(lengths: np.ndarray, c: TrainConfig, rng: np.random.Generator):
    """Index arrays of the epoch's batches: shuffled, then sorted by length within buckets."""
    order = rng.permutation(len(lengths))
    chunk = c.batch_size * c.bucket
    out = []
    for i in range(0, len(order), chunk):
        part = order[i : i + chunk]
        part = part[np.argsort(lengths[part], kind="stable")]
        out.extend(part[j : j + c.batch_size] for j in range(0, len(part), c.batch_size))
    return [out[k] for k in rng.permutation(len(out))]


def _epoch_seed(seed: int, epoch: int) -> int:
    return int(np.random.SeedSequence([seed, epoch]).generate_state(1)[0])


@dataclass(frozen=True)
class TrainResult:
    run_dir: Path
    epochs_done: int
    metrics: dict
    seconds: float


def train(
    data_dir: str | Path,
    run_dir: str | Path,
    model_config: VAEConfig | None = None,
    config: TrainConfig | None = None,
    *,
    resume: bool = False,
    progress: bool = True,
) -> TrainResult:
    """Trains (or resumes) a VAE; writes RUN/checkpoint.pt, config.json, metrics.jsonl, TB events.

    Raises:
        CheckpointMismatch: on resume, when the checkpoint's vocabulary or config differs from the
            requested one (the message names the field).
        FileExistsError: RUN already has a checkpoint and ``resume`` is False.
    """
    model_config = model_config or VAEConfig()
    config = config or TrainConfig()
    config = TrainConfig(**{**asdict(config), "data": str(data_dir)})
    run_dir = Path(run_dir)
    ckpt_path = run_dir / CHECKPOINT
    torch.set_num_threads(config.num_threads)

    start_epoch, step, history = 0, 0, []
    if resume and ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, RESUME_KEYS)
        check_config(ckpt["model_config"], model_config, "model", str(ckpt_path))
        check_config(
            ckpt["train_config"], config, "train", str(ckpt_path), ignore=RESUMABLE_CHANGES
        )
        model = model_from_checkpoint(ckpt, str(ckpt_path))
        start_epoch, step, history = ckpt["epoch"], ckpt["step"], ckpt["history"]
    elif ckpt_path.exists() and not resume:
        raise FileExistsError(f"{ckpt_path} exists: resume it, or train into another folder")
    else:
        ckpt = None
        torch.manual_seed(config.seed)  # entry point: the initial weights
        model = ProgramVAE(model_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    if ckpt is not None:
        optimizer.load_state_dict(ckpt["optimizer_state"])

    limits = (model_config.max_tokens, model_config.vocab_size)
    train_set = read_split(data_dir, "train", *limits)
    val_set = read_split(data_dir, "val", *limits)
    train_batch = encode_programs(train_set, model_config.max_tokens)
    lengths = train_batch.lengths.numpy()
    steps_per_epoch = math.ceil(len(train_set) / config.batch_size)
    total = steps_per_epoch * config.epochs

    run_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "schema_version": SCHEMA_VERSION,
        "model_config": model_config.to_dict(),
        "train_config": asdict(config),
        "train_programs": len(train_set),
        "val_programs": len(val_set),
    }
    write_text(run_dir / "config.json", json.dumps(meta, indent=2) + "\n")
    _write_metrics(run_dir, history)  # a kill between checkpoint and metrics left no extra line
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir))
    t_start = time.perf_counter()
    seconds_before = sum(h.get("seconds", 0.0) for h in history)
    metrics: dict = history[-1] if history else {}
    for epoch in range(start_epoch, config.epochs):
        t_epoch = time.perf_counter()
        rng = np.random.default_rng(_epoch_seed(config.seed, epoch))
        device = next(model.parameters()).device  # the posterior noise is drawn there
        gen = torch.Generator(device=device).manual_seed(_epoch_seed(config.seed, epoch))
        beta = config.beta * min(1.0, (epoch + 1) / max(1, config.kl_warmup_epochs))
        model.train()
        sums = np.zeros(4)
        bar = _bar(steps_per_epoch, f"epoch {epoch + 1}/{config.epochs}", progress)
        for rows in batches_for_epoch(lengths, config, rng):
            for g in optimizer.param_groups:
                g["lr"] = lr_at(step, total, config)
            batch: TokenBatch = index(train_batch, rows)
            parts = vae_loss(model(batch, generator=gen), batch, beta, config.param_weight)
            optimizer.zero_grad(set_to_none=True)
            parts.total.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            optimizer.step()
            step += 1
            sums += [p.item() for p in (parts.total, parts.token, parts.param, parts.kl)]
            if bar is not None:
                bar.update(1)
                bar.set_postfix(
                    tok=f"{parts.token:.3f}", par=f"{parts.param:.4f}", kl=f"{parts.kl:.1f}"
                )
        if bar is not None:
            bar.close()
        n = max(1, steps_per_epoch)
        eval_rows = np.arange(min(config.eval_programs, len(val_set)))
        val = evaluate(
            model,
            [val_set[i] for i in eval_rows],
            rng=np.random.default_rng(_epoch_seed(config.seed + 1, epoch)),
            prior_samples=config.prior_samples,
        )
        seconds = time.perf_counter() - t_epoch
        metrics = {
            "epoch": epoch + 1,
            "step": step,
            "seconds": round(seconds, 2),
            "lr": lr_at(step - 1, total, config),
            "beta": beta,
            "loss/total": float(sums[0] / n),
            "loss/token": float(sums[1] / n),
            "loss/param": float(sums[2] / n),
            "loss/kl": float(sums[3] / n),
            **{f"val/{k}": v for k, v in val.to_dict().items() if not isinstance(v, dict)},
        }
        history.append(metrics)
        for k, v in metrics.items():
            if k not in ("epoch", "step") and isinstance(v, float):
                writer.add_scalar(k, v, epoch + 1)
        writer.flush()
        save_checkpoint(
            ckpt_path,
            {
                "model_config": model_config.to_dict(),
                "train_config": asdict(config),
                "model_state": model.state_dict(),
                "optimizer_state": optimizer.state_dict(),
                "epoch": epoch + 1,
                "step": step,
                "history": history,
                "metrics": metrics,
            },
        )
        _write_metrics(run_dir, history)  # after the checkpoint: the two always agree
        if progress:
            print(
                f"epoch {epoch + 1}: token {metrics['loss/token']:.4f} param "
                f"{metrics['loss/param']:.5f} kl {metrics['loss/kl']:.1f} | val token_acc "
                f"{val.token_acc:.4f} program_acc {val.program_acc:.4f} param_mae "
                f"{val.param_mae:.4f} prior_valid {val.prior_valid_masked:.3f} "
                f"({seconds:.0f}s)",
                flush=True,
            )
    writer.close()
    elapsed = seconds_before + (time.perf_counter() - t_start)
    return TrainResult(run_dir, len(history), metrics, elapsed)


def _write_metrics(run_dir: Path, history: list[dict]) -> None:
    """metrics.jsonl from the checkpoint's history: one line per finished epoch, each once."""
    # JSON has no NaN: a diverged loss is written as null
    lines = (json.dumps(json_safe(m), allow_nan=False) + "\n" for m in history)
    write_text(run_dir / "metrics.jsonl", "".join(lines))


def _bar(total: int, desc: str, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="batch", dynamic_ncols=True, leave=False)


__all__ = ["CheckpointMismatch", "TrainConfig", "TrainResult", "train"]
