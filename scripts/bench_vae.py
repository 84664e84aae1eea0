"""Benchmarks the program VAE: batched greedy decoding with the grammar mask, and training time.

Prints, measured in one run (targets of issue 5 in brackets):
  - programs/s of batched greedy decoding from prior latents with the grammar mask, to tokens and
    to Program objects (strict parse included) [>= 5,000 programs/s on 2 cores];
  - the same without the mask (lenient parse), and the rate of encoding programs;
  - with --data DIR (default data/programs when it exists): masked decoding of the test split's
    own latents (dataset-like lengths, mean 36 tokens, against 54 for prior samples);
  - the training time recorded with the weights (leaps_mj/weights/vae.json, made by
    scripts/train_shipped.sh) [<= 20 minutes on 2 cores].

Usage: .venv/bin/python scripts/bench_vae.py [--checkpoint CKPT] [--n 10000] [--batch 2000]
       [--threads 2] [--rounds 3] [--data DIR] [--json]
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from machine import describe  # scripts/machine.py

from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser, int_in, seed_value, threads_value
from leaps_mj.vae.checkpoint import load_vae, shipped_weights_path
from leaps_mj.vae.data import to_programs

SCHEMA_VERSION = 1
DECODE_TARGET = 5000.0  # programs/s
TRAIN_TARGET = 20 * 60.0  # seconds


def best_rate(fn, n: int, rounds: int) -> float:
    """Items per second of the fastest of ``rounds`` runs (the machine is shared)."""
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return n / best


def main() -> int:
    ap = Parser(prog="bench_vae.py", description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="default: the shipped VAE")
    ap.add_argument("--n", type=int_in(1), default=10_000, help="latents decoded per round")
    ap.add_argument("--batch", type=int_in(1), default=2000, help="decode batch size")
    ap.add_argument("--threads", type=threads_value, default=2)
    ap.add_argument("--rounds", type=int_in(1), default=3)
    ap.add_argument("--seed", type=seed_value, default=0)
    ap.add_argument("--data", default="data/programs", help="dataset for the test-split rate")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = load_vae(args.checkpoint)
    rng = np.random.default_rng(args.seed)
    z = torch.from_numpy(rng.standard_normal((args.n, model.config.latent_dim)).astype(np.float32))

    def decode_tokens(mask: bool):
        return [
            model.decode_tokens(z[i : i + args.batch], mask=mask)
            for i in range(0, args.n, args.batch)
        ]

    decoded = decode_tokens(True)
    lengths = np.concatenate([(d.ids > 1).sum(1) for d in decoded])
    programs = [p for d in decoded for p in to_programs(d)]
    rates = {
        "decode_masked_tokens": best_rate(lambda: decode_tokens(True), args.n, args.rounds),
        "decode_masked_programs": best_rate(
            lambda: model.decode(z, batch_size=args.batch), args.n, args.rounds
        ),
        "decode_unmasked_programs": best_rate(
            lambda: model.decode(z, mask=False, batch_size=args.batch), args.n, args.rounds
        ),
        "encode_programs": best_rate(lambda: model.encode(programs), args.n, args.rounds),
    }
    test_split = Path(args.data) / "test.txt"
    if test_split.exists():
        from leaps_mj.dsl.dataset import read_split

        test = read_split(args.data, "test")
        z_test = model.encode(test)
        rates["decode_test_latents_tokens"] = best_rate(
            lambda: [
                model.decode_tokens(z_test[i : i + args.batch])
                for i in range(0, len(test), args.batch)
            ],
            len(test),
            args.rounds,
        )
        rates["decode_test_latents_programs"] = best_rate(
            lambda: model.decode(z_test, batch_size=args.batch), len(test), args.rounds
        )
    info_path = (
        shipped_weights_path().with_suffix(".json")
        if args.checkpoint is None
        else Path(args.checkpoint).with_name("eval_test.json")
    )
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    train_s = info.get("train_seconds")
    report = {
        "schema_version": SCHEMA_VERSION,
        "machine": describe(),
        "checkpoint": args.checkpoint or str(shipped_weights_path()),
        "threads": args.threads,
        "n": args.n,
        "batch": args.batch,
        "mean_decoded_tokens": float(lengths.mean()),
        "rates_per_s": {k: round(v, 1) for k, v in rates.items()},
        "decode_target_per_s": DECODE_TARGET,
        "decode_tokens_ratio_to_target": round(rates["decode_masked_tokens"] / DECODE_TARGET, 2),
        "decode_programs_ratio_to_target": round(
            rates["decode_masked_programs"] / DECODE_TARGET, 2
        ),
        "train_seconds": train_s,
        "train_wall_seconds_last_run": info.get("train_wall_seconds_last_run"),
        "train_target_s": TRAIN_TARGET,
    }
    if args.json:
        print(json.dumps(report))
        return 0
    print(
        f"VAE {report['checkpoint']} ({args.threads} threads, batches of {args.batch}, "
        f"best of {args.rounds})"
    )
    print(f"  mean decoded program length: {lengths.mean():.1f} tokens")
    for k, v in rates.items():
        print(f"  {k:26s} {v:10.0f} /s")
    print(
        f"  masked decode vs target {DECODE_TARGET:.0f}/s: tokens "
        f"{report['decode_tokens_ratio_to_target']:.2f}x, Program objects "
        f"{report['decode_programs_ratio_to_target']:.2f}x (the strict parse is included)"
    )
    if train_s is None:
        print(f"  training time: unknown (no {info_path})")
    else:
        print(
            f"  training time: {train_s:.0f}s summed over epochs (target {TRAIN_TARGET:.0f}s: "
            f"{train_s / TRAIN_TARGET:.2f} of it); wall {info.get('train_wall_seconds_last_run')}s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "bench_vae.py"))
