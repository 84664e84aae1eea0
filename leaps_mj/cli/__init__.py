"""The ``leaps-mj`` command: the registry of commands, the parser and the entry point. Each
command is a thin call into its stage (``programs``, ``models``, ``search``, ``experiments``);
every one runs inside :func:`leaps_mj.cli.contract.boundary`."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from typing import NamedTuple

import leaps_mj
from leaps_mj.cli import experiments, models, programs, search
from leaps_mj.cli.args import Parser, UsageError, join_negative_values
from leaps_mj.cli.contract import EXIT_INTERRUPTED, EXIT_USAGE, boundary
from leaps_mj.errors import clip_text

__all__ = ["COMMANDS", "EXIT_INTERRUPTED", "EXIT_USAGE", "boundary", "build_parser", "main"]


class Command(NamedTuple):
    """A sub-command: its one-line help (what it does, by default too), how it adds its
    arguments, and how it runs."""

    help: str
    add: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


_GROUPS = (programs.COMMANDS, models.COMMANDS, search.COMMANDS, experiments.COMMANDS)
_ORDER = (
    *("check", "simplify", "run", "eval"),
    *("dataset", "train-vae", "eval-vae", "train-ppo"),
    *("search", "tune", "baseline", "demo", "validate", "report", "generalise"),
)
COMMANDS: dict[str, Command] = {
    name: Command(*group[name]) for name in _ORDER for group in _GROUPS if name in group
}
"""Every command, in pipeline order (a test holds each group's commands all registered)."""
RENAMED = {"search": search.RENAMED, "baseline": search.RENAMED}
"""Options renamed, by command: given under the old name, refused naming the new one."""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="leaps-mj",
        description="Programmatic control policies on a MuJoCo arena: write, check, run, explain "
        "and judge programs; search for them; train the VAE and meta-controller the search "
        "uses.",
        epilog="Bad input exits 2 with one line; Ctrl-C exits 130. 'leaps-mj COMMAND -h' for "
        "more; docs/cli.md for every option.",
        track_given=True,
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add, _) in COMMANDS.items():
        add(
            sub.add_parser(
                name,
                help=help_text,
                description=help_text,
                renamed=RENAMED.get(name, {}),
                track_given=True,
            )
        )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs one command inside the error boundary (:func:`boundary`)."""
    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    name = ["leaps-mj"]  # the command's, once argparse has read it

    def command() -> int:
        args, unknown = build_parser().parse_known_args(argv)
        name[0] = f"leaps-mj {args.command}"
        if unknown:  # argparse names the top parser; after the command, the command refuses
            after = unknown[0] not in argv or argv.index(unknown[0]) > argv.index(args.command)
            who = name[0] if after else "leaps-mj"
            raise UsageError(f"{who}: unrecognized arguments: {clip_text(' '.join(unknown))}")
        return COMMANDS[args.command].run(args)

    return boundary(command, lambda: name[0])


def console() -> None:
    """The ``leaps-mj`` executable: :func:`main`, then its status as the process's. Once the
    command has ended (its outputs whole or absent, its lines printed), a Ctrl-C while the
    interpreter shuts down is ignored: it would break the shutdown into a traceback, or end it
    by the signal before multiprocessing's clean-up (its tracker then warns of leaked
    semaphores). Nothing is left to wait on by then: every pool's workers are ended on Ctrl-C
    (:mod:`leaps_mj.workers`)."""
    if signal.getsignal(signal.SIGINT) is leaps_mj._interrupted_while_starting:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # the boundary takes it now
    status = main()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.exit(status)
