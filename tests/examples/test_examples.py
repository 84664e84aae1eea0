"""Every file in examples/ is one a user can copy: programs pass the strict parser and read
back to themselves; arena variants load and pass the checks."""

from pathlib import Path

import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.sim.variants import load_variant

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
PROGRAMS = sorted(EXAMPLES.glob("*.prog"))
ARENAS = sorted((EXAMPLES / "arenas").iterdir())


def test_there_are_examples():
    assert len(PROGRAMS) >= 5 and len(ARENAS) >= 2


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_program_parses_strictly(path):
    program = parse(path.read_text(), str(path))
    assert program.body
    assert parse(to_text(program)) == program


@pytest.mark.parametrize("path", ARENAS, ids=lambda p: p.name)
def test_arena_loads(path):
    variant = load_variant(path)  # load_variant runs the checks
    assert variant.obstacles
