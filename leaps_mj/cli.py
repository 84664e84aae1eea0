"""The ``leaps-mj`` command: parses arguments and calls the stages; no logic of its own."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from leaps_mj.dsl.parser import ParseError, parse
from leaps_mj.dsl.printer import to_text

EXIT_USAGE = 2


def _read_program(path: str):
    """Reads and strictly parses a program file; ParseError carries FILE:LINE:COL."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise SystemExit(f"{path}: cannot read: {e.strerror}") from e
    return parse(text, source=path)


def _fail_parse(e: ParseError) -> int:
    print(str(e), file=sys.stderr)
    return EXIT_USAGE


# --- check -------------------------------------------------------------------------------------


def _add_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file (printed form or token form)")


def _cmd_check(args: argparse.Namespace) -> int:
    try:
        program = _read_program(args.file)
    except ParseError as e:
        return _fail_parse(e)
    print(to_text(program))
    return 0


# --- simplify ----------------------------------------------------------------------------------


def _add_simplify(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file")
    p.add_argument("--quiet", action="store_true", help="print only the simplified program")


def _cmd_simplify(args: argparse.Namespace) -> int:
    from leaps_mj.dsl.simplify import simplify

    try:
        program = _read_program(args.file)
    except ParseError as e:
        return _fail_parse(e)
    result = simplify(program)
    if not args.quiet:
        if result.applied:
            for name, count in result.applied.items():
                print(f"# {name}: {count}", file=sys.stderr)
        else:
            print("# already simple: no rewrite applied", file=sys.stderr)
    print(to_text(result.program))
    return 0


# --- registry (name -> help, add-arguments, run); stages add their commands below ---------------

Command = tuple[str, Callable[[argparse.ArgumentParser], None], Callable[[argparse.Namespace], int]]

COMMANDS: dict[str, Command] = {
    "check": ("parse a program file strictly and print its canonical form", _add_check, _cmd_check),
    "simplify": ("apply the readability rewrites and report them", _add_simplify, _cmd_simplify),
    # @commands: new sub-commands go here, in pipeline order
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="leaps-mj", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (help_text, add, _) in COMMANDS.items():
        add(sub.add_parser(name, help=help_text, description=help_text))
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return COMMANDS[args.command][2](args)


if __name__ == "__main__":
    sys.exit(main())
