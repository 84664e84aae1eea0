"""docs/cli.md has a section for every command, and names every option its --help lists; every
command's help says what it does."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from leaps_mj.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[2]
CLI_MD = (ROOT / "docs" / "cli.md").read_text()


def _section(name: str) -> str:
    m = re.search(rf"^## leaps-mj {re.escape(name)}\n(.*?)(?=^## |\Z)", CLI_MD, re.S | re.M)
    assert m, f"docs/cli.md has no section '## leaps-mj {name}'"
    return m.group(1)


def _subparsers():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_option_of_every_command_is_in_its_section(name):
    section = _section(name)
    options = [
        opt
        for action in _subparsers()[name]._actions
        for opt in action.option_strings
        if opt not in ("-h", "--help")
    ]
    missing = [opt for opt in options if f"`{opt}" not in section and f"{opt}`" not in section]
    assert missing == [], f"docs/cli.md, leaps-mj {name}: options not described"


@pytest.mark.parametrize("name", list(COMMANDS))
def test_every_command_says_what_it_does(name):
    help_text = COMMANDS[name].help
    assert len(help_text.split()) >= 8 and help_text[0].islower() and not help_text.endswith(".")
    assert _subparsers()[name].description == help_text


def test_search_says_it_refines_by_default():
    assert "refinement" in COMMANDS["search"].help and "CEM" in COMMANDS["search"].help


def test_the_sections_are_in_the_registrys_order():
    found = re.findall(r"^## leaps-mj (\S+)$", CLI_MD, re.M)
    assert found == list(COMMANDS)
