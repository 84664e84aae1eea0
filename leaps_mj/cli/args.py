"""Arguments of ``leaps-mj`` and of the scripts: every value checked before any work starts."""

from __future__ import annotations

import argparse
import math
import os
import re
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from leaps_mj.dsl.ast import Program
from leaps_mj.dsl.parser import parse
from leaps_mj.errors import UserError, clip_text
from leaps_mj.sim.geometry import Layout
from leaps_mj.sim.variants import BASE, Variant, VariantError, load_variant

SEED_MAX = 2**31 - 1
"""numpy's legacy and torch's seeders take a seed this large whole, with room for offsets."""
MAX_PROGRAM_BYTES = 10_000_000
"""A program file larger than this is refused (the longest programs take a few kB)."""


class UsageError(UserError):
    """Bad input named on the command line: printed as is, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse that reports a bad argument as one line (``leaps-mj run: argument --seed: ...``)
    through the same boundary as every other user error, instead of usage text and exit.

    ``renamed``: options that were renamed, old name -> new name; given under the old name,
    the command is refused with one line naming the new one. ``track_given``: the namespace
    parsed names the options given (:func:`given`)."""

    def __init__(
        self, *args, renamed: dict[str, str] | None = None, track_given: bool = False, **kwargs
    ):
        super().__init__(*args, **kwargs)
        self.renamed = dict(renamed or {})
        self.track_given = track_given
        self.seen: set[str] = set()  # the options given in the parse under way, by dest

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")

    def parse_known_args(self, args=None, namespace=None):  # type: ignore[override]
        for arg in args or ():
            if arg == "--":
                break
            old = arg.split("=", 1)[0]
            if old in self.renamed:
                raise UsageError(f"{self.prog}: {old} is now {self.renamed[old]}")
        self.seen = set()
        namespace, rest = super().parse_known_args(args, namespace)
        if self.track_given:  # a command's parser reads into a namespace of its own, copied
            given = getattr(namespace, GIVEN, frozenset())  # into this one
            setattr(namespace, GIVEN, frozenset(given | self.seen))
        return namespace, rest

    def _get_values(self, action, arg_strings):  # each option met on the command line
        self.seen.add(action.dest)
        return super()._get_values(action, arg_strings)

    def _get_value(self, action, arg_string):  # each value given, before its type reads it
        # An empty path would read as the working directory ('' is Path('.')): train-vae
        # --out '' trained into it. No option takes an empty value.
        if arg_string == "" and action.nargs != argparse.PARSER:  # PARSER: a command's words
            raise argparse.ArgumentError(action, "an empty value")
        return super()._get_value(action, arg_string)


GIVEN = "given_options"
"""The attribute of a parsed namespace holding the dests of the options given (see given)."""


def given(args: argparse.Namespace, dest: str) -> bool:
    """Whether option ``dest`` was given on the command line, whatever its value (a default
    given explicitly counts: ``--mode cyclic`` is refused where ``--mode`` does not apply)."""
    return dest in getattr(args, GIVEN, ())


def refuse_given(args: argparse.Namespace, flags: Iterable[str], goes_with: str) -> None:
    """Refuses the first of ``flags`` given: ``leaps-mj CMD: --OPT goes with GOES_WITH``."""
    for flag in flags:
        if given(args, flag.removeprefix("--").replace("-", "_")):
            raise UsageError(f"leaps-mj {args.command}: {flag} goes with {goes_with}")


# --- numbers ----------------------------------------------------------------------------------

# ASCII only, as in program text: int() and float() would also take "1_0", " 5" and "\u0665".
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|nan)", re.I)


def int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An argument type: an ASCII integer in [lo, hi] (no upper bound when ``hi`` is None)."""

    def parse_int(text: str) -> int:
        if not _INT.fullmatch(text):
            raise argparse.ArgumentTypeError(f"expected an integer, got {clip_text(text)!r}")
        value = int(text)
        if value < lo or (hi is not None and value > hi):
            want = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"must be {want}, got {value}")
        return value

    return parse_int


def float_in(lo: float, hi: float = math.inf, lo_open: bool = False) -> Callable[[str], float]:
    """An argument type: a finite ASCII decimal in [lo, hi] (``(lo, hi]`` with ``lo_open``)."""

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


seed_value = int_in(0, SEED_MAX)
"""An argument type: a seed."""
positive = int_in(1)
count = int_in(0)
workers_value = int_in(0, 256)
threads_value = int_in(1, 256)


def floats(text: str, n: int) -> list[float]:
    """``n`` comma-separated ASCII numbers (``--goal 0.5,1``, ``--start 0.2,0.2,-1.5``)."""
    parts = text.split(",")
    values = [float(v) for v in parts] if all(_FLOAT.fullmatch(v) for v in parts) else []
    if len(values) != n:
        raise argparse.ArgumentTypeError(
            f"takes {n} comma-separated numbers, got {clip_text(text)!r}"
        )
    return values


def pair_text(values: Sequence[float]) -> str:
    """Numbers as a ``--goal``/``--start`` value spells them: ``0.2,0.2,-1.5``."""
    return ",".join(f"{v:g}" for v in values)


_PAIR_OPTIONS = ("--goal", "--start")
_NUMBER_LIST = re.compile(r"-[0-9.][0-9.eE+-]*(,[0-9.eE+-]*)*")


def join_negative_values(argv: list[str]) -> list[str]:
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


def names(text: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    """A comma-separated list of names from ``allowed``, none twice (``--cases extra,big``)."""
    got = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in got if n not in allowed]
    if bad or not got:
        raise argparse.ArgumentTypeError(
            f"{clip_text(bad[0] if bad else text)!r} is not one of {', '.join(allowed)}"
        )
    twice = [n for k, n in enumerate(got) if n in got[:k]]
    if twice:  # it would run and print that case twice
        raise argparse.ArgumentTypeError(f"{twice[0]!r} is named twice")
    return got


# --- goals ------------------------------------------------------------------------------------


def goals_text(text: str) -> str:
    """A --goal of corners: ``all`` in any case is ``all`` (what the commands compare with and
    what a file's header records); a corner is checked against its arena later."""
    return "all" if text.strip().lower() == "all" else text


def corners(text: str, layout_goals: Sequence[tuple[float, float]]) -> tuple:
    """``all`` -> every goal corner of the arena; ``X,Y`` -> that corner.

    Raises:
        ValueError: Not ``X,Y`` or ``all``, or not a goal corner (the message names ``--goal``).
    """
    if text.strip().lower() == "all":
        return tuple(layout_goals)
    try:
        xy = tuple(float(v) for v in text.split(","))
    except ValueError:
        xy = ()
    if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
        raise ValueError(f"--goal takes X,Y or all, got {text!r}")
    if xy not in layout_goals:
        known = ", ".join(f"{g[0]:g},{g[1]:g}" for g in layout_goals)
        raise ValueError(f"--goal {text}: not a goal corner of the arena ({known}, or all)")
    return (xy,)


def goal_arg(goals: Sequence[tuple[float, float]]) -> str:
    """How ``--goal`` spells these goals: ``all`` or ``X,Y``."""
    return "all" if len(goals) > 1 else f"{goals[0][0]:g},{goals[0][1]:g}"


def command_corners(args: argparse.Namespace) -> tuple:
    """The corners ``args.goal`` names in ``args.arena`` (the packaged arena when None)."""
    arena = getattr(args, "arena", None) or BASE
    if arena.free_goals and args.goal.strip().lower() != "all":
        raise UsageError(
            f"leaps-mj {args.command}: --goal {args.goal}: the arena draws a free goal for "
            "every episode; use --goal all"
        )
    try:
        return corners(args.goal, arena.layout.goals)
    except ValueError as e:
        raise UsageError(f"leaps-mj {args.command}: {e}") from e


def corners_only(args: argparse.Namespace, option: str) -> None:
    """Refuses ``option`` (given) unless training is on the corners: the cases draw
    their own layouts and goals."""
    train_on = getattr(args, "train_on", "corners")
    if train_on != "corners":
        raise UsageError(
            f"leaps-mj {args.command}: --train-on {train_on} draws its own layouts and goals; "
            f"{option} goes with --train-on corners"
        )


# --- arenas -----------------------------------------------------------------------------------


def arena_file(text: str) -> Variant:
    """``--arena FILE``: an arena variant (.json/.toml), read and checked before any work."""
    try:
        return load_variant(text)
    except VariantError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_arena(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--arena",
        type=arena_file,
        default=None,
        metavar="FILE",
        help="an arena variant (.json or .toml; docs/task.md); default the packaged arena",
    )


def arena_of(args: argparse.Namespace):
    """The compiled arena of --arena (None: the packaged one)."""
    v = getattr(args, "arena", None)
    return v.arena() if v is not None else None


def layout_of(args: argparse.Namespace) -> Layout:
    return (getattr(args, "arena", None) or BASE).layout


# --- files ------------------------------------------------------------------------------------


def out_file(*suffixes: str) -> Callable[[str], str]:
    """An argument type: an output file ending in one of ``suffixes``, not a directory, in a
    directory that can be written."""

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
        check_writable_dir(path.parent, argparse.ArgumentTypeError)
        return text

    return check


def check_writable_dir(out: Path, error: type[Exception] = UsageError) -> None:
    """Raises ``error`` unless ``out`` is, or can be made, a folder this process can write. The
    nearest folder that exists is tried with a file made and removed there: permissions alone
    pass a pseudo file system such as /proc, and a link to a missing folder looks missing."""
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
    except OSError as e:  # a name too long
        raise error(f"{out}: cannot write there ({e.strerror})") from e
    try:
        with tempfile.NamedTemporaryFile(dir=probe, prefix=".leaps-mj-probe-"):
            pass
    except OSError as e:  # a pseudo file system, a read-only mount, a full disk or inode table
        where = "it" if probe == out else str(probe)
        raise error(
            f"{out}: cannot write there (making a file in {where} fails: {e.strerror}); choose "
            "a folder on a disk you can write"
        ) from e


def check_out(out: Path, written: Iterable[str]) -> None:
    """Refuses an output directory before any work starts: a result there, a file of the same
    name as one the command writes (it would be replaced), a file in the way, or no permission
    to create it."""
    check_writable_dir(out)  # first: it also refuses names the system cannot take
    if (out / "result.json").exists():
        raise UsageError(f"{out}: holds a result already; choose another --out")
    for name in written:
        if (out / name).exists() or (out / name).is_symlink():
            raise UsageError(f"{out}: holds {name}, which the command writes; choose another --out")


def read_program(path: str) -> Program:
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
