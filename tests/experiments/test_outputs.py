"""The files the commands write name paths safely: a written program parses back to exactly the
program found whatever the paths, and the commands in its header read the paths back in a
shell."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from leaps_mj.cli import main
from leaps_mj.dsl.parser import parse
from leaps_mj.dsl.printer import to_text
from leaps_mj.experiments.outputs import found_by, shell_word, tune_header, tune_judge_command
from leaps_mj.search.fitness import FitnessConfig, ProgramScore
from leaps_mj.search.search import SearchConfig
from leaps_mj.search.tune import TuneProgramConfig
from leaps_mj.sim.variants import BASE

PROGRAM = parse("IF NOT FACING_GOAL 0.5 { TURN 0.5 } ELSE { MOVE 0.2 }")
NASTY = [
    "plain.prog",
    "two words.prog",
    "x\nMOVE 0.3 #.prog",
    "it's here",
    "tab\tand\rreturn",
    "line\u2028separator",
    "back\\slash $HOME `cmd`",
    "é and \U0001f600",
    os.fsdecode(b"not \xff utf-8"),
    "",
]


def _tuned_file(path: str) -> str:
    cfg = TuneProgramConfig(goals=BASE.layout.goals, fitness=FitnessConfig(train_on="layouts"))
    score = ProgramScore(fitness=1.0, mean_return=1.0, success_rate=0.5)
    result = SimpleNamespace(
        before=score, after=score, episodes=4, parameters=3, evaluations=10, seconds=1.0
    )
    judge = tune_judge_command(Path(path), cfg, path)
    header = tune_header(path, cfg, result, judge, path, {"budget": 10})
    return "\n".join(header) + "\n" + to_text(PROGRAM) + "\n"


def _search_file(path: str) -> str:
    cfg = SearchConfig(goals=BASE.layout.goals, arena=BASE)
    header = found_by(f"search --from {shell_word(path)}", cfg, Path(path))
    return header + "\n" + to_text(PROGRAM) + "\n"


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_a_written_program_parses_back_whatever_the_paths(path):
    for text in (_tuned_file(path), _search_file(path)):
        assert parse(text) == PROGRAM
        assert "\n".join(text.splitlines()[-5:]).count("#") == 0  # the program has no comment


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_a_shell_word_is_one_line(text):
    word = shell_word(text)
    assert "\n" not in word and "\r" not in word and word.isprintable()


@pytest.mark.parametrize("text", NASTY)
def test_a_shell_reads_a_shell_word_back(text):
    r = subprocess.run(["bash", "-c", f"printf '%s' {shell_word(text)}"], capture_output=True)
    assert r.stdout == os.fsencode(text)


def test_tune_and_search_write_programs_that_parse_back_with_a_newline_in_a_path(tmp_path):
    """`--out $'x\\nMOVE 0.3 #.prog'` once made the written program start with MOVE 0.300."""
    import json
    import sys

    from leaps_mj.search.edits import structure

    sketch = tmp_path / "sketch.prog"
    sketch.write_text(to_text(PROGRAM) + "\n")
    out = tmp_path / "x\nMOVE 0.3 #.prog"
    tiny = ["--per-corner", "2", "--budget", "40", "--no-progress"]
    assert main(["tune", str(sketch), "--out", str(out), *tiny]) == 0
    text = out.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 3 + len(to_text(PROGRAM).splitlines())
    assert structure(parse(text)) == structure(PROGRAM)  # the tuned program, nothing added
    folder = tmp_path / "out\ndir"
    args = ["search", "--from", str(sketch), "--goal", "1,1", "--refine", "0"]
    args += ["--heldout-per-corner", "2", "--no-video", "--no-progress", "--out", str(folder)]
    assert main(args) == 0
    best = (folder / "best.prog").read_text()
    assert best.endswith("\n") and parse(best) == PROGRAM
    assert len(best.splitlines()) == 1 + len(to_text(PROGRAM).splitlines())
    command = json.loads((folder / "result.json").read_text())["eval_command"]
    command = command.replace("leaps-mj", f"{shell_word(sys.executable)} -m leaps_mj.cli", 1)
    r = subprocess.run(["bash", "-c", command], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr  # the shell read the folder's name back
