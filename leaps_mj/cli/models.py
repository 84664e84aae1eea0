"""Commands that make the models: ``dataset``, ``train-vae``, ``eval-vae`` and ``train-ppo``."""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from leaps_mj.cli.args import (
    UsageError,
    check_writable_dir,
    float_in,
    given,
    int_in,
    positive,
    seed_value,
    threads_value,
)


@contextmanager
def _run_folder_kept_once_it_can_resume(out: Path, checkpoint: str) -> Iterator[None]:
    """A run folder this command makes goes again if the command ends (Ctrl-C, an error) before
    its first checkpoint: nothing in it could be resumed, and a rerun's TensorBoard logs would
    land beside the dead run's."""
    made = not out.exists()
    try:
        yield
    except BaseException:
        if made and not (out / checkpoint).exists():
            shutil.rmtree(out, ignore_errors=True)
        raise


def load_vae_arg(path: str | None):
    """The VAE of ``--vae`` (the shipped one when None) and its path."""
    from leaps_mj.vae.checkpoint import load_vae, shipped_weights_path

    return load_vae(path), path or str(shipped_weights_path())  # CheckpointError: exit 2


# --- dataset ----------------------------------------------------------------------------------


def _add_dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--n",
        type=int_in(1, 10_000_000),
        default=50_000,
        help="unique programs in all splits (default 50000)",
    )
    p.add_argument(
        "--seed", type=seed_value, default=0, help="sampler seed; same seed, same bytes (default 0)"
    )
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--max-tokens",
        type=int_in(1, 1024),
        default=64,
        help="longest program in tokens (default 64)",
    )
    p.add_argument(
        "--min-tokens",
        type=int_in(1, 1024),
        default=10,
        help="shortest program in tokens (default 10)",
    )
    p.add_argument(
        "--shape",
        choices=("grammar", "decision-list"),
        default="grammar",
        help="grammar: LEAPS's program distribution (default); decision-list: IF/ELSE chains "
        "of 1-5 guarded rules, the shape of a cyclic control law",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _dataset(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.dsl.dataset import DatasetConfig, write_dataset
    from leaps_mj.dsl.sampler import SamplerConfig

    if args.min_tokens > args.max_tokens:
        low, high = (
            f"--{dest.replace('_', '-')} {getattr(args, dest)}"
            + ("" if given(args, dest) else " (the default)")
            for dest in ("min_tokens", "max_tokens")
        )
        raise UsageError(
            f"leaps-mj dataset: {low} is above {high}; the shortest program cannot be longer "
            "than the longest"
        )
    try:
        sampler = SamplerConfig(
            min_tokens=args.min_tokens, max_tokens=args.max_tokens, shape=args.shape
        )
        config = DatasetConfig(n=args.n, seed=args.seed, sampler=sampler)
    except ValueError as e:
        raise UsageError(f"leaps-mj dataset: {e}") from e
    check_writable_dir(Path(args.out))
    stats = write_dataset(args.out, config, progress=not args.no_progress)  # DatasetError: exit 2
    summary = {k: stats["all"][k] for k in ("programs", "length_mean", "nested_fraction")}
    print(f"{args.out}: {json.dumps(summary)}; splits {config.split_sizes()}")
    return 0


# --- train-vae / eval-vae ---------------------------------------------------------------------


def _add_train_vae(p: argparse.ArgumentParser) -> None:
    from leaps_mj.vae.model import VAEConfig
    from leaps_mj.vae.train import TrainConfig

    t, m = TrainConfig(), VAEConfig()
    p.add_argument("--data", required=True, help="dataset directory (leaps-mj dataset)")
    p.add_argument("--out", required=True, help="run directory: checkpoint, metrics, TensorBoard")
    p.add_argument(
        "--epochs", type=int_in(1, 100_000), default=None, help=f"passes (default {t.epochs})"
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seeds weights and batches (0)")
    p.add_argument("--resume", action="store_true", help="continue OUT/checkpoint.pt")
    p.add_argument(
        "--latent-dim", type=int_in(1, 4096), default=m.latent_dim, help=f"(default {m.latent_dim})"
    )
    p.add_argument(
        "--hidden-dim", type=int_in(1, 4096), default=None, help=f"GRU size ({m.hidden_dim})"
    )
    p.add_argument(
        "--max-tokens", type=int_in(1, 1024), default=m.max_tokens, help=f"({m.max_tokens})"
    )
    p.add_argument(
        "--batch-size",
        type=int_in(1, 1_000_000),
        default=None,
        help=f"programs a step ({t.batch_size})",
    )
    p.add_argument(
        "--lr",
        type=float_in(0.0, 10.0, lo_open=True),
        default=None,
        help=f"peak learning rate ({t.lr:g})",
    )
    p.add_argument(
        "--warmup-steps",
        type=int_in(0, 10_000_000),
        default=None,
        help=f"steps of linear learning-rate warm-up ({t.warmup_steps})",
    )
    p.add_argument("--beta", type=float_in(0.0, 1e6), default=None, help=f"KL weight ({t.beta:g})")
    p.add_argument("--threads", type=threads_value, default=2, help="torch CPU threads (2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _train_vae(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.vae.model import VAEConfig
    from leaps_mj.vae.train import CHECKPOINT, TrainConfig, train

    model = replace(VAEConfig(), latent_dim=args.latent_dim, max_tokens=args.max_tokens)
    if args.hidden_dim is not None:
        model = replace(model, hidden_dim=args.hidden_dim)
    overrides = {
        "epochs": args.epochs,
        "batch_size": args.batch_size,
        "lr": args.lr,
        "beta": args.beta,
        "warmup_steps": args.warmup_steps,
    }
    try:
        config = TrainConfig(
            seed=args.seed,
            num_threads=args.threads,
            **{k: v for k, v in overrides.items() if v is not None},
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj train-vae: {e}") from e
    out = Path(args.out)
    check_writable_dir(out)  # a run directory, resumable
    if not Path(args.data).is_dir():
        what = "is a file, not a" if Path(args.data).exists() else "no such"
        raise UsageError(
            f"leaps-mj train-vae: --data {args.data}: {what} dataset directory (leaps-mj "
            "dataset --out DIR makes one)"
        )
    try:
        with _run_folder_kept_once_it_can_resume(out, CHECKPOINT):
            result = train(
                args.data, out, model, config, resume=args.resume, progress=not args.no_progress
            )
    except FileExistsError:
        raise UsageError(
            f"leaps-mj train-vae: {out / CHECKPOINT} exists: pass --resume to continue it, or "
            "another --out"
        ) from None
    print(f"{result.run_dir}: {result.epochs_done} epochs, {result.seconds:.0f}s")
    return 0


def _add_eval_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="?", default=None, help="default: the shipped VAE")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument(
        "--split", default="test", choices=("train", "val", "test"), help="(default test)"
    )
    p.add_argument("--limit", type=positive, default=None, help="evaluate the first N programs")
    p.add_argument(
        "--prior-samples",
        type=int_in(0, 10_000_000),
        default=1000,
        help="prior latents decoded to judge validity (default 1000)",
    )
    p.add_argument("--seed", type=seed_value, default=0, help="seed of the prior samples (0)")
    p.add_argument("--threads", type=threads_value, default=2, help="torch CPU threads (2)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _eval_vae(args: argparse.Namespace) -> int:
    import json

    import numpy as np
    import torch

    from leaps_mj.dsl.dataset import read_split
    from leaps_mj.vae.evaluate import evaluate, report_json

    torch.set_num_threads(args.threads)
    model, path = load_vae_arg(args.checkpoint)
    limits = (model.config.max_tokens, model.config.vocab_size)
    programs = read_split(args.data, args.split, *limits)[: args.limit]
    metrics = evaluate(
        model, programs, rng=np.random.default_rng(args.seed), prior_samples=args.prior_samples
    )
    if args.json:
        doc = report_json(metrics, model.config, path, args.data, args.split, args.seed)
        print(json.dumps(doc, allow_nan=False))
    else:
        for k, v in metrics.to_dict().items():
            print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    return 0


# --- train-ppo --------------------------------------------------------------------------------


def _add_train_ppo(p: argparse.ArgumentParser) -> None:
    from leaps_mj.search.ppo import PPOConfig

    p.add_argument("--vae", default=None, metavar="CKPT", help="VAE checkpoint (default: shipped)")
    p.add_argument("--out", required=True, metavar="RUN", help="run directory")
    p.add_argument(
        "--timesteps",
        type=positive,
        default=None,
        help=f"program episodes to train on (default {PPOConfig.timesteps})",
    )
    p.add_argument("--seed", type=seed_value, default=0, help="(default 0)")
    p.add_argument(
        "--mode",
        choices=("cyclic", "once"),
        default="cyclic",
        help="program semantics (default cyclic)",
    )
    p.add_argument("--resume", action="store_true", help="continue RUN/checkpoint.zip")
    p.add_argument(
        "--figure-episodes",
        type=int_in(0, 100_000),
        default=200,
        help="fresh episodes in final_poses.png (default 200)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _train_ppo(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.experiments.figures import meta_controller_figures
    from leaps_mj.search.latent_env import LatentEnvConfig
    from leaps_mj.search.ppo import CHECKPOINT, PPOConfig, train_ppo

    out = Path(args.out)
    check_writable_dir(out)  # a run directory, resumable
    vae, vae_path = load_vae_arg(args.vae)
    try:
        cfg = PPOConfig(seed=args.seed, env=LatentEnvConfig(mode=args.mode))
        if args.timesteps is not None:
            cfg = replace(cfg, timesteps=args.timesteps)
    except ValueError as e:
        raise UsageError(f"leaps-mj train-ppo: {e}") from e
    try:
        with _run_folder_kept_once_it_can_resume(out, CHECKPOINT):
            run = train_ppo(
                vae,
                out,
                cfg,
                vae_path=vae_path,
                resume=args.resume,
                progress=not args.no_progress,
            )
    except FileExistsError:
        raise UsageError(
            f"leaps-mj train-ppo: {out}: holds a run already (--resume continues it)"
        ) from None
    meta_controller_figures(vae, run.run_dir, run.card, args.figure_episodes, args.seed)
    last = run.card["curve"][-1] if run.card["curve"] else {"return": float("nan"), "success": 0}
    print(
        f"{run.run_dir}: {run.card['timesteps_done']} episodes in {run.card['seconds']:.0f}s; "
        f"last rollout return {last['return']:.2f}, success {100 * last['success']:.1f}%"
    )
    return 0


COMMANDS = {
    "dataset": (
        "sample a program dataset from the grammar (50,000 unique programs by default): "
        "train/val/test splits and their stats",
        _add_dataset,
        _dataset,
    ),
    "train-vae": (
        "train the program VAE on a dataset; checkpoints every epoch, --resume continues",
        _add_train_vae,
        _train_vae,
    ),
    "eval-vae": (
        "judge a VAE checkpoint (the shipped one by default) on a dataset split: token and "
        "whole-program accuracy, parameter error, valid decodes from the prior",
        _add_eval_vae,
        _eval_vae,
    ),
    "train-ppo": (
        "train the PPO meta-controller that proposes latent programs (on the shipped VAE by "
        "default); checkpoints as it goes, --resume continues",
        _add_train_ppo,
        _train_ppo,
    ),
}
