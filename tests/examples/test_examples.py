"""Every file in examples/ is one a user can copy: programs pass the strict parser and read
back to themselves, each says in a one-line header what it shows and how it was made, and there
are few enough to read; arena variants load and pass the checks."""

from pathlib import Path

import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.sim.variants import load_variant

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
PROGRAMS = sorted(EXAMPLES.glob("*.prog"))
ARENAS = sorted((EXAMPLES / "arenas").iterdir())
MAX_PROGRAMS = 14
"""Programs anywhere under examples/: those a user learns from or starts from; the programs
behind measurements live beside the docs that use them (docs/experiments/programs/)."""


def test_there_are_examples_and_not_too_many():
    assert len(PROGRAMS) >= 5 and len(ARENAS) >= 2
    assert len(list(EXAMPLES.rglob("*.prog"))) <= MAX_PROGRAMS


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_program_parses_strictly(path):
    program = parse(path.read_text(), str(path))
    assert program.body
    assert parse(to_text(program)) == program


@pytest.mark.parametrize("path", PROGRAMS, ids=lambda p: p.name)
def test_program_has_a_one_line_header(path):
    first, second = path.read_text().splitlines()[:2]
    assert first.startswith("# ") and len(first) > 40
    assert not second.startswith("#"), "one header line (a blank line before body comments)"


@pytest.mark.parametrize("path", ARENAS, ids=lambda p: p.name)
def test_arena_loads(path):
    variant = load_variant(path)  # load_variant runs the checks
    assert variant.obstacles


def test_the_programs_the_readme_shows_are_the_examples():
    """The README prints two examples in a compact form: they must be the files' programs."""
    readme = (ROOT / "README.md").read_text()
    for name in ("found_all_corners.prog", "seek_goal.prog"):
        at = readme.index(f"examples/{name}")
        block = readme[readme.index("```\n", at) + 4 :]
        shown = block[: block.index("```")]
        assert parse(shown) == parse((EXAMPLES / name).read_text()), name
