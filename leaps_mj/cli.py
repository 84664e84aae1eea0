"""The ``leaps-mj`` command: parses arguments and calls the stages; no logic of its own."""

from __future__ import annotations

import argparse
import errno
import math
import os
import re
import shlex
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.errors import UserError, clip_text

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130  # the shell's status for SIGINT
SEED_MAX = 2**31 - 1  # numpy's legacy and torch's seeders take it whole, with room for offsets


class UsageError(UserError):
    """Bad input named on the command line: printed as is, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one line (``leaps-mj run: argument --seed: ...``)
    through the same boundary as every other user error, instead of usage text and exit."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")

    def _get_value(self, action, arg_string):  # each value given, before its type reads it
        # An empty path would read as the working directory ('' is Path('.')): train-vae
        # --out '' trained into it. No option takes an empty value.
        if arg_string == "" and action.nargs != argparse.PARSER:  # PARSER: a command's words
            raise argparse.ArgumentError(action, "an empty value")
        return super()._get_value(action, arg_string)


# --- argument types: every value is checked before any work starts ----------------------------


# ASCII only, as in program text: int() and float() would also take "1_0", " 5" and "\u0665".
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|nan)", re.I)


def _int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    def parse_int(text: str) -> int:
        if not _INT.fullmatch(text):
            raise argparse.ArgumentTypeError(f"expected an integer, got {clip_text(text)!r}")
        value = int(text)
        if value < lo or (hi is not None and value > hi):
            want = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"must be {want}, got {value}")
        return value

    return parse_int


def _float_in(lo: float, hi: float = math.inf, lo_open: bool = False) -> Callable[[str], float]:
    def parse_float(text: str) -> float:
        if not _FLOAT.fullmatch(text):
            raise argparse.ArgumentTypeError(f"expected a number, got {clip_text(text)!r}")
        value = float(text)
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {clip_text(text)!r}")
        if value < lo or (lo_open and value == lo) or value > hi:
            left = "(" if lo_open else "["
            want = f"> {lo:g}" if hi == math.inf and lo_open else f">= {lo:g}"
            if hi != math.inf:
                want = f"in {left}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"must be {want}, got {value:g}")
        return value

    return parse_float


_seed = _int_in(0, SEED_MAX)


def _goals_text(text: str) -> str:
    """A --goal of corners: ``all`` in any case is ``all`` (what the commands compare with and
    what a file's header records); a corner is checked against its arena later."""
    return "all" if text.strip().lower() == "all" else text


_positive = _int_in(1)
_count = _int_in(0)
_workers = _int_in(0, 256)
_threads = _int_in(1, 256)


def _out_file(*suffixes: str) -> Callable[[str], str]:
    """An output file: one of ``suffixes``, not a directory, in a directory that can be written."""

    def check(text: str) -> str:
        path = Path(text)
        if path.suffix.lower() not in suffixes:
            raise argparse.ArgumentTypeError(
                f"{clip_text(text)!r} must end in {' or '.join(suffixes)}"
            )
        try:
            folder = path.is_dir()
        except OSError as e:  # e.g. a name longer than the file system allows
            raise argparse.ArgumentTypeError(f"{clip_text(text)!r}: {e.strerror}") from e
        if folder:
            raise argparse.ArgumentTypeError(f"{clip_text(text)!r} is a directory")
        _check_writable_dir(path.parent, argparse.ArgumentTypeError)
        return text

    return check


def _check_writable_dir(out: Path, error: type[Exception]) -> None:
    """Raises ``error`` unless ``out`` is, or can be made, a folder this process can write. The
    nearest folder that exists is tried with a file made and removed there: permissions alone
    pass a pseudo file system such as /proc, and a link to a missing folder looks missing."""
    import tempfile

    try:
        if out.exists() and not out.is_dir():
            raise error(f"{out}: exists and is not a directory")
        probe = out
        while not probe.exists() and probe != probe.parent:
            if probe.is_symlink():
                raise error(f"{out}: cannot write there ({probe} links to a missing folder)")
            probe = probe.parent
        if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
            raise error(f"{out}: cannot write there ({probe} is not a writable directory)")
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".leaps-mj-probe-"):
            pass
    except OSError as e:  # a name too long, a pseudo file system, a full inode table
        raise error(f"{out}: cannot write there ({e.strerror})") from e


_PAIR_OPTIONS = ("--goal", "--start")
_NUMBER_LIST = re.compile(r"-[0-9.][0-9.eE+-]*(,[0-9.eE+-]*)*")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--goal -0.1,0.5`` as ``--goal=-0.1,0.5``: argparse would read the value as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in _PAIR_OPTIONS and i + 1 < len(argv) and _NUMBER_LIST.fullmatch(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


MAX_PROGRAM_BYTES = 10_000_000
"""A program file larger than this is refused (the longest programs take a few kB)."""


def _read_program(path: str):
    """Reads and strictly parses a program file; ParseError carries FILE:LINE:COL."""
    try:
        if os.path.isdir(path):
            raise UsageError(f"{path}: a directory, not a program file")
        # A pipe (/dev/stdin, <(...)) is read as a file is; the cap ends a device that never
        # ends (/dev/zero ran out of memory).
        with open(path, "rb") as f:
            data = f.read(MAX_PROGRAM_BYTES + 1)
    except OSError as e:
        raise UsageError(f"{path}: cannot read: {e.strerror}") from e
    if len(data) > MAX_PROGRAM_BYTES:
        raise UsageError(f"{path}: larger than {MAX_PROGRAM_BYTES} bytes: not a program file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        col = e.start - (data.rfind(b"\n", 0, e.start) + 1) + 1
        raise UsageError(
            f"{path}:{line}:{col}: not UTF-8 text (byte 0x{data[e.start]:02x}); a program file "
            "is plain text"
        ) from None
    return parse(text, source=path)


# --- check -------------------------------------------------------------------------------------


def _add_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file (printed form or token form)")


def _cmd_check(args: argparse.Namespace) -> int:
    program = _read_program(args.file)
    print(to_text(program))
    return 0


# --- simplify ----------------------------------------------------------------------------------


def _add_simplify(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    p.add_argument("--quiet", action="store_true", help="print only the simplified program")


def _cmd_simplify(args: argparse.Namespace) -> int:
    from leaps_mj.dsl.simplify import simplify

    program = _read_program(args.file)
    result = simplify(program)
    if not args.quiet:
        if result.applied:
            for name, count in result.applied.items():
                print(f"# {name}: {count}", file=sys.stderr)
        else:
            print("# already simple: no rewrite applied", file=sys.stderr)
    print(to_text(result.program))
    return 0


# --- run / eval --------------------------------------------------------------------------------


def _floats(text: str, n: int) -> list[float]:
    parts = text.split(",")
    values = [float(v) for v in parts] if all(_FLOAT.fullmatch(v) for v in parts) else []
    if len(values) != n:
        raise argparse.ArgumentTypeError(
            f"takes {n} comma-separated numbers, got {clip_text(text)!r}"
        )
    return values


def _arena_file(text: str):
    """``--arena FILE``: an arena variant (.json/.toml), read and checked before any work."""
    from leaps_mj.sim.variants import VariantError, load_variant

    try:
        return load_variant(text)
    except VariantError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _add_arena(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--arena",
        type=_arena_file,
        default=None,
        metavar="FILE",
        help="an arena variant (.json or .toml; docs/task.md); default the packaged arena",
    )


def _arena_of(args: argparse.Namespace):
    """The compiled arena of --arena (None: the packaged one)."""
    v = getattr(args, "arena", None)
    return v.arena() if v is not None else None


def _add_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    _add_arena(p)
    p.add_argument(
        "--goal",
        type=lambda t: _floats(t, 2),
        metavar="X,Y",
        help="goal point (default: a random corner each episode)",
    )
    p.add_argument(
        "--start",
        type=lambda t: _floats(t, 3),
        metavar="X,Y,THETA",
        help="start pose (default: random, 30%% of starts near the obstacle)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seeds goals and starts (default 0)")
    p.add_argument(
        "--episodes", type=_int_in(1, 100_000), default=1, help="episodes to run (default 1)"
    )
    p.add_argument(
        "--mode",
        choices=("once", "cyclic"),
        default="once",
        help="once: run the program once (reference); cyclic: rerun it from the top",
    )
    p.add_argument("--explain", action="store_true", help="one line per step: why it ran")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument(
        "--video",
        metavar="PATH",
        type=_out_file(".mp4", ".gif", ".png"),
        help="render to .mp4 or .gif, or the final frame to .png (episode i > 1: PATH_i)",
    )
    p.add_argument(
        "--rrd", metavar="PATH", type=_out_file(".rrd"), help="Rerun recording of all episodes"
    )


def _cmd_run(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.atomic import refuse_folders, staged
    from leaps_mj.sim.env import ArenaEnv
    from leaps_mj.sim.rollout import rollout
    from leaps_mj.viz import text

    program = _read_program(args.file)
    env = ArenaEnv(obs_mode="vector", record_substeps=bool(args.video), arena=_arena_of(args))
    _check_pose_options(args, env.layout)
    videos: list[Path] = []
    if args.video:
        base = Path(args.video)
        videos = [
            base if i == 0 else base.with_name(f"{base.stem}_{i + 1}{base.suffix}")
            for i in range(args.episodes)
        ]
    outputs = videos + ([Path(args.rrd)] if args.rrd else [])
    try:
        refuse_folders(outputs)  # PATH_2, PATH_3, ... too, before any episode runs
    except UserError as e:
        raise UsageError(f"leaps-mj run: {e}") from None
    trajs = []
    for i in range(args.episodes):
        trajs.append(
            rollout(
                program,
                env,
                seed=args.seed if i == 0 else None,
                goal=args.goal,
                start=args.start,
                mode=args.mode,
                explain=True,
            )
        )
    with staged(outputs) as tmps:  # every video and the .rrd, or none of them
        if args.video:
            from leaps_mj.viz.render import write_still, write_video

            write = write_still if videos[0].suffix.lower() == ".png" else write_video
            for t, tmp in zip(trajs, tmps, strict=False):
                write(t, tmp)
        if args.rrd:
            from leaps_mj.viz.rerun_log import write_rrd

            write_rrd(trajs, tmps[-1], env.layout)
    if not args.json:
        for path in videos:
            print(f"video: {path}", file=sys.stderr)
        if args.rrd:
            print(f"rerun: {args.rrd}  (replay with: rerun {args.rrd})", file=sys.stderr)
    if args.json:
        print(json.dumps(text.run_document(trajs, args.mode, to_text(program))))
        return 0
    for i, t in enumerate(trajs):
        print("\n".join(text.episode_lines(t, i + 1 if len(trajs) > 1 else None)))
        if args.explain:
            print("\n".join("  " + line for line in text.explain_lines(t)))
    if len(trajs) > 1:
        print(text.summary_line(trajs))
    print(f"program ({args.mode} mode):")
    print("\n".join("  " + line for line in to_text(program).splitlines()))
    return 0


def _check_pose_options(args: argparse.Namespace, layout) -> None:
    """--goal and --start checked against the arena before any episode runs."""
    from leaps_mj.sim import starts

    goal = None
    try:
        if args.goal is not None:
            goal = starts.check_goal(args.goal, layout)
    except ValueError as e:
        raise UsageError(f"leaps-mj run: --goal {_pair(args.goal)}: {e}") from e
    try:
        if args.start is not None:
            far = (math.inf, math.inf)  # a random goal avoids the start's corner
            start = starts.check_start(args.start, goal if goal is not None else far, layout)
            if goal is None:  # a random goal is drawn from those whose region misses the start
                import numpy as np

                variant = getattr(args, "arena", None)
                if variant is not None and variant.free_goals:
                    from leaps_mj.sim.variants import free_goal_avoiding

                    free_goal_avoiding(np.random.default_rng(0), layout, start)
                else:
                    starts.sample_goal(np.random.default_rng(0), layout, start)
    except ValueError as e:
        raise UsageError(f"leaps-mj run: --start {_pair(args.start)}: {e}") from e


def _pair(values: list[float]) -> str:
    return ",".join(f"{v:g}" for v in values)


def _add_eval(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    _add_arena(p)
    p.add_argument(
        "--per-corner",
        type=_int_in(1, 100_000),
        default=25,
        help="starts per goal corner (default 25)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seeds the starts (default 0)")
    p.add_argument("--mode", choices=("once", "cyclic"), default="once")
    p.add_argument("--workers", type=_workers, default=0, help="processes (default: automatic)")
    p.add_argument(
        "--goal",
        type=_goals_text,
        default="all",
        metavar="X,Y|all",
        help="judge on one goal corner (default all)",
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")


def _corners(args: argparse.Namespace):
    from leaps_mj.search.search import corners_from_text
    from leaps_mj.sim.variants import BASE

    arena = getattr(args, "arena", None) or BASE
    if arena.free_goals and args.goal.strip().lower() != "all":
        raise UsageError(
            f"leaps-mj {args.command}: --goal {args.goal}: the arena draws a free goal for "
            "every episode; use --goal all"
        )
    try:
        return corners_from_text(args.goal, arena.layout.goals)
    except ValueError as e:
        raise UsageError(f"leaps-mj {args.command}: {e}") from e


def _cmd_eval(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.search.evaluate import EvalConfig, evaluate
    from leaps_mj.viz.text import eval_lines

    program = _read_program(args.file)
    try:
        goals = _corners(args)
        cfg = EvalConfig(
            per_corner=args.per_corner,
            seed=args.seed,
            mode=args.mode,
            workers=args.workers,
            goals=None if args.goal == "all" else goals,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj eval: {e}") from e
    report = evaluate(program, cfg)
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        n = f"{args.per_corner} starts per corner"
        if report.free_goals:
            n = f"{4 * args.per_corner} episodes, each with its own free goal"
        print(
            f"{args.file}: {n}, seed {args.seed}, {args.mode} mode"
            + ("" if args.goal == "all" else f", goal {args.goal}")
            + (f", arena {args.arena.name or 'variant'}" if args.arena is not None else "")
        )
        print("\n".join(eval_lines(report)))
    return 0


# --- dataset / train-vae / eval-vae ------------------------------------------------------------


def _add_dataset(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--n", type=_int_in(1, 10_000_000), default=50_000, help="unique programs in all splits"
    )
    p.add_argument("--seed", type=_seed, default=0, help="sampler seed (same seed, same bytes)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--max-tokens", type=_int_in(1, 1024), default=64, help="longest program in tokens"
    )
    p.add_argument(
        "--min-tokens", type=_int_in(1, 1024), default=10, help="shortest program in tokens"
    )
    p.add_argument(
        "--shape",
        choices=("grammar", "decision-list"),
        default="grammar",
        help="grammar: LEAPS's program distribution (default); decision-list: IF/ELSE chains "
        "of 1-5 guarded rules, the shape of a cyclic control law",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _cmd_dataset(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.dsl.dataset import DatasetConfig, write_dataset
    from leaps_mj.dsl.sampler import SamplerConfig

    try:
        sampler = SamplerConfig(
            min_tokens=args.min_tokens, max_tokens=args.max_tokens, shape=args.shape
        )
        config = DatasetConfig(n=args.n, seed=args.seed, sampler=sampler)
    except ValueError as e:
        raise UsageError(f"leaps-mj dataset: {e}") from e
    _check_writable_dir(Path(args.out), UsageError)
    stats = write_dataset(args.out, config, progress=not args.no_progress)  # DatasetError: exit 2
    summary = {k: stats["all"][k] for k in ("programs", "length_mean", "nested_fraction")}
    print(f"{args.out}: {json.dumps(summary)}; splits {config.split_sizes()}")
    return 0


def _add_train_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data", required=True, help="dataset directory (leaps-mj dataset)")
    p.add_argument("--out", required=True, help="run directory: checkpoint, metrics, TensorBoard")
    p.add_argument("--epochs", type=_int_in(1, 100_000), default=None, help="default: TrainConfig")
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--resume", action="store_true", help="continue RUN/checkpoint.pt")
    p.add_argument("--latent-dim", type=_int_in(1, 4096), default=64)
    p.add_argument(
        "--hidden-dim", type=_int_in(1, 4096), default=None, help="GRU size (default: VAEConfig)"
    )
    p.add_argument("--max-tokens", type=_int_in(1, 1024), default=64)
    p.add_argument(
        "--batch-size", type=_int_in(1, 1_000_000), default=None, help="default: TrainConfig"
    )
    p.add_argument(
        "--lr", type=_float_in(0.0, 10.0, lo_open=True), default=None, help="peak learning rate"
    )
    p.add_argument("--beta", type=_float_in(0.0, 1e6), default=None, help="KL weight")
    p.add_argument("--threads", type=_threads, default=2, help="torch CPU threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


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


def _cmd_train_vae(args: argparse.Namespace) -> int:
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
    }
    try:
        config = TrainConfig(
            seed=args.seed,
            num_threads=args.threads,
            **{k: v for k, v in overrides.items() if v is not None},
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj train-vae: {e}") from e
    _check_writable_dir(Path(args.out), UsageError)  # a run directory, resumable
    if not Path(args.data).is_dir():
        raise UsageError(f"leaps-mj train-vae: --data {args.data}: no such dataset directory")
    try:
        with _run_folder_kept_once_it_can_resume(Path(args.out), CHECKPOINT):
            result = train(
                args.data,
                args.out,
                model,
                config,
                resume=args.resume,
                progress=not args.no_progress,
            )
    except FileExistsError as e:
        raise UsageError(f"leaps-mj train-vae: {e}") from e
    print(f"{result.run_dir}: {result.epochs_done} epochs, {result.seconds:.0f}s")
    return 0


def _add_eval_vae(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="?", default=None, help="default: the shipped VAE")
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--split", default="test", choices=("train", "val", "test"))
    p.add_argument("--limit", type=_positive, default=None, help="evaluate the first N programs")
    p.add_argument("--prior-samples", type=_int_in(0, 10_000_000), default=1000)
    p.add_argument("--seed", type=_seed, default=0, help="seed of the prior samples")
    p.add_argument("--threads", type=_threads, default=2, help="torch CPU threads")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _cmd_eval_vae(args: argparse.Namespace) -> int:
    import json

    import numpy as np
    import torch

    from leaps_mj.dsl.dataset import read_split
    from leaps_mj.vae.checkpoint import load_vae, shipped_weights_path
    from leaps_mj.vae.evaluate import evaluate, json_safe

    torch.set_num_threads(args.threads)
    path = args.checkpoint or str(shipped_weights_path())
    model = load_vae(path)  # CheckpointError and DatasetError are user errors: exit 2
    programs = read_split(args.data, args.split, model.config.max_tokens)[: args.limit]
    metrics = evaluate(
        model, programs, rng=np.random.default_rng(args.seed), prior_samples=args.prior_samples
    )
    report = {
        "schema_version": 1,
        "checkpoint": path,
        "data": args.data,
        "split": args.split,
        "seed": args.seed,
        "model_config": model.config.to_dict(),
        # a metric nothing measured (--prior-samples 0) or diverged is null: NaN is not JSON
        "metrics": json_safe(metrics.to_dict()),
    }
    if args.json:
        print(json.dumps(report, allow_nan=False))
    else:
        for k, v in metrics.to_dict().items():
            print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    return 0


# --- train-ppo / search --------------------------------------------------------------------------


def _load_vae_arg(path: str | None):
    from leaps_mj.vae.checkpoint import load_vae, shipped_weights_path

    return load_vae(path), path or str(shipped_weights_path())  # CheckpointError: exit 2


def _add_train_ppo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vae", default=None, metavar="CKPT", help="VAE checkpoint (default: shipped)")
    p.add_argument("--out", required=True, metavar="RUN", help="run directory")
    p.add_argument(
        "--timesteps", type=_positive, default=None, help="episodes (default: PPOConfig)"
    )
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--mode", choices=("once", "cyclic"), default="cyclic")
    p.add_argument("--resume", action="store_true", help="continue RUN/checkpoint.zip")
    p.add_argument(
        "--figure-episodes",
        type=_int_in(0, 100_000),
        default=200,
        help="episodes in the quiver plot",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _cmd_train_ppo(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.search.latent_env import LatentEnvConfig
    from leaps_mj.search.ppo import CHECKPOINT, PPOConfig, train_ppo

    _check_writable_dir(Path(args.out), UsageError)  # a run directory, resumable
    vae, vae_path = _load_vae_arg(args.vae)
    try:
        cfg = PPOConfig(seed=args.seed, env=LatentEnvConfig(mode=args.mode))
        if args.timesteps is not None:
            cfg = replace(cfg, timesteps=args.timesteps)
    except ValueError as e:
        raise UsageError(f"leaps-mj train-ppo: {e}") from e
    try:
        with _run_folder_kept_once_it_can_resume(Path(args.out), CHECKPOINT):
            run = train_ppo(
                vae,
                args.out,
                cfg,
                vae_path=vae_path,
                resume=args.resume,
                progress=not args.no_progress,
            )
    except FileExistsError as e:
        raise UsageError(f"leaps-mj train-ppo: {e}") from e
    _ppo_figures(vae, run.run_dir, run.card, args.figure_episodes, args.seed)
    last = run.card["curve"][-1] if run.card["curve"] else {"return": float("nan"), "success": 0}
    print(
        f"{run.run_dir}: {run.card['timesteps_done']} episodes in {run.card['seconds']:.0f}s; "
        f"last rollout return {last['return']:.2f}, success {100 * last['success']:.1f}%"
    )
    return 0


def _ppo_figures(vae, run_dir: Path, card: dict, episodes: int, seed: int) -> None:
    """The training curve, and final poses of the meta-controller's programs on fresh episodes."""
    import numpy as np

    from leaps_mj.search.latent_env import LatentEnvConfig, LatentProgramEnv
    from leaps_mj.search.ppo import load_meta_controller
    from leaps_mj.search.search import HELDOUT_OFFSET
    from leaps_mj.viz import plots

    plots.training_curve(card["curve"], run_dir / "training_curve.png", "meta-controller (PPO)")
    mc = load_meta_controller(run_dir, vae)
    env_cfg = card["config"]["env"]
    env = LatentProgramEnv(vae, LatentEnvConfig(mode=env_cfg["mode"], bound=env_cfg["bound"]))
    finals, wins = [], []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + HELDOUT_OFFSET + i)  # starts training never drew
        _, _, _, _, info = env.step(mc.latents(obs[None])[0])
        finals.append(info["final"])
        wins.append(info["success"])
    if finals:
        plots.final_poses(
            np.array(finals),
            np.array(wins),
            env.arena.layout,
            run_dir / "final_poses.png",
            f"meta-controller, {episodes} fresh episodes: {100 * np.mean(wins):.1f}% success",
        )


def _add_search_args(p: argparse.ArgumentParser, baseline: bool = False) -> None:
    from leaps_mj.sim.cases import TRAIN_ON

    p.add_argument("--vae", default=None, metavar="CKPT", help="VAE checkpoint (default: shipped)")
    if not baseline:
        g = p.add_mutually_exclusive_group()
        g.add_argument(
            "--ppo", default=None, metavar="CKPT", help="meta-controller (default: shipped)"
        )
        g.add_argument("--no-ppo", action="store_true", help="start CEM at the prior's mean")
    p.add_argument(
        "--goal",
        type=_goals_text,
        required=True,
        metavar="X,Y|all",
        help="a goal corner, or all four",
    )
    _add_arena(p)
    if not baseline:
        p.add_argument(
            "--train-on",
            choices=TRAIN_ON,
            default="corners",
            help="training episodes: the arena's corners (default), every generalisation case "
            "in turn (layouts) or one of them alone (see leaps-mj generalise); --goal then "
            "names the corners of the held-out judgement",
        )
    p.add_argument("--seed", type=_seed, default=0)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--mode", choices=("once", "cyclic"), default="cyclic")
    p.add_argument("--budget", type=_positive, default=None, help="program episodes for the method")
    p.add_argument(
        "--iterations", type=_int_in(1, 100_000), default=None, help="CEM iterations (default 40)"
    )
    p.add_argument(
        "--population", type=_int_in(2, 100_000), default=None, help="CEM population (default 64)"
    )
    p.add_argument(
        "--sigma",
        type=_float_in(0.0, 100.0, lo_open=True),
        default=None,
        help="CEM sigma (default: CEMConfig)",
    )
    p.add_argument("--restarts", type=_count, default=None, help="CEM restarts (default 3)")
    p.add_argument(
        "--polish-evals",
        type=_count,
        default=0 if baseline else None,
        help="0 turns the polish off",
    )
    p.add_argument(
        "--no-while", action="store_true", help="decode IF/ELSE control laws only (no WHILE)"
    )
    p.add_argument(
        "--train-per-corner", type=_int_in(1, 100_000), default=None, help="training starts (64)"
    )
    p.add_argument(
        "--heldout-per-corner",
        type=_int_in(0, 100_000),
        default=250,
        help="held-out starts (250)",
    )
    p.add_argument(
        "--physics",
        choices=("kinematic", "mujoco"),
        default="kinematic",
        help="how candidates run: the arena's substep rules in closed form, compiled "
        "(kinematic, the default; hundreds of times faster) or MuJoCo; the best program and "
        "the held-out judgement always run on MuJoCo",
    )
    p.add_argument("--workers", type=_workers, default=0, help="processes (default: one per core)")
    p.add_argument("--no-video", action="store_true", help="skip best.mp4 and best.rrd")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


REFINE_ROUNDS, REFINE_CHAINS, REFINE_STARTS, REFINE_TUNE = 5, 2, 6, 200_000
"""RefineConfig's defaults (a test holds them equal; the parser does not import the search)."""


def _add_search(p: argparse.ArgumentParser) -> None:
    _add_search_args(p)
    p.add_argument(
        "--refine",
        type=_int_in(0, 100),
        default=REFINE_ROUNDS,
        metavar="ROUNDS",
        help="after CEM, prune its best and add up to ROUNDS rules by enumerated insertion, "
        f"along --chains chains (default {REFINE_ROUNDS}; 0: CEM alone)",
    )
    p.add_argument(
        "--chains",
        type=_int_in(1, 16),
        default=REFINE_CHAINS,
        help="with --refine: the first round's best structures each refined on "
        f"(default {REFINE_CHAINS})",
    )
    p.add_argument(
        "--starts",
        type=_int_in(1, 16),
        default=None,
        help="with --refine: programs refined, two at a time on two cores: CEM's best and the "
        "best of STARTS-1 more first-iteration populations; the end fittest on 1,024 training "
        f"starts a corner (after --tune) is kept (default {REFINE_STARTS}; 1 with --from)",
    )
    p.add_argument(
        "--from",
        dest="start",
        default=None,
        metavar="PROG",
        help="start from this program file instead of CEM (no VAE or meta-controller is "
        "loaded): its numbers polished if --polish-evals says so, then pruned, refined and "
        "tuned as CEM's best would be (with --refine 0 only polished and judged); tune a "
        "hand-written sketch first (leaps-mj tune)",
    )
    p.add_argument(
        "--tune",
        type=_int_in(0, 100_000_000),
        default=REFINE_TUNE,
        metavar="EPISODES",
        help="with --refine: program episodes per corner for tuning the parameters of the two "
        "fittest refined programs on those 1,024 starts a corner (CMA-ES, success first) "
        f"before the choice (default {REFINE_TUNE}; 0: no tuning, and the fittest end by the "
        "search's own fitness is kept, as before the tuning)",
    )


BASELINES = ("random", "hill-climb", "cem-prior", "ppo-neural")


def _add_baseline(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=BASELINES, help="the baseline")
    _add_search_args(p, baseline=True)
    p.add_argument(
        "--env-steps",
        type=_positive,
        default=None,
        help="ppo-neural: primitives to train on (300k)",
    )
    p.add_argument(
        "--policy", default=None, metavar="ZIP", help="ppo-neural: judge this policy, no training"
    )


def _cmd_search(args: argparse.Namespace) -> int:
    if args.start is not None:
        return _search(args, method="program", use_ppo=False)
    return _search(args, method="cem", use_ppo=not args.no_ppo)


# search's options that shape CEM or what it decodes: refused with --from
_CEM_ONLY = (
    "vae",
    "ppo",
    "no_ppo",
    "budget",
    "iterations",
    "population",
    "sigma",
    "restarts",
    "no_while",
)


def _cmd_baseline(args: argparse.Namespace) -> int:
    if args.name == "ppo-neural":
        return _neural_baseline(args)
    method = "cem" if args.name == "cem-prior" else args.name
    args.ppo = None
    return _search(args, method=method, use_ppo=False)


def _neural_baseline(args: argparse.Namespace) -> int:
    import json
    from dataclasses import asdict, replace

    from leaps_mj.atomic import staged, write_text
    from leaps_mj.search.evaluate import EvalConfig
    from leaps_mj.search.neural import NeuralConfig, evaluate_policy, train_neural
    from leaps_mj.search.search import HELDOUT_OFFSET, SCHEMA_VERSION_NEURAL
    from leaps_mj.viz import plots
    from leaps_mj.viz.text import eval_lines

    out = Path(args.out)
    trained = [] if args.policy else ["policy.zip", "training_curve.png"]  # beside result.json
    _check_out(out, trained)
    goals = _corners(args)
    if args.arena is not None and not args.policy:
        raise UsageError(
            "leaps-mj baseline ppo-neural: --arena judges a given --policy; training runs on "
            "the packaged arena"
        )
    try:
        cfg = NeuralConfig(seed=args.seed, goals=goals if len(goals) == 1 else None)
        if args.env_steps is not None:
            cfg = replace(cfg, env_steps=args.env_steps)
        hc = EvalConfig(
            per_corner=max(1, args.heldout_per_corner),
            seed=args.seed + HELDOUT_OFFSET,
            mode="cyclic",
            goals=goals,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj baseline: {e}") from e
    if args.policy:
        model, seconds, curve = _load_neural_policy(args.policy), None, []
    else:
        model, seconds, curve = train_neural(cfg, progress=not args.no_progress)
    report = evaluate_policy(model, hc)
    doc = report.to_json()
    doc.pop("episodes")
    result = {
        "schema_version": SCHEMA_VERSION_NEURAL,
        "method": "ppo-neural",
        "goals": [list(g) for g in goals],
        "seed": args.seed,
        "config": asdict(cfg),
        "policy": args.policy or str(out / "policy.zip"),
        "env_steps": None if args.policy else cfg.env_steps,
        "seconds": seconds,
        "curve": curve,
        "heldout": doc,
    }
    with staged([*(out / n for n in trained), out / "result.json"]) as tmps:  # all or none
        if not args.policy:
            model.save(tmps[0])
            plots.training_curve(curve, tmps[1], "PPO on primitives")
        write_text(tmps[-1], json.dumps(result, indent=1))
    print(
        f"ppo-neural: {cfg.env_steps if not args.policy else 'given'} primitives"
        + (f", trained in {seconds:.0f}s" if seconds else "")
    )
    print(f"held-out ({hc.per_corner} starts per corner, seed {hc.seed}):")
    print("\n".join("  " + line for line in eval_lines(report)))
    return 0


def _load_neural_policy(path: str):
    """A policy for ``leaps_mj/Arena-v0`` (vector observations), refused if it is not one."""
    from leaps_mj.errors import CheckpointError
    from leaps_mj.search.ppo import load_sb3_policy
    from leaps_mj.sim.env import ArenaEnv

    model = load_sb3_policy(path, "a stable-baselines3 PPO policy")
    env = ArenaEnv(obs_mode="vector")
    for name in ("observation_space", "action_space"):
        theirs, ours = getattr(model, name), getattr(env, name)
        if theirs.shape != ours.shape:
            raise CheckpointError(
                f"{path}: its {name} has shape {theirs.shape}, leaps_mj/Arena-v0's {ours.shape}"
            )
    return model


def _search_config(args: argparse.Namespace, method: str, start: str | None = None):
    from dataclasses import replace

    from leaps_mj.search.cem import CEMConfig
    from leaps_mj.search.fitness import FitnessConfig
    from leaps_mj.search.refine import RefineConfig
    from leaps_mj.search.search import SearchConfig

    goals = _corners(args)
    if args.arena is not None:
        _corners_only(args, "--arena")
    cem_over = {
        "iterations": args.iterations,
        "population": args.population,
        "sigma": args.sigma,
        "restarts": args.restarts,
        "polish_evals": args.polish_evals,
        "no_while": args.no_while or None,
    }
    try:
        cem_cfg = CEMConfig(**{k: v for k, v in cem_over.items() if v is not None})
        fit = FitnessConfig(
            mode=args.mode,
            seed=args.seed,
            train_on=getattr(args, "train_on", "corners"),
            physics=args.physics,
        )
        if args.train_per_corner is not None:
            fit = replace(fit, per_corner=args.train_per_corner)
        return SearchConfig(
            goals=goals,
            seed=args.seed,
            cem=cem_cfg,
            # baselines have no refinement: they are compared with CEM at its budget
            refine=RefineConfig(
                rounds=getattr(args, "refine", 0),
                chains=getattr(args, "chains", REFINE_CHAINS),
                starts=_refine_starts(args, method),
                tune_evals=getattr(args, "tune", REFINE_TUNE),
                # --tune 0: the choice as it was before the tuning, by the search's fitness
                **(
                    {}
                    if getattr(args, "tune", REFINE_TUNE)
                    else {"choose_success_bonus": fit.success_bonus}
                ),
            ),
            fitness=fit,
            method=method,
            budget=args.budget,
            heldout_per_corner=args.heldout_per_corner,
            workers=args.workers,
            arena=args.arena,
            start=start,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj {args.command}: {e}") from e


def _refine_starts(args: argparse.Namespace, method: str) -> int:
    """Programs the refinement refines: ``--starts``, by default REFINE_STARTS, or the one
    program of ``--from`` (more is refused: there are no first-iteration bests to add)."""
    starts = getattr(args, "starts", None)
    if method != "program":
        return REFINE_STARTS if starts is None else starts
    if starts not in (None, 1):
        raise UsageError(
            f"leaps-mj {args.command}: --starts {starts}: --from refines the one program it "
            "names (--starts goes with CEM)"
        )
    return 1


def _corners_only(args: argparse.Namespace, option: str) -> None:
    """Refuses ``option`` (given) unless training is on the corners: the cases draw
    their own layouts and goals."""
    train_on = getattr(args, "train_on", "corners")
    if train_on != "corners":
        raise UsageError(
            f"leaps-mj {args.command}: --train-on {train_on} draws its own layouts and goals; "
            f"{option} goes with --train-on corners"
        )


def _check_out(out: Path, names: Iterable[str]) -> None:
    """Refuses an output directory before any work starts: a result there, a file of the same
    name as one the command writes (it would be replaced), a file in the way, or no permission
    to create it."""
    _check_writable_dir(out, UsageError)  # first: it also refuses names the system cannot take
    if (out / "result.json").exists():
        raise UsageError(f"{out}: holds a result already; choose another --out")
    for name in names:
        if (out / name).exists() or (out / name).is_symlink():
            raise UsageError(f"{out}: holds {name}, which the command writes; choose another --out")


def _search(args: argparse.Namespace, method: str, use_ppo: bool) -> int:
    from leaps_mj.errors import CheckpointError
    from leaps_mj.experiments.outputs import search_files
    from leaps_mj.search.search import run_search

    out = Path(args.out)
    _check_out(out, search_files(not args.no_video, args.arena is not None, method != "program"))
    start = None
    if method == "program":
        for name in _CEM_ONLY:
            value = getattr(args, name)
            if value is not None and value is not False:  # 0 is given (--restarts 0)
                flag = "--" + name.replace("_", "-")
                raise UsageError(
                    f"leaps-mj search: {flag} goes with CEM; --from starts from a program"
                )
        start = to_text(_read_program(args.start))
    cfg = _search_config(args, method, start)
    vae, vae_path = _load_vae_arg(args.vae) if method != "program" else (None, None)
    mc, mc_path = None, None
    if use_ppo:
        from leaps_mj.search.ppo import load_meta_controller, shipped_meta_controller_path

        mc_path = args.ppo or str(shipped_meta_controller_path())
        try:
            mc = load_meta_controller(args.ppo, vae)
        except CheckpointError as e:
            raise UsageError(f"leaps-mj search: --ppo: {e}") from e
        if mc.card["config"]["env"]["mode"] != args.mode:
            print(
                f"# note: the meta-controller was trained in {mc.card['config']['env']['mode']} "
                f"mode, the search runs in {args.mode} mode",
                file=sys.stderr,
            )
    bar = None
    # --from runs no method to count: its refinement prints a line a round, as without a bar
    if not args.no_progress and method != "program":
        from tqdm import tqdm

        if method == "cem":
            bar = tqdm(total=cfg.cem.iterations, unit="it", desc="cem", file=sys.stderr)
        else:
            total = cfg.episode_budget
            bar = tqdm(total=total, unit="ep", desc=method, file=sys.stderr)

    def on_iteration(rec) -> None:
        if bar is not None:
            bar.update(1 if method == "cem" else rec.evaluations - bar.n)
            bar.set_postfix(best=f"{rec.best_fitness:.2f}", restart=rec.restart)

    def on_polish(best: float, used: int) -> None:
        if bar is not None:
            bar.set_description("polish")
            bar.set_postfix(best=f"{best:.2f}", episodes=used)

    def on_refine(rec) -> None:
        if bar is not None:
            start = f"start {rec.origin + 1}/{cfg.refine.starts} " if cfg.refine.starts > 1 else ""
            bar.set_description(
                f"refine {start}{rec.round + 1}/{cfg.refine.rounds} chain {rec.chain + 1}"
            )
            bar.set_postfix(best=f"{rec.best:.2f}", candidates=rec.candidates)
        else:
            print(
                f"# refine start {rec.origin + 1}, round {rec.round + 1} (chain {rec.chain + 1}): "
                f"{rec.candidates} "
                f"candidates, fitness "
                f"{rec.best:.2f}{'' if rec.accepted else ' (no better: stop)'}",
                file=sys.stderr,
            )

    sources = {"vae": vae_path, "meta_controller": mc_path if mc is not None else None}
    if method == "program":
        sources["program"] = args.start
    result = run_search(vae, cfg, mc, on_iteration, on_polish, sources, on_refine)
    if bar is not None:
        bar.close()
    _write_search(out, args, result)
    return 0


def _write_search(out: Path, args: argparse.Namespace, result) -> None:
    from leaps_mj.experiments.outputs import eval_command, write_search
    from leaps_mj.viz.text import eval_lines

    who = f"baseline {args.name}" if args.command == "baseline" else args.command
    # the header of best.prog names every option that shapes the program (goal, seed, arena,
    # training distribution and refinement are added from the config)
    for flag, value in (
        ("--from", getattr(args, "start", None)),
        ("--vae", args.vae),
        ("--ppo", getattr(args, "ppo", None)),
        ("--budget", args.budget),
        ("--iterations", args.iterations),
        ("--population", args.population),
        ("--sigma", args.sigma),
        ("--restarts", args.restarts),
        ("--polish-evals", args.polish_evals),
        ("--train-per-corner", args.train_per_corner),
        ("--physics", args.physics if args.physics != "kinematic" else None),
    ):
        if value is not None:
            who += f" {flag} {shlex.quote(str(value))}"
    for flag, on in (("--no-ppo", getattr(args, "no_ppo", False)), ("--no-while", args.no_while)):
        if on:
            who += f" {flag}"
    doc, _ = write_search(out, result, who, video=not args.no_video)
    cfg = result.config
    hc = cfg.heldout_config()
    best = doc["best"]
    print(
        f"program ({cfg.fitness.mode} mode, {best['length']['statements']} statements, "
        f"{best['length']['tokens']} tokens):"
    )
    print("\n".join("  " + line for line in best["text"].splitlines()))
    fit = best["fitness"]
    n_fit = result.final_starts or len(result.pairs)
    check = doc["best_mujoco_fitness"]
    print(
        f"training starts ({n_fit}): fitness {fit['fitness']:.2f}, return "
        f"{fit['mean_return']:.2f}, success {100 * fit['success_rate']:.1f}%"
        + (
            f" ({cfg.fitness.physics} physics; MuJoCo's: fitness {check['fitness']:.2f})"
            if check is not None
            else ""
        )
    )
    if result.refined is not None:
        r = result.refined
        first = "the given program" if cfg.method == "program" else "CEM's best"
        corners = cfg.fitness.train_on == "corners"
        chains = len({x.chain for x in r.rounds})
        rounds = len({(x.chain, x.round) for x in r.rounds if x.round > 0}) + 1
        if len(result.refinements) > 1 or r.tuned is not None:
            ends = ", ".join(f"{x.best.score.fitness:.2f}" for x in result.refinements)
            chosen = ""
            if r.chosen_on is not None:
                on = ", ".join(
                    f"{100 * x.chosen_on.success_rate:.1f}%"
                    + (f" -> {100 * x.tuned.score.success_rate:.1f}%" if x.tuned else "")
                    for x in result.refinements
                )
                n = cfg.refine.choose_per_corner
                # off the corners, training draws per_corner x 4 episodes from the cases
                where = f"{n} training starts a corner" if corners else f"{4 * n} training episodes"
                chosen = f"; on {where}, success {on}" + (
                    " (the fittest there tuned there)" if r.tuned is not None else ""
                )
            print(
                f"refined {len(result.refinements)} program"
                + (
                    "s (CEM's best first, then first-iteration bests)"
                    if len(result.refinements) > 1
                    else f" ({first})"
                )
                + f", fitness at the end {ends}{chosen}"
                + (  # which refinement's end was kept, when there was a choice
                    ": " + (first if r.origin == 0 else f"start {r.origin + 1}") + " kept"
                    if len(result.refinements) > 1
                    else ""
                )
            )
        print(
            f"refinement: {rounds} rounds on {chains} chains, {r.evaluations} program episodes on "
            f"{r.starts} training {'starts' if corners else 'episodes'}, fitness "
            f"{r.start.score.fitness:.2f} -> "
            f"{r.best.score.fitness:.2f} there"
            + (
                f" (pruned from {len(r.start.program)} to {len(r.pruned.program)} tokens first)"
                if r.pruned is not None and r.pruned is not r.start
                else ""
            )
        )
    print(
        f"{result.evaluations} program episodes, {result.distinct} distinct programs, "
        f"{result.seconds:.1f}s (init: {result.init})"
    )
    if result.heldout is not None:
        print(f"held-out ({hc.per_corner} starts per corner, seed {hc.seed}):")
        print("\n".join("  " + line for line in eval_lines(result.heldout)))
        print(f"reproduce: {eval_command(out, result)}")
    print(f"outputs in {out}/")


# --- tune -------------------------------------------------------------------------------------


_DEFAULT_TUNE_BUDGET = 10_000_000
"""search.tune.DEFAULT_BUDGET (a test holds them equal; the parser does not import the search)."""
_TUNE_DEFAULTS = {
    "per_corner": 1024,
    "mode": "cyclic",
    "budget": _DEFAULT_TUNE_BUDGET,
    "sigma": 0.1,
}
"""Defaults of tune's options that shape the program: the header names those set otherwise."""


def _add_tune(p: argparse.ArgumentParser) -> None:
    from leaps_mj.sim.cases import TRAIN_ON

    p.add_argument("file", help="program file: the structure to keep, its numbers a first guess")
    p.add_argument(
        "--out", required=True, type=_out_file(".prog"), help="the tuned program (.prog)"
    )
    p.add_argument(
        "--goal",
        type=_goals_text,
        default="all",
        metavar="X,Y|all",
        help="corners trained on (default all)",
    )
    p.add_argument(
        "--arena",
        default=None,
        metavar="FILE",
        help="with --train-on corners: an arena variant (.json or .toml; docs/task.md)",
    )
    p.add_argument(
        "--train-on",
        choices=TRAIN_ON,
        default="corners",
        help="training episodes, as search draws them: the arena's corners (default), every "
        "generalisation case in turn (layouts) or one of them alone",
    )
    p.add_argument(
        "--per-corner",
        type=_int_in(1, 100_000),
        default=_TUNE_DEFAULTS["per_corner"],
        help="training starts a corner (x 4 episodes off the corners; default 1024)",
    )
    p.add_argument("--mode", choices=("once", "cyclic"), default=_TUNE_DEFAULTS["mode"])
    p.add_argument(
        "--budget",
        type=_positive,
        default=_TUNE_DEFAULTS["budget"],
        help=f"program episodes the tuning may spend (default {_DEFAULT_TUNE_BUDGET:,}); checked "
        "between CMA-ES rounds, so the last round may go over by one round",
    )
    p.add_argument(
        "--sigma",
        type=_float_in(0.0, 1.0, lo_open=True),
        default=_TUNE_DEFAULTS["sigma"],
        help="CMA-ES's first step, as a fraction of each parameter's range (default 0.1)",
    )
    p.add_argument("--seed", type=_seed, default=0, help="seeds the training episodes and CMA-ES")
    p.add_argument("--workers", type=_workers, default=0, help="processes (default: one per core)")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _cmd_tune(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from leaps_mj.atomic import staged
    from leaps_mj.search.tune import TuneConfig, default_fitness, run_tune

    program = _read_program(args.file)
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"leaps-mj tune: --out {out}: exists; choose another file")
    arena_file, args.arena = args.arena, None
    if arena_file is not None:  # read here so that the header can name the file
        try:
            args.arena = _arena_file(arena_file)
        except argparse.ArgumentTypeError as e:
            raise UsageError(f"leaps-mj tune: argument --arena: {e}") from None
    goals = _corners(args)
    for option, given in (("--arena", args.arena is not None), ("--goal", args.goal != "all")):
        if given:
            _corners_only(args, option)
    try:
        fitness = replace(
            default_fitness(),
            per_corner=args.per_corner,
            mode=args.mode,
            train_on=args.train_on,
            seed=args.seed,
        )
        cfg = TuneConfig(
            goals=goals,
            fitness=fitness,
            budget=args.budget,
            sigma=args.sigma,
            workers=args.workers,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj tune: {e}") from e
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.budget, unit="ep", unit_scale=True, desc="tune", file=sys.stderr)

    def on_progress(best: float, used: int) -> None:
        if bar is not None:
            bar.update(min(used, cfg.budget) - bar.n)
            bar.set_postfix(best=f"{best:.2f}")

    try:
        result = run_tune(program, cfg, on_progress)
    except ValueError as e:  # a program without numbers
        raise UsageError(f"{args.file}: {e}") from e
    finally:
        if bar is not None:
            bar.close()
    who = f"leaps-mj tune {args.file} --train-on {args.train_on} --seed {args.seed}"
    who += "" if args.goal == "all" else f" --goal {args.goal}"
    who += "" if arena_file is None else f" --arena {arena_file}"
    for dest, default in _TUNE_DEFAULTS.items():
        if getattr(args, dest) != default:
            who += f" --{dest.replace('_', '-')} {getattr(args, dest)}"
    b, a = result.before, result.after
    if args.train_on != "corners":
        judge = f"leaps-mj generalise {out} --per-case 250 --seed 0"
        judge += "" if args.mode == "cyclic" else f" --mode {args.mode}"
    else:
        judge = f"leaps-mj eval {out} --mode {args.mode} --per-corner 1000 --seed 1000000"
        judge += "" if args.goal == "all" else f" --goal {args.goal}"
        judge += "" if arena_file is None else f" --arena {arena_file}"
    header = [
        f"# tuned by: {who}",
        f"# CMA-ES on {result.episodes} training episodes, {result.parameters} parameters, the "
        f"structure as written: training success {100 * b.success_rate:.1f}% -> "
        f"{100 * a.success_rate:.1f}% ({result.evaluations} program episodes, "
        f"{result.seconds:.0f} s)",
        f"# judge it on episodes it never saw: {judge}",
    ]
    with staged([out]) as (tmp,):  # the folder above made if missing
        tmp.write_text("\n".join(header) + "\n" + to_text(result.program), encoding="utf-8")
    if args.json:
        print(json.dumps(result.to_json(cfg, args.file)))
        return 0
    print(f"program ({args.mode} mode, {result.parameters} parameters tuned):")
    print("\n".join("  " + line for line in to_text(result.program).splitlines()))
    print(
        f"training episodes ({result.episodes}): success {100 * b.success_rate:.1f}% -> "
        f"{100 * a.success_rate:.1f}%, fitness {b.fitness:.2f} -> {a.fitness:.2f}"
        + ("" if result.program is not program else " (no candidate beat the program as written)")
    )
    print(f"{result.evaluations} program episodes, {result.seconds:.1f}s")
    print(f"judge it on episodes it never saw: {judge}")
    print(f"written: {out}", file=sys.stderr)
    return 0


# --- demo -------------------------------------------------------------------------------------


def _add_demo(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="runs/demo", metavar="DIR", help="(default runs/demo)")
    p.add_argument("--seed", type=_seed, default=0)
    _add_arena(p)
    p.add_argument(
        "--corner-budget", type=_positive, default=None, help="episodes per corner search (12k)"
    )
    p.add_argument(
        "--all-budget", type=_positive, default=None, help="episodes for all corners (40k)"
    )
    p.add_argument(
        "--heldout-per-corner", type=_int_in(1, 100_000), default=250, help="(default 250)"
    )
    p.add_argument("--iterations", type=_int_in(1, 100_000), default=None, help="CEM iterations")
    p.add_argument(
        "--population", type=_int_in(2, 100_000), default=None, help="CEM population (default 64)"
    )
    p.add_argument(
        "--train-per-corner", type=_int_in(1, 100_000), default=None, help="training starts (64)"
    )
    p.add_argument(
        "--refine",
        type=_int_in(0, 100),
        default=REFINE_ROUNDS,
        metavar="ROUNDS",
        help=f"refinement rounds after each CEM search, as in search (default {REFINE_ROUNDS}; "
        "0: CEM alone, ~30 s for the five searches instead of ~4 minutes)",
    )
    p.add_argument("--workers", type=_workers, default=0, help="processes (default: one per core)")
    p.add_argument(
        "--train", action="store_true", help="first train a small VAE and meta-controller"
    )
    p.add_argument("--no-video", action="store_true", help="skip the mp4 and .rrd files")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _cmd_demo(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from leaps_mj.atomic import refuse_folders, staged, write_text
    from leaps_mj.experiments.demo import (
        DemoConfig,
        QuickTrainConfig,
        figure_panels,
        rows_json,
        run_demo,
        train_quick,
    )
    from leaps_mj.experiments.outputs import search_files, write_search
    from leaps_mj.sim.variants import BASE
    from leaps_mj.viz import plots
    from leaps_mj.viz.text import demo_table

    out = Path(args.out)
    _check_writable_dir(out, UsageError)
    cfg = DemoConfig(seed=args.seed, heldout_per_corner=args.heldout_per_corner)
    cfg = replace(cfg, workers=args.workers, video=not args.no_video, arena=args.arena)
    if args.arena is not None and args.arena.free_goals:
        raise UsageError(
            "leaps-mj demo: --arena: the demo searches goal corners; this arena draws free goals"
        )
    if args.corner_budget is not None:
        cfg = replace(cfg, corner_budget=args.corner_budget)
    if args.all_budget is not None:
        cfg = replace(cfg, all_budget=args.all_budget)
    if args.iterations is not None:
        cfg = replace(cfg, cem=replace(cfg.cem, iterations=args.iterations))
    if args.population is not None:  # the option's range is the config's own
        cfg = replace(cfg, cem=replace(cfg.cem, population=args.population))
    if args.train_per_corner is not None:
        cfg = replace(cfg, fitness=replace(cfg.fitness, per_corner=args.train_per_corner))
    cfg = replace(cfg, refine=replace(cfg.refine, rounds=args.refine))
    progress = not args.no_progress
    # demo.json says the searches' folders beside it are one run's: an earlier run's goes now,
    # and this run's comes only once every search is written.
    refuse_folders([out / "trajectories.png", out / "demo.json"])
    (out / "demo.json").unlink(missing_ok=True)
    if args.train:
        print(f"== training a small VAE and meta-controller in {out / 'train'}", flush=True)
        vae, mc, sources = train_quick(out / "train", QuickTrainConfig(seed=args.seed), progress)
    else:
        from leaps_mj.search.ppo import load_meta_controller, shipped_meta_controller_path
        from leaps_mj.vae.checkpoint import load_vae, shipped_weights_path

        vae = load_vae()
        mc = load_meta_controller(None, vae)
        sources = {
            "vae": str(shipped_weights_path()),
            "meta_controller": str(shipped_meta_controller_path()),
        }
    searches = cfg.searches((args.arena or BASE).layout.goals)
    print(
        f"== {len(searches)} searches, seed {cfg.seed}: {cfg.corner_budget} program episodes for "
        f"each corner, {cfg.all_budget} for all four"
        + (
            f", then up to {cfg.refine.rounds} rounds of refinement ({cfg.refine.starts} programs, "
            f"{cfg.refine.chains} chains each)"
            if cfg.refine.rounds
            else " (CEM alone)"
        )
        + f"; each found program judged on {cfg.heldout_per_corner} unseen starts per corner",
        flush=True,
    )
    bar = None

    def on_search(name, scfg) -> None:
        nonlocal bar
        if bar is not None:
            bar.close()
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=scfg.cem.iterations, unit="it", desc=name, file=sys.stderr)

    def on_iteration(rec) -> None:
        if bar is not None:
            bar.update(1)
            bar.set_postfix(best=f"{rec.best_fitness:.2f}")

    def on_refine(rec) -> None:
        if bar is not None:
            bar.set_description(
                f"refine {rec.origin + 1}/{cfg.refine.starts}, round {rec.round + 1}, "
                f"chain {rec.chain + 1}"
            )
            bar.set_postfix(best=f"{rec.best:.2f}", candidates=rec.candidates)

    def write(path, result) -> None:
        if (path / "result.json").is_file():  # an earlier demo's search: none of its files stays
            for name in reversed(search_files(True, True)):  # beside this run's; result.json
                (path / name).unlink(missing_ok=True)  # (it says "whole") first
        write_search(path, result, "demo", video=cfg.video)

    rows, results = run_demo(vae, mc, out, cfg, sources, write, on_search, on_iteration, on_refine)
    if bar is not None:
        bar.close()
    for r in rows:
        print(f"\n== {r.name}: held-out success {100 * r.success:.1f}%, return {r.mean_return:.2f}")
        print("\n".join("  " + line for line in r.text.splitlines()))
        if r.simplified != r.text:
            print("  simplified:")
            print("\n".join("    " + line for line in r.simplified.splitlines()))
    print()
    print("\n".join(demo_table(rows, cfg.heldout_per_corner)))
    with staged([out / "trajectories.png", out / "demo.json"]) as (figure, summary):
        plots.trajectories(figure_panels(results, cfg), (args.arena or BASE).layout, figure)
        write_text(summary, json.dumps(rows_json(rows, cfg), indent=1))
    print(f"\noutputs in {out}/: trajectories.png, demo.json, and per search best.prog, ")
    print("  result.json, cem.png" + ("" if args.no_video else ", best.mp4, best.rrd"))
    return 0


# --- generalise -------------------------------------------------------------------------------


def _add_generalise(p: argparse.ArgumentParser) -> None:
    from leaps_mj.sim.cases import CASES

    p.add_argument("file", help="program file")
    p.add_argument(
        "--mode", choices=("once", "cyclic"), default="cyclic", help="program semantics (cyclic)"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--baseline",
        metavar="PPO_ZIP",
        default=None,
        help="neural PPO policy judged beside it (default: the shipped one)",
    )
    g.add_argument("--no-baseline", action="store_true", help="the program alone")
    p.add_argument(
        "--per-case", type=_int_in(1, 100_000), default=250, help="episodes per case (250)"
    )
    p.add_argument("--seed", type=_seed, default=0, help="seeds the test layouts and starts")
    p.add_argument(
        "--cases",
        type=lambda t: _names(t, tuple(CASES)),
        default=tuple(CASES),
        metavar="A,B",
        help=f"cases to run (default all: {','.join(CASES)})",
    )
    p.add_argument(
        "--figure", metavar="PATH", type=_out_file(".png"), help="one panel per case (.png)"
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _names(text: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in allowed]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"{clip_text(bad[0] if bad else text)!r} is not one of {', '.join(allowed)}"
        )
    twice = [n for k, n in enumerate(names) if n in names[:k]]
    if twice:  # it would run and print that case twice
        raise argparse.ArgumentTypeError(f"{twice[0]!r} is named twice")
    return names


def _cmd_generalise(args: argparse.Namespace) -> int:
    import json

    from leaps_mj.experiments.generalise import GeneraliseConfig, run_suite, suite_json
    from leaps_mj.search.neural import shipped_neural_path
    from leaps_mj.viz.text import generalise_table

    program = _read_program(args.file)
    if args.figure:
        _check_writable_dir(Path(args.figure).parent, UsageError)
    baseline, baseline_name = None, None
    if not args.no_baseline:
        baseline_name = args.baseline or str(shipped_neural_path())
        baseline = _load_neural_policy(baseline_name)
    cfg = GeneraliseConfig(
        per_case=args.per_case, seed=args.seed, mode=args.mode, cases=tuple(args.cases)
    )
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cfg.cases), unit="case", desc="generalise", file=sys.stderr)

    def on_case(name: str) -> None:
        if bar is not None:
            if bar.n or name != cfg.cases[0]:
                bar.update(1)
            bar.set_postfix(case=name)

    results = run_suite(program, baseline, cfg, on_case)
    if bar is not None:
        bar.update(1)
        bar.close()
    if args.figure:
        from leaps_mj.viz import plots

        label = None
        if baseline is not None:
            label = Path(args.baseline).name if args.baseline else "shipped"
        plots.generalisation(results, args.figure, label, f"{Path(args.file).name}, tested on ...")
    if args.json:
        print(json.dumps(suite_json(results, cfg, to_text(program), baseline_name)))
        return 0
    print(
        f"{args.file}: {cfg.per_case} episodes per case, seed {cfg.seed}, {cfg.mode} mode; "
        f"baseline: {baseline_name or 'none'}"
    )
    for r in results:
        print(f"  {r.name:<8} {r.description}")
    print("\n".join(generalise_table(results, baseline_name)))
    if args.figure:
        print(f"figure: {args.figure}", file=sys.stderr)
    return 0


# --- validate / report ------------------------------------------------------------------------


def _add_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="sweep directory (resumable)")
    p.add_argument("--preset", choices=("quick", "full"), default="quick")
    p.add_argument("--vaes", type=_int_in(1, 1000), default=None)
    p.add_argument("--ppos", type=_int_in(1, 1000), default=None)
    p.add_argument("--cems", type=_int_in(1, 1000), default=None)
    p.add_argument("--goal", choices=("random", "all"), default=None)
    p.add_argument("--seed", type=_seed, default=None)
    p.add_argument("--workers", type=_int_in(1, 4096), default=os.cpu_count() or 1)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--address", default=None, help="ray: a running cluster's address")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _cmd_validate(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.experiments.report import table_md, write_report
    from leaps_mj.experiments.validate import PRESETS, plan, run_sweep

    _check_writable_dir(Path(args.out), UsageError)
    over = {k: getattr(args, k) for k in ("vaes", "ppos", "cems", "goal", "seed")}
    cfg = replace(PRESETS[args.preset], **{k: v for k, v in over.items() if v is not None})
    total = len(plan(cfg))
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="unit", desc="sweep", file=sys.stderr)

    def on_change(done: int, running: int, failed: int, total: int) -> None:
        if bar is not None:
            bar.n = done
            bar.set_postfix(running=running, failed=failed)
            bar.refresh()

    if args.backend == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise UsageError(
                "leaps-mj validate: --backend ray needs Ray: pip install 'leaps_mj[ray]'"
            )
    elif args.address:
        raise UsageError("leaps-mj validate: --address is for --backend ray")
    summary = run_sweep(Path(args.out), cfg, args.workers, on_change, args.backend, args.address)
    if bar is not None:
        bar.close()
    table = write_report(Path(args.out))
    print(table_md(table))
    print(f"{summary.done}/{total} units ok, {summary.seconds:.0f}s this run")
    for unit, error in summary.failed:
        print(f"failed: {unit}: {_one_line(error, 200)}")
    for unit in summary.skipped:
        print(f"not run (a unit it needs failed): {unit}")
    return 0


def _add_report(p: argparse.ArgumentParser) -> None:
    p.add_argument("dir", help="a sweep directory (leaps-mj validate --out)")


def _cmd_report(args: argparse.Namespace) -> int:
    from leaps_mj.experiments.report import table_md, write_report
    from leaps_mj.experiments.validate import RESULTS

    if not (Path(args.dir) / RESULTS).is_file():
        raise UsageError(f"{args.dir}: no {RESULTS} (run leaps-mj validate --out {args.dir})")
    print(table_md(write_report(Path(args.dir))))
    return 0


# --- registry (name -> help, add-arguments, run); stages add their commands below ---------------

Command = tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]

COMMANDS: dict[str, Command] = {
    "check": ("parse a program file strictly and print its canonical form", _add_check, _cmd_check),
    "simplify": ("apply the readability rewrites and report them", _add_simplify, _cmd_simplify),
    "run": ("run a program on the arena: score, explain, render, log", _add_run, _cmd_run),
    "eval": ("evaluate a program on the same starts for every goal corner", _add_eval, _cmd_eval),
    # @commands: new sub-commands go here, in pipeline order
    "dataset": ("sample a program dataset (train/val/test + stats)", _add_dataset, _cmd_dataset),
    "train-vae": ("train the program VAE on a dataset", _add_train_vae, _cmd_train_vae),
    "eval-vae": ("evaluate a VAE checkpoint on a dataset split", _add_eval_vae, _cmd_eval_vae),
    "train-ppo": (
        "train the PPO meta-controller over latent programs",
        _add_train_ppo,
        _cmd_train_ppo,
    ),
    "search": (
        "find a program: CEM in latent space from the meta-controller",
        _add_search,
        _cmd_search,
    ),
    "tune": (
        "tune a program's numbers on a search's training episodes, its structure as written",
        _add_tune,
        _cmd_tune,
    ),
    "baseline": (
        "run a baseline under the search's budget and yardstick",
        _add_baseline,
        _cmd_baseline,
    ),
    "demo": (
        "the main job: a search per goal corner and one for all, on the shipped weights",
        _add_demo,
        _cmd_demo,
    ),
    "validate": (
        "the validation sweep: VAEs x meta-controllers x searches, resumable",
        _add_validate,
        _cmd_validate,
    ),
    "report": ("rebuild a sweep's table and figures from its results", _add_report, _cmd_report),
    "generalise": (
        "a program and the neural PPO baseline on goals, layouts and arenas they never saw",
        _add_generalise,
        _cmd_generalise,
    ),
}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="leaps-mj",
        description="Programmatic control policies on a MuJoCo arena: write, check, run, explain "
        "and evaluate programs; train the VAE and meta-controller; search for programs.",
        epilog="Bad input exits 2 with one line; Ctrl-C exits 130. 'leaps-mj COMMAND -h' for more.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add, _) in COMMANDS.items():
        add(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs one command inside the error boundary (:func:`boundary`)."""
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    name = ["leaps-mj"]  # the command's, once argparse has read it

    def command() -> int:
        args, unknown = build_parser().parse_known_args(argv)
        name[0] = f"leaps-mj {args.command}"
        if unknown:  # argparse names the top parser; after the command, the command refuses
            after = unknown[0] not in argv or argv.index(unknown[0]) > argv.index(args.command)
            who = name[0] if after else "leaps-mj"
            raise UsageError(f"{who}: unrecognized arguments: {clip_text(' '.join(unknown))}")
        return COMMANDS[args.command][2](args)

    return boundary(command, lambda: name[0])


def boundary(body: Callable[[], int], name: Callable[[], str]) -> int:
    """Runs ``body`` (a command, or a script's ``main``) and returns its exit status. The error
    boundary: a user error (``UserError``: bad text, value, path, checkpoint, dataset) is one
    line on stderr and exit 2; Ctrl-C is one line and 130; a full disk is one line and 1;
    anything else is a bug and keeps its traceback. ``name()`` names the command in those
    lines."""
    with _noting_interrupts() as interrupted:
        try:
            try:
                status = body()
                sys.stdout.flush()  # a write error on stdout surfaces here, inside the boundary
                interrupted[1] = True  # ended: a Ctrl-C from here on changes nothing
                return status
            except BaseException:
                interrupted[1] = True  # ended: its one line is printed whatever comes now
                _end_progress_bars()
                raise
        except UserError as e:  # ParseError reads FILE:LINE:COL: message
            print(_one_line(str(e)), file=sys.stderr)
            return EXIT_USAGE
        except KeyboardInterrupt:
            print(f"{name()}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except BrokenPipeError:  # e.g. `leaps-mj run ... | head`: the reader left, not an error
            _drop_stdout()
            return 0
        except OSError as e:
            where = f" {e.filename}" if e.filename else " (stdout)"
            if e.errno in (errno.EACCES, errno.EPERM, errno.EROFS):  # a place the user named
                print(f"{name()}: cannot write{where}: {e.strerror}", file=sys.stderr)
                return EXIT_USAGE
            if e.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
                raise
            _drop_stdout()
            print(f"{name()}: cannot write{where}: {e.strerror}", file=sys.stderr)
            return 1
        except Exception:
            if not interrupted[0]:
                raise
            # Ctrl-C inside a native call: MuJoCo's bindings, converting arguments when it came,
            # report it as their own error (a TypeError), not as the KeyboardInterrupt it was
            print(f"{name()}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED


def _end_progress_bars() -> None:
    """Closes the progress bars a command left open when it failed or was interrupted, so that
    the line saying so starts a line of its own, instead of being glued to a bar and followed
    by the bar drawn once more as it is collected."""
    tqdm = sys.modules.get("tqdm")
    if tqdm is not None:
        for bar in list(getattr(tqdm.tqdm, "_instances", ())):
            with suppress(Exception):  # a broken stderr must not replace the error being ended
                bar.close()


@contextmanager
def _noting_interrupts() -> Iterator[list[bool]]:
    """Ctrl-C as Python's default handler takes it (a KeyboardInterrupt), noted in the first
    flag yielded, so that the error it surfaces as from inside a native call still reads as an
    interrupt. Once the caller sets the second flag (the command has ended, its line is being
    printed), a Ctrl-C is only noted: raised there, it would be a traceback. Only in the main
    thread, and only over the default handler."""
    noted = [False, False]
    if threading.current_thread() is not threading.main_thread() or (
        signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield noted
        return

    def note(signum, frame):
        noted[0] = True
        if not noted[1]:
            signal.default_int_handler(signum, frame)

    signal.signal(signal.SIGINT, note)
    try:
        yield noted
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def _one_line(message: str, limit: int = 500) -> str:
    return clip_text(" ".join(message.split("\n")), limit)


def _drop_stdout() -> None:
    """Points stdout at /dev/null so the interpreter's last flush cannot fail again."""
    from contextlib import suppress

    with suppress(OSError, ValueError):  # no real file descriptor (e.g. captured by a test)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def console() -> None:
    """The ``leaps-mj`` executable: :func:`main`, then its status as the process's. Once the
    command has ended (its outputs whole or absent, its lines printed), a Ctrl-C while the
    interpreter shuts down is ignored: it would break the shutdown into a traceback, or end it
    by the signal before multiprocessing's clean-up (its tracker then warns of leaked
    semaphores). Nothing is left to wait on by then: every pool's workers are ended on Ctrl-C
    (:mod:`leaps_mj.workers`)."""
    status = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    console()
