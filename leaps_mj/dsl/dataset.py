"""Writes and reads program datasets: unique sampled programs split into train / val / test.

Format of a dataset directory (``SCHEMA_VERSION`` 1):

- ``train.txt``, ``val.txt``, ``test.txt``: one program per line in its canonical one-line form
  (:func:`leaps_mj.dsl.printer.to_line`, parameters with 3 decimals, statements separated by
  ``"; "``), which :func:`leaps_mj.dsl.parser.parse` reads back exactly. UTF-8, ``\\n`` endings.
- ``config.json``: the dataset and sampler configuration, seed, vocabulary version.
- ``stats.json``: per split and overall, program length histogram, token frequencies, nesting
  depth histogram.

The same config (seed included) gives the same bytes.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from leaps_mj.atomic import interrupts_held, write_text
from leaps_mj.dsl.ast import Program, depth
from leaps_mj.dsl.parser import ParseError, parse
from leaps_mj.dsl.printer import to_line
from leaps_mj.dsl.sampler import ProgramSampler, SamplerConfig
from leaps_mj.dsl.tokens import MODEL_TOKENS, VOCAB_VERSION, Tok
from leaps_mj.errors import DatasetError

SCHEMA_VERSION = 1
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset is made of."""

    n: int = 50_000
    """Unique programs in all splits together."""
    seed: int = 0
    """Seed of the sampler's generator: the same seed gives the same files, byte for byte."""
    val_fraction: float = 0.05
    """Share of the programs in the validation split."""
    test_fraction: float = 0.05
    """Share in the test split; the rest is training data."""
    sampler: SamplerConfig = field(default_factory=SamplerConfig)
    """How programs are drawn."""
    max_draws_per_program: int = 100
    """Give up (RuntimeError) after ``n`` times this many draws: the grammar is too narrow to
    give ``n`` unique programs."""

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be >= 1, got {self.n}")
        if not (
            self.val_fraction >= 0
            and self.test_fraction >= 0
            and self.val_fraction + self.test_fraction < 1
        ):
            raise ValueError("val_fraction and test_fraction must be >= 0 and sum to < 1")

    def split_sizes(self) -> dict[str, int]:
        n_val = round(self.n * self.val_fraction)
        n_test = round(self.n * self.test_fraction)
        return {"train": self.n - n_val - n_test, "val": n_val, "test": n_test}


def sample_unique(
    config: DatasetConfig, rng: np.random.Generator, progress: bool = False
) -> tuple[list[Program], int]:
    """Draws programs until ``config.n`` distinct canonical texts; returns them and the number of
    duplicate draws that were dropped."""
    sampler = ProgramSampler(config.sampler)
    seen: set[str] = set()
    programs: list[Program] = []
    duplicates = 0
    bar = _progress(config.n, progress)
    for _ in range(config.n * config.max_draws_per_program):
        if len(programs) == config.n:
            break
        p = sampler.sample(rng)
        key = to_line(p)
        if key in seen:
            duplicates += 1
            continue
        seen.add(key)
        programs.append(p)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if len(programs) < config.n:
        raise DatasetError(
            f"only {len(programs)} unique programs of {config.n} after "
            f"{config.n * config.max_draws_per_program} draws: ask for fewer (--n) or allow "
            "longer ones (--max-tokens)"
        )
    return programs, duplicates


def split(programs: list[Program], config: DatasetConfig) -> dict[str, list[Program]]:
    """Cuts the (already random) draw order into train, val and test."""
    sizes = config.split_sizes()
    a, b = sizes["train"], sizes["train"] + sizes["val"]
    return {"train": programs[:a], "val": programs[a:b], "test": programs[b:]}


def program_stats(programs: list[Program]) -> dict:
    """Length histogram, token frequencies and nesting depths of a list of programs."""
    lengths: Counter[int] = Counter()
    depths: Counter[int] = Counter()
    tokens: Counter[str] = Counter()
    for p in programs:
        ids = p.to_tokens().ids
        lengths[len(ids)] += 1
        depths[depth(p.body)] += 1
        tokens.update(Tok(int(t)).name for t in ids)
    n = max(len(programs), 1)
    return {
        "programs": len(programs),
        "length_mean": round(sum(k * v for k, v in lengths.items()) / n, 3),
        "length_min": min(lengths, default=0),
        "length_max": max(lengths, default=0),
        "length_histogram": {str(k): lengths[k] for k in sorted(lengths)},
        "depth_histogram": {str(k): depths[k] for k in sorted(depths)},
        "nested_fraction": round(sum(v for k, v in depths.items() if k >= 2) / n, 4),
        "token_frequencies": {  # the probes when there are any (the VAE's tokens always)
            t.name: tokens[t.name]
            for t in Tok
            if t not in (Tok.PAD, Tok.EOS) and (t in MODEL_TOKENS or tokens[t.name])
        },
        "tokens": sum(tokens.values()),
    }


def write_dataset(out: str | Path, config: DatasetConfig, progress: bool = False) -> dict:
    """Samples the dataset of ``config`` and writes it under ``out``; returns the stats.

    The directory appears whole or not at all: it is written beside ``out`` under a temporary
    name and renamed into place; an old dataset there is replaced only then.

    Raises:
        DatasetError: ``out`` is a file, or a directory that holds something other than a dataset.
    """
    out = Path(out)
    if out.exists() and not is_dataset_dir(out):
        raise DatasetError(
            f"{out}: exists and is not a dataset directory (it would be replaced): choose another"
            " --out"
        )
    rng = np.random.default_rng(config.seed)
    programs, duplicates = sample_unique(config, rng, progress)
    parts = split(programs, config)
    stats = {
        "schema_version": SCHEMA_VERSION,
        "duplicates_dropped": duplicates,
        "all": program_stats(programs),
        "splits": {name: program_stats(part) for name, part in parts.items()},
    }
    meta = {
        "schema_version": SCHEMA_VERSION,
        "vocab_version": VOCAB_VERSION,
        "format": "one program per line, canonical one-line form (leaps_mj.dsl.printer.to_line); "
        "read with leaps_mj.dsl.parser.parse",
        "files": {name: f"{name}.txt" for name in SPLITS},
        "config": asdict(config),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 would make the dataset private
    old = None
    try:
        for name, part in parts.items():
            write_text(tmp / f"{name}.txt", "".join(to_line(p) + "\n" for p in part))
        write_text(tmp / "stats.json", json.dumps(stats, indent=2) + "\n")
        write_text(tmp / "config.json", json.dumps(meta, indent=2) + "\n")
        with interrupts_held():  # the swap and the old one's removal: a Ctrl-C waits for both
            if out.exists():
                old = out.with_name(f".{out.name}.old-{tmp.name.rsplit('-', 1)[-1]}")
                os.replace(out, old)
            os.replace(tmp, out)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not out.exists():
            os.replace(old, out)  # put the old dataset back
        raise
    return stats


def is_dataset_dir(path: Path) -> bool:
    """Whether ``path`` is a directory holding only what ``write_dataset`` writes (or nothing)."""
    if not path.is_dir():
        return False
    ours = {"config.json", "stats.json"} | {f"{name}.txt" for name in SPLITS}
    return all(p.name in ours for p in path.iterdir())


def read_split(
    data_dir: str | Path,
    split_name: str,
    max_tokens: int | None = None,
    vocab_size: int | None = None,
) -> list[Program]:
    """Reads one split; with ``max_tokens``, a longer program is refused (a model reads no
    more), and with ``vocab_size`` a program using a token past a model's vocabulary.

    Raises:
        DatasetError: no such split, not UTF-8, a bad line (the message names FILE:LINE:COL), a
            program longer than ``max_tokens`` or using a token id of ``vocab_size`` or more
            (FILE:LINE), or no program at all.
    """
    if split_name not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split_name!r}")
    path = Path(data_dir) / f"{split_name}.txt"
    if not path.is_file():
        raise DatasetError(f"{path}: no such split (make one with `leaps-mj dataset`)")
    programs = []
    try:
        with path.open(encoding="utf-8") as f:
            for i, line in enumerate(f, start=1):
                line = line.strip()
                if not line:
                    continue
                try:
                    program = parse(line, source=str(path))
                except ParseError as e:
                    raise DatasetError(f"{path}:{i}:{e.col}: {e.message}") from None
                if max_tokens is not None and len(program) > max_tokens:
                    raise DatasetError(
                        f"{path}:{i}: a program of {len(program)} tokens, more than the model's "
                        f"max_tokens {max_tokens}"
                    )
                if vocab_size is not None:
                    unknown = [int(t) for t in program.to_tokens().ids if t >= vocab_size]
                    if unknown:
                        raise DatasetError(
                            f"{path}:{i}: {Tok(unknown[0]).name} is not in the model's "
                            f"vocabulary (it reads {vocab_size} token ids, not "
                            f"{', '.join(t.name for t in Tok if t >= vocab_size)})"
                        )
                programs.append(program)
    except UnicodeDecodeError:
        raise DatasetError(f"{path}: not UTF-8 text (a split is one program per line)") from None
    except OSError as e:
        raise DatasetError(f"{path}: cannot read: {e.strerror}") from None
    if not programs:  # nothing to train or judge on: a run on it would report zeros as results
        raise DatasetError(
            f"{path}: no programs (val and test take 5% of `leaps-mj dataset --n` each: "
            "a dataset of 11 or more fills every split)"
        )
    return programs


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="sampling", unit="prog", dynamic_ncols=True)
