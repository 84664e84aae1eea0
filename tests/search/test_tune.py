"""`leaps-mj tune`: a hand-written structure keeps its shape, gets its numbers from CMA-ES on a
search's training episodes, and the command keeps the CLI's contract."""

from __future__ import annotations

import json

import numpy as np
import pytest

from leaps_mj.cli import main
from leaps_mj.dsl.parser import parse
from leaps_mj.search.refine import structure

SKETCH = """# a sketch: the numbers are guesses
IF NOT FACING_GOAL 0.5 {
  TURN -0.9
} ELSE {
  IF NEAR_OBSTACLE 0.1 {
    TURN 1.0
    MOVE 0.1
  } ELSE {
    MOVE 0.3
  }
}
"""


@pytest.fixture
def sketch(tmp_path):
    path = tmp_path / "sketch.prog"
    path.write_text(SKETCH)
    return path


def _tune(sketch, out, *extra):
    args = ["tune", str(sketch), "--out", str(out), "--per-corner", "12", "--budget", "1500"]
    return main([*args, "--no-progress", *extra])


def test_tune_keeps_the_structure_and_gains_on_its_training_episodes(sketch, tmp_path, capsys):
    out = tmp_path / "new" / "tuned.prog"  # a folder made for it
    assert _tune(sketch, out, "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    tuned = parse(out.read_text(), str(out))  # the file reads back strictly, header and all
    assert structure(tuned) == structure(parse(SKETCH))
    assert tuned == parse(doc["program"]) and tuned != parse(SKETCH)
    assert doc["episodes"] == 48 and doc["parameters"] == 6
    assert doc["after"]["fitness"] > doc["before"]["fitness"]
    assert doc["after"]["success_rate"] >= doc["before"]["success_rate"]
    assert 1500 <= doc["evaluations"] <= 1500 + 48 * 16  # one CMA-ES generation past the budget
    header = [line for line in out.read_text().splitlines() if line.startswith("#")]
    assert header[0] == (
        f"# tuned by: leaps-mj tune {sketch} --train-on corners --seed 0 --per-corner 12 "
        "--budget 1500"
    )
    assert f"leaps-mj eval {out} --mode cyclic" in header[-1]


def test_the_same_seed_gives_the_same_program_and_another_seed_other_episodes(
    sketch, tmp_path, capsys
):
    docs = []
    for name, seed in (("a", "3"), ("b", "3"), ("c", "4")):
        assert _tune(sketch, tmp_path / f"{name}.prog", "--seed", seed, "--json") == 0
        docs.append(json.loads(capsys.readouterr().out))
    assert docs[0]["program"] == docs[1]["program"] and docs[0]["after"] == docs[1]["after"]
    assert docs[0]["before"] != docs[2]["before"]  # seed 4 draws other training starts


@pytest.mark.parametrize("train_on", ["layouts", "extra"])
def test_tune_on_layouts_or_one_case_trains_on_the_cases(sketch, tmp_path, capsys, train_on):
    out = tmp_path / "t.prog"
    assert _tune(sketch, out, "--train-on", train_on, "--per-corner", "4") == 0
    text = capsys.readouterr().out
    assert "training episodes (16): success" in text
    assert f"leaps-mj generalise {out} --per-case 250 --seed 0" in text
    assert f"--train-on {train_on}" in out.read_text().splitlines()[0]


def test_the_judging_command_names_the_corner_trained_on(sketch, tmp_path, capsys):
    out = tmp_path / "t.prog"
    assert _tune(sketch, out, "--goal", "1,0", "--per-corner", "8") == 0
    assert "training episodes (8): success" in capsys.readouterr().out
    judge = out.read_text().splitlines()[2]
    assert judge.endswith(
        f"leaps-mj eval {out} --mode cyclic --per-corner 1000 --seed 1000000 --goal 1,0"
    )


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_an_existing_output_is_refused_and_kept(sketch, tmp_path, capsys):
    out = tmp_path / "mine.prog"
    out.write_text("MOVE 0.1\n")
    assert _tune(sketch, out) == 2
    assert "exists; choose another file" in _one_line(capsys)
    assert out.read_text() == "MOVE 0.1\n"


def test_a_program_with_nothing_to_tune_is_one_line(tmp_path, capsys):
    empty = tmp_path / "empty.prog"
    empty.write_text("# nothing here\n")
    assert _tune(empty, tmp_path / "t.prog") == 2
    assert _one_line(capsys) == f"{empty}: the program has no parameter to tune"
    assert not (tmp_path / "t.prog").exists()


def test_layouts_and_goals_refuse_an_arena_and_a_corner(sketch, tmp_path, capsys):
    arena = tmp_path / "a.json"
    arena.write_text(json.dumps({"obstacles": []}))
    assert _tune(sketch, tmp_path / "t.prog", "--train-on", "layouts", "--arena", str(arena)) == 2
    assert "--arena goes with --train-on corners" in _one_line(capsys)
    assert _tune(sketch, tmp_path / "t.prog", "--train-on", "goals", "--goal", "1,1") == 2
    assert "--goal goes with --train-on corners" in _one_line(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "sketch.prog"]


def test_a_bad_arena_file_names_the_option(sketch, tmp_path, capsys):
    assert _tune(sketch, tmp_path / "t.prog", "--arena", str(tmp_path / "none.json")) == 2
    assert "leaps-mj tune: argument --arena: " in _one_line(capsys)


def test_ctrl_c_is_130_and_writes_nothing(sketch, tmp_path, capsys, monkeypatch):
    import leaps_mj.search.tune as tune

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune, "tune_program", interrupted)
    assert _tune(sketch, tmp_path / "t.prog") == 130
    assert _one_line(capsys) == "leaps-mj tune: interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sketch.prog"]


def test_the_headers_default_budget_is_the_tunings():
    from leaps_mj.cli.search import TUNE_BUDGET
    from leaps_mj.search.tune import DEFAULT_BUDGET

    assert TUNE_BUDGET == DEFAULT_BUDGET


def test_goal_all_is_all_in_any_case(sketch, tmp_path):
    """`--goal ALL` was taken as all four corners but compared as a corner: tune refused it with
    --train-on layouts, and headers recorded `--goal ALL`."""
    from leaps_mj.cli import build_parser

    out = str(tmp_path / "t.prog")
    for argv in (
        ["tune", str(sketch), "--train-on", "layouts", "--goal", "ALL", "--out", out],
        ["eval", str(sketch), "--goal", " All"],
        ["search", "--goal", "aLL", "--out", str(tmp_path / "s")],
    ):
        assert build_parser().parse_args(argv).goal == "all"
    assert build_parser().parse_args(["eval", str(sketch), "--goal", "1,1"]).goal == "1,1"


def test_a_program_of_thousands_of_numbers_tunes_in_memory_that_grows_with_its_length():
    """CMA-ES's full covariance grows with the square of the parameters: 100,000 of them (a 1 MB
    program) asked numpy for 75 GB. Above SEPARABLE_ABOVE it keeps the diagonal only."""
    import tracemalloc

    from leaps_mj.search.fitness import Found, ProgramScore
    from leaps_mj.search.tuning import SEPARABLE_ABOVE, TuneConfig, parameter_units, tune

    class Pool:  # scores a program by how far its numbers are from 0.5 of their ranges
        evaluations = 0

        def score(self, programs, n=None):
            self.evaluations += len(programs)
            return [
                ProgramScore(-float(np.abs(parameter_units(p) - 0.5).sum()), 0.0, 0.0)
                for p in programs
            ]

    program = parse("MOVE 0.1\n" * 5000)
    assert parameter_units(program).size == 5000 > SEPARABLE_ABOVE
    tracemalloc.start()
    best = tune(
        Found(program, None, ProgramScore(-1e9, 0.0, 0.0)), Pool(), TuneConfig(evals=200), seed=0
    )
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 250e6  # ~50 MB diagonal; the full 5000 x 5000 matrix (200 MB, and copies) ~630 MB
    assert structure(best.program) == structure(program)
    assert best.score.fitness > -1e9
