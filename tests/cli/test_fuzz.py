"""Fuzzing the command line: random bytes, token soups, argument soups and damaged checkpoints.

Whatever comes in, `main` returns 0 or 2 (never a traceback), an exit 2 prints exactly one
line, and a refused command leaves no file behind. `main(argv)` runs in-process: a subprocess
costs about a second of imports per example."""

from __future__ import annotations

import io
import os
import tempfile
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from leaps_mj.cli import main
from leaps_mj.dsl.printer import to_text
from leaps_mj.dsl.tokens import Tok
from leaps_mj.search.ppo import shipped_meta_controller_path
from leaps_mj.vae.checkpoint import shipped_weights_path
from tests.dsl.strategies import programs

SEEK = Path(__file__).resolve().parents[2] / "examples" / "seek_goal.prog"


def fuzz(max_examples: int):
    return settings(
        max_examples=max_examples,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
        derandomize=True,  # the same examples on every run: CI stays reproducible
        database=None,
    )


class Accepted(Exception):
    """Raised in place of a search's real work: the arguments passed every check."""


@contextmanager
def scratch():
    """A fresh working folder for one example; the test compares its contents after."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory() as d:
        os.chdir(d)
        try:
            yield Path(d)
        finally:
            os.chdir(old)


def call(argv: list[str]) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as e:  # --help
            code = e.code
    return code, err.getvalue()


def assert_contract(code: int, err: str, folder: Path, before: set[str]) -> None:
    assert code in (0, 2), (code, err)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
        assert {p.name for p in folder.iterdir()} == before, "a refused command left files"


# --- program text ---------------------------------------------------------------------------

WORDS = [t.name for t in Tok if t not in (Tok.PAD, Tok.EOS)]
LEXEMES = st.sampled_from(
    [*WORDS, "{", "}", ";", "\n", "#c\n", "0.2", "-0.5", "1", "0.08", "1e9", "nan", "-inf"]
    + ["0x1", "1_0", "\u0660", "M\u041eVE", "move", "@", "..", "+", "\t", "\u00e9"]
)
SOUP = st.lists(LEXEMES, max_size=40).map(" ".join)


@st.composite
def near_programs(draw) -> str:
    """A valid program's text, cut or with a lexeme inserted now and then: mostly runnable."""
    text = to_text(draw(programs))
    edit = draw(st.sampled_from(["none", "none", "cut", "insert"]))
    if edit == "cut" and text:
        return text[: draw(st.integers(0, len(text) - 1))]
    if edit == "insert":
        at = draw(st.integers(0, len(text)))
        return text[:at] + " " + draw(LEXEMES) + " " + text[at:]
    return text


@fuzz(150)
@given(st.binary(max_size=300))
def test_random_bytes_as_a_program(data):
    with scratch() as d:
        (d / "p.prog").write_bytes(data)
        before = {"p.prog"}
        for command in ("check", "simplify"):
            assert_contract(*call([command, "p.prog"]), d, before)


@fuzz(150)
@given(SOUP)
def test_token_soup_check_and_simplify(text):
    with scratch() as d:
        (d / "p.prog").write_text(text, encoding="utf-8")
        for command in ("check", "simplify"):
            assert_contract(*call([command, "p.prog"]), d, {"p.prog"})


@fuzz(40)
@given(st.one_of(SOUP, near_programs()), st.sampled_from(["once", "cyclic"]))
def test_token_soup_run_and_eval(text, mode):
    with scratch() as d:
        (d / "p.prog").write_text(text, encoding="utf-8")
        argv = ["run", "p.prog", "--mode", mode, "--goal", "1,1", "--rrd", "r.rrd", "--json"]
        code, err = call(argv)
        assert_contract(code, err, d, {"p.prog"})
        if code == 0:
            assert (d / "r.rrd").exists()
        argv = ["eval", "p.prog", "--mode", mode, "--per-corner", "1", "--workers", "1"]
        assert_contract(*call(argv), d, {"p.prog", "r.rrd"} if code == 0 else {"p.prog"})


# --- argument soups ---------------------------------------------------------------------------

BAD = ["-1", "nan", "inf", "-inf", "1e9", "abc", "", "\u0661", "2" * 30, "x.avi", "/", "-0"]


def soup(options: dict[str, list[str]]):
    """Arguments for a command: most values good, some bad, now and then an unknown option, so
    both the refusals and the accepted paths get exercised."""

    def value(name: str):
        good = st.sampled_from(options.get(name, ["1"]))
        return st.one_of(good, good, st.sampled_from(BAD)).map(lambda v: [name, v])

    names = st.sampled_from([*options, *options, "--bogus"])
    return st.lists(names.flatmap(value), max_size=5).map(lambda ps: [a for p in ps for a in p])


RUN_OPTIONS = {
    "--goal": ["1,1", "0,0", "0.3,0.7", "0.5,0.5", "-0.1,0.5", "2,2"],
    "--start": ["0.2,0.2,0", "0.8,0.2,-1.5", "0.5,0.5,0", "0.95,0.95,0", "1,2"],
    "--seed": ["0", "1", "2147483647", "2147483648"],
    "--episodes": ["1", "2", "0"],
    "--mode": ["once", "cyclic"],
    "--video": ["v.png", "v.gif", "sub/v.png", "v.mp4"],
    "--rrd": ["r.rrd", "sub/r.rrd", "r.txt"],
}
EVAL_OPTIONS = {
    "--per-corner": ["1", "2", "0"],
    "--seed": ["0", "3"],
    "--mode": ["once", "cyclic"],
    "--workers": ["1", "0"],
    "--goal": ["all", "1,1", "0,1", "0.5,0.5", "north"],
}
SEARCH_OPTIONS = {
    "--goal": ["1,1", "all", "0,0", "0.5,0.5", "1"],
    "--seed": ["0", "5"],
    "--mode": ["once", "cyclic"],
    "--budget": ["1", "50", "0"],
    "--iterations": ["1", "3"],
    "--population": ["2", "8", "1"],
    "--sigma": ["0.5", "0", "1e-3"],
    "--restarts": ["0", "2"],
    "--tune-first": ["0", "10"],
    "--train-per-corner": ["1", "4"],
    "--heldout-per-corner": ["0", "5"],
    "--workers": ["1", "0"],
    "--vae": ["missing.pt", "p.prog"],
    "--ppo": ["missing.zip", "p.prog"],
}
REFINE_OPTIONS = {"--refine": ["0", "0", "2"], "--chains": ["1", "3"], "--tune": ["0", "5"]}
REFINE_OPTIONS |= {"--programs": ["1", "3"]}
REFINE_ONLY = ("--chains", "--tune", "--programs")


@fuzz(60)
@given(soup(RUN_OPTIONS))
def test_argument_soup_run(extra):
    with scratch() as d:
        (d / "p.prog").write_text("MOVE 0.2\nTURN 0.5\n")
        assert_contract(*call(["run", "p.prog", *extra]), d, {"p.prog"})


@fuzz(40)
@given(soup(EVAL_OPTIONS))
def test_argument_soup_eval(extra):
    with scratch() as d:
        (d / "p.prog").write_text("MOVE 0.2\n")
        extra = [*extra, "--per-corner", "1"] if "--per-corner" not in extra else extra
        assert_contract(*call(["eval", "p.prog", *extra]), d, {"p.prog"})


def refinement_off_with_its_options(command: str, extra: list[str]) -> bool:
    """Whether ``search`` is given --refine 0 (its last --refine) and an option of the
    refinement: a command that must be refused."""
    refine = [extra[i + 1] for i, a in enumerate(extra[:-1]) if a == "--refine"]
    return command == "search" and refine[-1:] == ["0"] and bool(set(REFINE_ONLY) & set(extra))


@fuzz(60)
@given(
    st.sampled_from(["search", "baseline random", "baseline hill-climb"]),
    soup(SEARCH_OPTIONS | REFINE_OPTIONS),
)
def test_argument_soup_search(monkeypatch, command, extra):
    """Arguments that pass every check reach the search, which is replaced by a sentinel; none
    that does not apply passes."""
    import leaps_mj.search.search as search

    def accepted(*args, **kwargs):
        raise Accepted

    monkeypatch.setattr(search, "run_search", accepted)
    with scratch() as d:
        (d / "p.prog").write_text("MOVE 0.2\n")
        try:
            code, err = call([*command.split(), "--out", "out", "--goal", "1,1", *extra])
        except Accepted:
            assert {p.name for p in d.iterdir()} == {"p.prog"}  # nothing written before work
            assert not refinement_off_with_its_options(command, extra), extra
            return
        assert_contract(code, err, d, {"p.prog"})


@fuzz(30)
@given(st.sampled_from(["0", "0", "3"]), soup({k: REFINE_OPTIONS[k] for k in REFINE_ONLY}))
def test_argument_soup_refinement(monkeypatch, rounds, more):
    """--refine 0 turns the refinement off: each of its options given beside it is refused."""
    import leaps_mj.search.search as search

    def accepted(*args, **kwargs):
        raise Accepted

    monkeypatch.setattr(search, "run_search", accepted)
    extra = ["--refine", rounds, *more]
    with scratch() as d:
        try:
            code, err = call(["search", "--out", "out", "--goal", "1,1", *extra])
        except Accepted:
            assert not refinement_off_with_its_options("search", extra), extra
            return
        assert_contract(code, err, d, set())


# --- checkpoints -----------------------------------------------------------------------------

GOOD = shipped_weights_path().read_bytes()
MC = shipped_meta_controller_path()


@st.composite
def damaged(draw, good: bytes) -> bytes:
    kind = draw(st.sampled_from(["truncate", "flip", "random", "splice"]))
    if kind == "truncate":
        return good[: draw(st.integers(0, len(good) - 1))]
    if kind == "flip":
        at = draw(st.lists(st.integers(0, len(good) - 1), min_size=1, max_size=8))
        data = bytearray(good)
        for i in at:
            data[i] ^= draw(st.integers(1, 255))
        return bytes(data)
    if kind == "random":
        return draw(st.binary(max_size=4000))
    cut = draw(st.integers(0, len(good)))
    return good[:cut] + draw(st.binary(max_size=200)) + good[cut:]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("fuzz") / "data"
    args = ["dataset", "--n", "40", "--seed", "1", "--max-tokens", "20", "--min-tokens", "4"]
    assert call([*args, "--out", str(out), "--no-progress"])[0] == 0
    return out


@fuzz(80)
@given(damaged(GOOD))
def test_damaged_checkpoints(dataset, data):
    """Loads either refuse with one line, or (a flip that changed nothing the loader reads)
    succeed: never a traceback."""
    with scratch() as d:
        (d / "v.pt").write_bytes(data)
        argv = ["eval-vae", "v.pt", "--data", str(dataset), "--limit", "1", "--prior-samples", "1"]
        code, err = call([*argv, "--threads", "1"])
        assert_contract(code, err, d, {"v.pt"})


@fuzz(40)
@given(damaged(MC.read_bytes()))
def test_damaged_meta_controllers(monkeypatch, data):
    import leaps_mj.search.search as search

    def accepted(*args, **kwargs):
        raise Accepted

    monkeypatch.setattr(search, "run_search", accepted)
    with scratch() as d:
        (d / "m.zip").write_bytes(data)
        (d / "m.json").write_bytes(MC.with_suffix(".json").read_bytes())
        try:
            code, err = call(["search", "--goal", "1,1", "--out", "o", "--ppo", "m.zip"])
        except Accepted:  # a change the loader does not read
            return
        assert_contract(code, err, d, {"m.zip", "m.json"})


NEURAL = Path(__file__).resolve().parents[2] / "leaps_mj" / "weights" / "ppo_neural.zip"
TORCH_WORDS = ("weights_only", "arbitrary code", "inline_container", "miniz", "PytorchStreamReader")
"""What torch says of a damaged file, in words meant for someone calling torch.load."""


@fuzz(40)
@given(damaged(NEURAL.read_bytes()))
def test_damaged_neural_policies(monkeypatch, data):
    import leaps_mj.search.neural as neural

    def accepted(*args, **kwargs):
        raise Accepted

    monkeypatch.setattr(neural, "evaluate_policy", accepted)
    with scratch() as d:
        (d / "p.zip").write_bytes(data)
        try:
            code, err = call(
                ["baseline", "ppo-neural", "--goal", "1,1", "--out", "o", "--policy", "p.zip"]
            )
        except Accepted:  # a change the loader does not read
            return
        assert_contract(code, err, d, {"p.zip"})
        assert not any(words in err for words in TORCH_WORDS), err


@fuzz(20)
@given(damaged(NEURAL.read_bytes()))
def test_a_damaged_policy_given_as_a_vae_is_named_as_what_it_is(dataset, data):
    with scratch() as d:
        (d / "v.pt").write_bytes(data)
        argv = ["eval-vae", "v.pt", "--data", str(dataset), "--limit", "1", "--prior-samples", "1"]
        code, err = call(argv)
        assert code == 2
        assert_contract(code, err, d, {"v.pt"})
        assert not any(words in err for words in TORCH_WORDS), err


NEURAL_OPTIONS = {"--env-steps": ["1", "64"], "--policy": [str(NEURAL)], "--seed": ["0", "3"]}
NEURAL_OPTIONS |= {"--heldout-per-corner": ["0", "2"], "--goal": ["all", "1,1"]}
PROGRAM_ONLY = {k: v for k, v in SEARCH_OPTIONS.items() if k not in ("--goal", "--seed", "--ppo")}
PROGRAM_ONLY.pop("--heldout-per-corner")


@fuzz(40)
@given(soup({**NEURAL_OPTIONS, **PROGRAM_ONLY}))
def test_argument_soup_neural_baseline(monkeypatch, extra):
    """ppo-neural refuses every program-search option it is given, whatever its value, and
    --env-steps beside --policy; what passes reaches the training or the judging."""
    import leaps_mj.search.neural as neural

    def accepted(*args, **kwargs):
        raise Accepted

    monkeypatch.setattr(neural, "train_neural", accepted)
    monkeypatch.setattr(neural, "evaluate_policy", accepted)
    with scratch() as d:
        try:
            code, err = call(["baseline", "ppo-neural", "--out", "out", "--goal", "1,1", *extra])
        except Accepted:
            code, err = 0, ""
        assert_contract(code, err, d, set())
        misplaced = [a for a in extra if a in PROGRAM_ONLY]
        if "--policy" in extra and "--env-steps" in extra:
            misplaced.append("--env-steps")
        if code == 0:
            assert not misplaced, extra
        elif misplaced and "goes with" in err:
            assert err.split(": ")[1].split(" goes with")[0] in misplaced, err
