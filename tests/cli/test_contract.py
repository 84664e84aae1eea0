"""The command-line contract, class by class: bad input exits 2 with one line naming what and
where, Ctrl-C exits 130, outputs are whole or absent, and a bug keeps its traceback."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from leaps_mj import cli
from leaps_mj.cli import args as cli_args
from leaps_mj.cli import contract as cli_boundary
from leaps_mj.cli import main
from leaps_mj.vae.checkpoint import shipped_weights_path

SEEK = Path(__file__).resolve().parents[2] / "examples" / "seek_goal.prog"


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def files_under(path: Path) -> set[str]:
    return {str(p.relative_to(path)) for p in path.rglob("*")}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("contract") / "data"
    args = ["dataset", "--n", "40", "--seed", "1", "--max-tokens", "20", "--min-tokens", "4"]
    assert main([*args, "--out", str(out), "--no-progress"]) == 0
    return out


@pytest.fixture
def python_takes_ctrl_c():
    """Python's own Ctrl-C handler, as a terminal's foreground job has it (pytest started as a
    background job from a script has SIGINT ignored), for the tests that send one to themselves."""
    import signal

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


# --- the boundary itself --------------------------------------------------------------------


def test_an_internal_error_is_not_swallowed(monkeypatch):
    def broken(args):
        raise RuntimeError("a bug")

    name, add, _ = cli.COMMANDS["check"]
    monkeypatch.setitem(cli.COMMANDS, "check", cli.Command(name, add, broken))
    with pytest.raises(RuntimeError, match="a bug"):
        main(["check", str(SEEK)])


def test_argparse_errors_are_one_line(capsys):
    assert main(["run"]) == 2
    assert one_line_error(capsys).startswith("leaps-mj run: the following arguments are required")
    assert main(["frobnicate"]) == 2
    assert "invalid choice: 'frobnicate'" in one_line_error(capsys)
    # an option the command does not take is named with the command, not the top parser
    assert main(["generalise", str(SEEK), "--arena", "a.json", "--per-case", "1"]) == 2
    assert one_line_error(capsys) == "leaps-mj generalise: unrecognized arguments: --arena a.json"
    assert main(["--arena=a.json", "check", str(SEEK)]) == 2  # before the command: the top's
    assert one_line_error(capsys) == "leaps-mj: unrecognized arguments: --arena=a.json"


def test_ctrl_c_is_130_with_one_line_and_no_output_left(tmp_path, capsys, monkeypatch):
    import leaps_mj.viz.render as render

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "write_video", interrupted)
    video = tmp_path / "v.mp4"
    assert main(["run", str(SEEK), "--episodes", "2", "--video", str(video)]) == 130
    assert one_line_error(capsys) == "leaps-mj run: interrupted"
    assert files_under(tmp_path) == set()


def test_ctrl_c_that_a_native_call_turns_into_its_own_error_is_still_130(
    capsys, monkeypatch, python_takes_ctrl_c
):
    """MuJoCo's bindings, converting arguments when Ctrl-C comes, raise a TypeError instead of
    the KeyboardInterrupt (seen in generalise, which builds an arena per episode)."""
    import signal

    def binding_call(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):  # the handler runs between bytecodes
                pass
        except KeyboardInterrupt:
            raise TypeError("incompatible function arguments") from None
        raise AssertionError("no interrupt came")

    name, add, _ = cli.COMMANDS["check"]
    monkeypatch.setitem(cli.COMMANDS, "check", cli.Command(name, add, binding_call))
    assert main(["check", str(SEEK)]) == 130
    assert one_line_error(capsys) == "leaps-mj check: interrupted"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back

    def bug(args):  # the same error with no Ctrl-C is a bug, traceback and all
        raise TypeError("incompatible function arguments")

    monkeypatch.setitem(cli.COMMANDS, "check", cli.Command(name, add, bug))
    with pytest.raises(TypeError):
        main(["check", str(SEEK)])


def test_a_progress_bar_left_open_does_not_swallow_the_line(capsys, monkeypatch):
    """A command interrupted under a progress bar (dataset, train-vae, train-ppo, demo, validate
    without --no-progress): the line starts a line of its own and nothing is drawn after it."""
    from tqdm import tqdm

    def busy(args):
        bar = tqdm(total=10, file=sys.stderr)
        bar.update(3)
        raise KeyboardInterrupt

    name, add, _ = cli.COMMANDS["check"]
    monkeypatch.setitem(cli.COMMANDS, "check", cli.Command(name, add, busy))
    assert main(["check", str(SEEK)]) == 130
    err = capsys.readouterr().err
    assert "3/10" in err
    assert err.endswith("\nleaps-mj check: interrupted\n"), repr(err)


def test_ctrl_c_while_the_process_ends_is_ignored(monkeypatch):
    """After the command (outputs written, lines printed), a Ctrl-C during the interpreter's
    shutdown changes nothing: no traceback from inside it, and the status stays the command's."""
    import signal

    old = signal.getsignal(signal.SIGINT)
    try:
        for status in (0, 2, 130):
            monkeypatch.setattr(cli, "main", lambda status=status: status)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            with pytest.raises(SystemExit) as done:
                cli.console()
            assert done.value.code == status
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def test_a_program_is_read_from_a_file_or_a_pipe_up_to_its_cap(tmp_path, capsys, monkeypatch):
    """A pipe (`leaps-mj check /dev/stdin`, `<(...)`) is read as a file is; a device that never
    ends (/dev/zero ran out of memory) and a huge file are refused at the cap."""
    r, w = os.pipe()
    os.write(w, b"MOVE 0.2\n")
    os.close(w)
    try:
        assert main(["check", f"/dev/fd/{r}"]) == 0
    finally:
        os.close(r)
    assert capsys.readouterr().out == "MOVE 0.200\n"
    assert main(["check", str(tmp_path)]) == 2
    assert one_line_error(capsys) == f"{tmp_path}: a directory, not a program file"
    monkeypatch.setattr(cli_args, "MAX_PROGRAM_BYTES", 1000)
    assert main(["check", "/dev/zero"]) == 2
    assert one_line_error(capsys) == "/dev/zero: larger than 1000 bytes: not a program file"
    monkeypatch.setattr(cli_args, "MAX_PROGRAM_BYTES", 10)
    assert main(["check", str(SEEK)]) == 2
    assert one_line_error(capsys) == f"{SEEK}: larger than 10 bytes: not a program file"


@pytest.mark.parametrize(
    "argv, option",
    [
        (["check", ""], "file"),
        (["train-vae", "--data", "d", "--out", ""], "--out"),
        (["report", ""], "dir"),
        (["eval", str(SEEK), "--goal", ""], "--goal"),
    ],
)
def test_an_empty_value_is_refused(tmp_path, capsys, monkeypatch, argv, option):
    """'' is the working directory to a path: train-vae --out '' trained into it."""
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert one_line_error(capsys).endswith(f"argument {option}: an empty value")
    assert files_under(tmp_path) == set()


def test_a_second_ctrl_c_while_the_line_is_printed_changes_nothing(
    capsys, monkeypatch, python_takes_ctrl_c
):
    """The command has ended and its line is on its way out: a Ctrl-C then (the second of two
    pressed together) is no traceback, and the status is the command's."""
    import signal

    real = cli_boundary.one_line

    def one_line_meanwhile_interrupted(message, *args):
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # the handler runs between bytecodes
            pass
        return real(message, *args)

    monkeypatch.setattr(cli_boundary, "one_line", one_line_meanwhile_interrupted)
    try:
        status = main(["check", "missing.prog"])
    except KeyboardInterrupt:  # raised, it ends the whole test session: fail this test alone
        pytest.fail("the Ctrl-C escaped the boundary")
    assert status == 2
    assert one_line_error(capsys) == "missing.prog: cannot read: No such file or directory"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back


def test_stdout_on_a_full_device_is_one_line_not_a_traceback():
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        r = subprocess.run(
            [sys.executable, "-m", "leaps_mj.cli", "check", str(SEEK)],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            check=False,
        )
    assert r.returncode == 1
    assert r.stderr.strip() == "leaps-mj check: cannot write (stdout): No space left on device"


# --- program files --------------------------------------------------------------------------


@pytest.mark.parametrize("command", ["check", "simplify", "run", "eval", "generalise"])
def test_a_file_that_is_not_utf8(tmp_path, capsys, command):
    bad = tmp_path / "latin1.prog"
    bad.write_bytes(b"MOVE 0.2\n# caf\xe9\n")
    assert main([command, str(bad)]) == 2
    assert one_line_error(capsys) == (
        f"{bad}:2:6: not UTF-8 text (byte 0xe9); a program file is plain text"
    )


def test_deep_nesting_is_a_message_not_a_recursion_error(tmp_path, capsys):
    deep = tmp_path / "deep.prog"
    deep.write_text("IF NEAR_GOAL 0.2 {\n" * 400 + "MOVE 0.1\n" + "}\n" * 400)
    assert main(["check", str(deep)]) == 2
    assert one_line_error(capsys) == f"{deep}:101:1: blocks nested more than 100 deep"
    ok = tmp_path / "ok.prog"
    ok.write_text("IF NEAR_GOAL 0.2 {\n" * 100 + "MOVE 0.1\n" + "}\n" * 100)
    assert main(["run", str(ok), "--json"]) == 0  # the deepest accepted program runs


@pytest.mark.parametrize(
    "text, message",
    [
        ("MOVE \u0660.2", "character 1 is '\u0660' (U+0660 ARABIC-INDIC DIGIT ZERO), not ASCII"),
        ("MOVE 0x10", "bad number '0x10': parameters are decimal numbers"),
        ("MOVE 1_0", "bad number '1_0'"),
        ("M\u041eVE 0.2", "unknown word 'M\u041eVE': character 2 is '\u041e' (U+041E CYRILLIC"),
        ("X" * 1_000_000, "unknown word 'XXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXXX...'"),
    ],
)
def test_strict_parser_messages(tmp_path, capsys, text, message):
    f = tmp_path / "p.prog"
    f.write_text(text)
    assert main(["check", str(f)]) == 2
    line = one_line_error(capsys)
    assert message in line and len(line) < 200


# --- values and options -----------------------------------------------------------------------


_BASE = ["--goal", "1,1", "--out", "o"]
_PROGRAM_BASELINES = "goes with the program baselines (random, hill-climb, cem-prior)"


@pytest.mark.parametrize(
    "argv, says",
    [
        (["baseline", "random", *_BASE, "--policy", "p.zip"], "--policy goes with baseline ppo"),
        (["baseline", "hill-climb", *_BASE, "--env-steps", "100"], "--env-steps goes with base"),
        (["baseline", "cem-prior", *_BASE, "--policy", "p.zip"], "--policy goes with baseline p"),
        (["baseline", "ppo-neural", *_BASE, "--budget", "100"], f"--budget {_PROGRAM_BASELINES}"),
        (["baseline", "ppo-neural", *_BASE, "--iterations", "3"], "--iterations goes with the"),
        (["baseline", "ppo-neural", *_BASE, "--mode", "cyclic"], "--mode goes with the program"),
        (["baseline", "ppo-neural", *_BASE, "--vae", "v.pt"], "--vae goes with the program"),
        (["baseline", "ppo-neural", *_BASE, "--no-video"], "--no-video goes with the program"),
        (["baseline", "ppo-neural", *_BASE, "--workers", "1"], "--workers goes with the program"),
        (
            ["baseline", "ppo-neural", *_BASE, "--policy", str(SEEK), "--env-steps", "100"],
            "--env-steps goes with training (--policy judges a trained policy)",
        ),
        (["search", *_BASE, "--refine", "0", "--chains", "3"], "--chains goes with the refinement"),
        (["search", *_BASE, "--refine", "0", "--programs", "3"], "--programs goes with the refi"),
        (["search", *_BASE, "--refine", "0", "--tune", "5"], "--tune goes with the refinement"),
        (["search", *_BASE, "--refine", "0", "--tune", "200000"], "--tune goes with the refine"),
    ],
)
def test_an_option_that_does_not_apply_is_refused_naming_what_it_goes_with(
    tmp_path, capsys, monkeypatch, argv, says
):
    """Each was silently ignored: a user who asked for it would not learn it did nothing."""
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    line = one_line_error(capsys)
    assert line.startswith(f"leaps-mj {argv[0]}: ") and says in line, line
    assert files_under(tmp_path) == set()


def test_the_refinement_options_are_taken_when_it_runs(monkeypatch):
    """--chains and --tune default to None so that one given can be told from one not given;
    the search still gets the defaults."""
    from leaps_mj.cli.search import REFINE_CHAINS, REFINE_TUNE, _search_config

    args, _ = cli.build_parser().parse_known_args(["search", *_BASE])
    cfg = _search_config(args, "cem")
    assert cfg.refine.chains == REFINE_CHAINS
    assert cfg.refine.choice_tuning.evals == REFINE_TUNE
    args, _ = cli.build_parser().parse_known_args(
        ["search", *_BASE, "--chains", "3", "--tune", "0"]
    )
    cfg = _search_config(args, "cem")
    assert cfg.refine.chains == 3 and cfg.refine.choice_tuning.evals == 0


@pytest.mark.parametrize(
    "argv, option",
    [
        (["run", str(SEEK), "--seed", "-1"], "--seed"),
        (["eval", str(SEEK), "--seed", "-1"], "--seed"),
        (["eval", str(SEEK), "--workers", "-1"], "--workers"),
        (["eval", str(SEEK), "--per-corner", "0"], "--per-corner"),
        (["eval", str(SEEK), "--per-corner", "1_0"], "--per-corner"),
        (["eval", str(SEEK), "--seed", "\u0665"], "--seed"),
        (["run", str(SEEK), "--goal", "\u0661,1"], "--goal"),
        (["run", str(SEEK), "--episodes", "0"], "--episodes"),
        (["search", "--goal", "1,1", "--out", "o", "--sigma", "nan"], "--sigma"),
        (["search", "--goal", "1,1", "--out", "o", "--workers", "-1"], "--workers"),
        (["train-ppo", "--out", "o", "--seed", "-1"], "--seed"),
        (["baseline", "random", "--goal", "1,1", "--out", "o", "--budget", "0"], "--budget"),
        (["generalise", str(SEEK), "--per-case", "0"], "--per-case"),
        (["generalise", str(SEEK), "--seed", "-3"], "--seed"),
        (["generalise", str(SEEK), "--figure", "gen.jpg"], "--figure"),
        (["generalise", str(SEEK), "--cases", "goals,nowhere"], "--cases"),
        (["search", "--goal", "all", "--out", "o", "--train-on", "mazes"], "--train-on"),
        (["search", "--goal", "all", "--out", "o", "--arena", "none.json"], "--arena"),
        (["demo", "--out", "o", "--arena", "arena.xml"], "--arena"),
        (["tune", str(SEEK), "--out", "t.prog", "--budget", "0"], "--budget"),
        (["tune", str(SEEK), "--out", "t.prog", "--sigma", "0"], "--sigma"),
        (["tune", str(SEEK), "--out", "t.txt"], "--out"),
        (["tune", str(SEEK), "--out", "t.prog", "--train-on", "mazes"], "--train-on"),
    ],
)
def test_bad_values_are_refused_before_any_work(tmp_path, capsys, monkeypatch, argv, option):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    assert f"argument {option}: " in one_line_error(capsys)
    assert files_under(tmp_path) == set()


@pytest.mark.parametrize(
    "extra, option",
    [
        (["--seed", "-1"], "--seed"),
        (["--epochs", "0"], "--epochs"),
        (["--beta", "nan"], "--beta"),
        (["--latent-dim", "0"], "--latent-dim"),
        (["--batch-size", "0"], "--batch-size"),
        (["--threads", "0"], "--threads"),
        (["--lr", "inf"], "--lr"),
    ],
)
def test_train_vae_refuses_bad_values_and_writes_nothing(data, tmp_path, capsys, extra, option):
    run = tmp_path / "run"
    assert main(["train-vae", "--data", str(data), "--out", str(run), *extra]) == 2
    assert f"argument {option}: " in one_line_error(capsys)
    assert not run.exists()


@pytest.mark.parametrize(
    "extra, option",
    [
        (["--seed", "-1"], "--seed"),
        (["--limit", "-3"], "--limit"),
        (["--threads", "0"], "--threads"),
    ],
)
def test_eval_vae_refuses_bad_values(data, capsys, extra, option):
    assert main(["eval-vae", "--data", str(data), *extra]) == 2
    assert f"argument {option}: " in one_line_error(capsys)


def test_an_empty_split_is_named_not_measured(tmp_path, capsys):
    """A dataset of 10 programs or fewer leaves val and test empty; training on it or judging a
    model on it would report zeros as results."""
    data = tmp_path / "small"
    args = ["dataset", "--n", "5", "--seed", "1", "--max-tokens", "20", "--min-tokens", "4"]
    assert main([*args, "--out", str(data), "--no-progress"]) == 0
    capsys.readouterr()
    run = tmp_path / "run"
    assert main(["train-vae", "--data", str(data), "--out", str(run), "--epochs", "1"]) == 2
    assert one_line_error(capsys).startswith(f"{data / 'val.txt'}: no programs")
    assert not run.exists()
    assert main(["eval-vae", "--data", str(data), "--split", "test"]) == 2
    assert one_line_error(capsys).startswith(f"{data / 'test.txt'}: no programs")


def test_eval_vae_json_is_json_when_a_metric_is_not_measured(data, capsys, monkeypatch):
    def strict(out):
        return json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in the JSON"))

    assert main(["eval-vae", "--data", str(data), "--prior-samples", "0", "--json"]) == 0
    assert None in strict(capsys.readouterr().out)["metrics"].values()

    import leaps_mj.vae.evaluate as vae_evaluate

    class Diverged:  # a checkpoint whose training diverged: inf, and NaN inside a nested dict
        def to_dict(self):
            return {"loss_token": math.inf, "param_mae_by_token": {"MOVE": math.nan}}

    monkeypatch.setattr(vae_evaluate, "evaluate", lambda *args, **kwargs: Diverged())
    assert main(["eval-vae", "--data", str(data), "--json"]) == 0
    metrics = strict(capsys.readouterr().out)["metrics"]
    assert metrics == {"loss_token": None, "param_mae_by_token": {"MOVE": None}}


def test_dataset_refuses_a_negative_seed_and_leaves_no_directory(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["dataset", "--n", "10", "--seed", "-1", "--out", str(out)]) == 2
    assert "argument --seed: must be in [0, " in one_line_error(capsys)
    assert not out.exists()


def test_dataset_token_bounds_that_cross_name_both_options(tmp_path, capsys):
    out = tmp_path / "d"
    assert main(["dataset", "--out", str(out), "--max-tokens", "1"]) == 2
    assert one_line_error(capsys) == (
        "leaps-mj dataset: --min-tokens 10 (the default) is above --max-tokens 1; the shortest "
        "program cannot be longer than the longest"
    )
    assert main(["dataset", "--out", str(out), "--max-tokens", "5", "--min-tokens", "6"]) == 2
    assert "--min-tokens 6 is above --max-tokens 5;" in one_line_error(capsys)
    assert not out.exists()


def test_train_vae_names_a_file_given_as_its_dataset(tmp_path, capsys):
    (tmp_path / "f.txt").write_text("MOVE 0.1\n")
    for data, says in (("f.txt", "is a file, not a"), ("none", "no such")):
        argv = ["train-vae", "--data", str(tmp_path / data), "--out", str(tmp_path / "r")]
        assert main(argv) == 2
        assert one_line_error(capsys) == (
            f"leaps-mj train-vae: --data {tmp_path / data}: {says} dataset directory (leaps-mj "
            "dataset --out DIR makes one)"
        )
    assert files_under(tmp_path) == {"f.txt"}


# --- run: poses, outputs --------------------------------------------------------------------


def test_run_goal_and_start_errors_name_the_option(capsys):
    assert main(["run", str(SEEK), "--goal", "0.5,0.5"]) == 2
    assert one_line_error(capsys) == (
        "leaps-mj run: --goal 0.5,0.5: goal (0.5, 0.5) is inside the obstacle"
    )
    assert main(["run", str(SEEK), "--goal", "-0.1,0.5"]) == 2  # a negative value is a value
    assert one_line_error(capsys).startswith("leaps-mj run: --goal -0.1,0.5: goal (-0.1, 0.5) is")
    assert main(["run", str(SEEK), "--start", "0.2,0.2,-1.5", "--goal", "1,1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"][0]["start"][2] == -1.5


def test_run_checks_the_video_format_before_simulating(tmp_path, capsys, monkeypatch):
    import leaps_mj.sim.rollout as rollout

    def never(*args, **kwargs):
        raise AssertionError("simulated before the video path was checked")

    monkeypatch.setattr(rollout, "rollout", never)
    video = tmp_path / "v.avi"
    assert main(["run", str(SEEK), "--video", str(video)]) == 2
    assert "must end in .mp4 or .gif or .png" in one_line_error(capsys)
    assert files_under(tmp_path) == set()


def test_run_refuses_unwritable_or_blocked_output_paths(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", str(SEEK), "--video", str(blocker / "v.mp4")]) == 2
    assert one_line_error(capsys) == (
        f"leaps-mj run: argument --video: {blocker}: exists and is not a directory"
    )
    folder = tmp_path / "a.rrd"
    folder.mkdir()
    assert main(["run", str(SEEK), "--rrd", str(folder)]) == 2
    assert "is a directory" in one_line_error(capsys)
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert main(["run", str(SEEK), "--rrd", str(locked / "a.rrd")]) == 2
        assert "cannot write there" in one_line_error(capsys)


def test_output_paths_the_system_cannot_take_are_refused_before_any_work(tmp_path, capsys):
    # A link to a missing folder, a name longer than the file system allows, a pseudo file
    # system: each used to pass the check and fail only when the result was written.
    (tmp_path / "gone").symlink_to(tmp_path / "missing" / "folder")
    long_name = "a" * 300
    cases = [
        (["run", str(SEEK), "--video", str(tmp_path / "gone" / "v.gif")], "links to a missing"),
        (["run", str(SEEK), "--rrd", str(tmp_path / f"{long_name}.rrd")], "File name too long"),
        (["search", "--goal", "all", "--out", str(tmp_path / long_name)], "File name too long"),
        (["search", "--goal", "all", "--out", str(tmp_path / "gone")], "links to a missing"),
    ]
    if Path("/proc/self").is_dir():  # Linux: root may write there by permission, yet cannot
        cases.append((["run", str(SEEK), "--rrd", "/proc/a.rrd"], "/proc: cannot write there"))
        # as root, by making a file there; as anyone else, by its permissions
        why = "making a file in /proc fails: " if os.access("/proc", os.W_OK) else "/proc is not a"
        cases.append(
            (["search", "--goal", "all", "--out", "/proc/x"], f"/proc/x: cannot write there ({why}")
        )
    for argv, why in cases:
        assert main(argv) == 2, argv
        assert why in one_line_error(capsys)
    assert files_under(tmp_path) == {"gone"}


def test_a_failure_on_episode_two_keeps_no_video_at_all(tmp_path, capsys, monkeypatch):
    import leaps_mj.viz.render as render

    calls = []
    real = render.write_still

    def fail_second(traj, path, *a, **k):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(28, "No space left on device", str(path))
        return real(traj, path, *a, **k)

    monkeypatch.setattr(render, "write_still", fail_second)
    still = tmp_path / "s.png"
    rrd = tmp_path / "r.rrd"
    argv = ["run", str(SEEK), "--episodes", "2", "--video", str(still), "--rrd", str(rrd)]
    assert main(argv) == 1
    assert "No space left on device" in one_line_error(capsys)
    assert files_under(tmp_path) == set()
    monkeypatch.setattr(render, "write_still", real)
    assert main(argv) == 0
    assert files_under(tmp_path) == {"s.png", "s_2.png", "r.rrd"}


# --- datasets ---------------------------------------------------------------------------------


def test_dataset_out_must_be_a_dataset_directory_or_new(tmp_path, capsys):
    blocker = tmp_path / "f"
    blocker.write_text("x")
    assert main(["dataset", "--n", "10", "--out", str(blocker), "--no-progress"]) == 2
    assert one_line_error(capsys) == f"{blocker}: exists and is not a directory"
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    assert main(["dataset", "--n", "10", "--out", str(other), "--no-progress"]) == 2
    assert "exists and is not a dataset directory" in one_line_error(capsys)
    assert (other / "thesis.tex").read_text() == "precious"


def test_a_dataset_overwrite_that_dies_keeps_the_old_dataset_whole(tmp_path, monkeypatch):
    import leaps_mj.dsl.dataset as dataset

    out = tmp_path / "d"
    base = ["dataset", "--min-tokens", "4", "--max-tokens", "20", "--out", str(out)]
    assert main([*base, "--n", "20", "--seed", "1", "--no-progress"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real = dataset.write_text

    def die_on_stats(path, text):
        if Path(path).name == "stats.json":
            raise KeyboardInterrupt  # as a kill would, between the splits and the metadata
        return real(path, text)

    monkeypatch.setattr(dataset, "write_text", die_on_stats)
    assert main([*base, "--n", "30", "--seed", "2", "--no-progress"]) == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # no temporary left


def test_a_ctrl_c_inside_a_commit_waits_until_it_is_whole(
    tmp_path, monkeypatch, capsys, python_takes_ctrl_c
):
    """A Ctrl-C between two renames (several files of one command, the dataset swap and the old
    one's removal) is held back until the commit is done: all new, or all old, never a mix."""
    import signal

    import leaps_mj.atomic as atomic

    real = os.replace

    def renamed_then_interrupted(src, dst):
        real(src, dst)
        os.kill(os.getpid(), signal.SIGINT)  # right after the first rename

    outs = [tmp_path / "a.txt", tmp_path / "b.txt"]
    monkeypatch.setattr(os, "replace", renamed_then_interrupted)
    with pytest.raises(KeyboardInterrupt), atomic.staged(outs) as tmps:
        for t in tmps:
            t.write_text("new")
    assert [p.read_text() for p in outs] == ["new", "new"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]

    out = tmp_path / "d"
    base = ["dataset", "--min-tokens", "4", "--max-tokens", "20", "--out", str(out)]
    monkeypatch.setattr(os, "replace", real)
    assert main([*base, "--n", "20", "--seed", "1", "--no-progress"]) == 0

    def folder_renamed_then_interrupted(src, dst):
        folder = Path(src).is_dir()
        real(src, dst)
        if folder:  # the old dataset moved aside, the new one not yet in its place
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(os, "replace", folder_renamed_then_interrupted)
    assert main([*base, "--n", "30", "--seed", "2", "--no-progress"]) == 130
    assert json.loads((out / "stats.json").read_text())["all"]["programs"] == 30
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt", "d"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_a_bad_split_line_is_one_line_with_file_line_column(data, tmp_path, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("train.txt", "val.txt", "test.txt", "config.json", "stats.json"):
        (bad / name).write_bytes((data / name).read_bytes())
    lines = (bad / "test.txt").read_text().splitlines()
    lines[1] = "MOVE 0.2; TURN 7"
    (bad / "test.txt").write_text("\n".join(lines) + "\n")
    assert main(["eval-vae", "--data", str(bad), "--prior-samples", "1"]) == 2
    assert one_line_error(capsys) == (
        f"{bad / 'test.txt'}:2:16: TURN parameter 7 is outside its bounds [-1, 1]"
    )


# --- checkpoints ------------------------------------------------------------------------------


def _bad_checkpoints(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = shipped_weights_path().read_bytes()
    cases = {}

    def make(name, content):
        p = tmp_path / name
        p.write_bytes(content)
        return p

    cases["truncated"] = (make("trunc.pt", good[: len(good) // 2]), "truncated")
    cases["random"] = (make("rand.pt", os.urandom(5000)), "not a leaps_mj checkpoint")
    cases["json"] = (make("j.pt", b'{"model_state": 1}'), "not a leaps_mj checkpoint")
    folder = tmp_path / "dir.pt"
    folder.mkdir()
    cases["directory"] = (folder, "is a directory")
    cases["missing"] = (tmp_path / "nope.pt", "no such file")
    other_zip = tmp_path / "other.pt"
    with zipfile.ZipFile(other_zip, "w") as z:
        z.writestr("hello.txt", "hi")
    cases["other zip"] = (other_zip, "not a leaps_mj checkpoint (a zip archive, but not one torch")
    from leaps_mj.search.neural import shipped_neural_path

    cases["a policy"] = (
        shipped_neural_path(),  # torch's words were "file in archive is not in a subdirectory"
        "a stable-baselines3 policy, not a leaps_mj checkpoint (a VAE's .pt); policies go to",
    )
    flipped = bytearray(good)
    flipped[2000] ^= 0xFF  # inside data.pkl, the first member
    cases["crc"] = (make("crc.pt", bytes(flipped)), "fails its CRC check")
    import torch

    data = torch.load(shipped_weights_path(), weights_only=True)
    del data["model_state"]
    torch.save(data, tmp_path / "nokey.pt")
    cases["missing key"] = (tmp_path / "nokey.pt", "missing key 'model_state'")
    data = torch.load(shipped_weights_path(), weights_only=True)
    data["model_state"].pop("token_head.bias")
    torch.save(data, tmp_path / "noweight.pt")
    cases["missing weight"] = (tmp_path / "noweight.pt", "model_state is missing key")
    data = torch.load(shipped_weights_path(), weights_only=True)
    data["model_config"]["hidden_dim"] = 64
    torch.save(data, tmp_path / "shape.pt")
    cases["wrong shape"] = (tmp_path / "shape.pt", "has shape")
    return cases


def test_bad_checkpoints_are_named_by_every_command_that_loads_one(data, tmp_path, capsys):
    for what, (path, message) in _bad_checkpoints(tmp_path).items():
        for argv in (
            ["eval-vae", str(path), "--data", str(data), "--prior-samples", "1"],
            ["search", "--vae", str(path), "--goal", "1,1", "--out", str(tmp_path / "o")],
            ["train-ppo", "--vae", str(path), "--out", str(tmp_path / "o")],
        ):
            assert main(argv) == 2, (what, argv)
            line = one_line_error(capsys)
            assert str(path) in line and message in line, (what, line)
    assert not (tmp_path / "o").exists()


def test_a_run_interrupted_before_its_first_checkpoint_leaves_no_folder(
    data, tmp_path, capsys, monkeypatch
):
    """Nothing in it could be resumed, and a rerun's TensorBoard logs landed beside the dead
    run's; once a checkpoint is there, the folder is the run's and stays."""
    import leaps_mj.search.ppo as ppo
    import leaps_mj.vae.train as vae_train

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    run = tmp_path / "run"
    tiny = ["--hidden-dim", "16", "--latent-dim", "4", "--max-tokens", "24", "--batch-size", "16"]
    train = ["train-vae", "--data", str(data), "--out", str(run), *tiny, "--no-progress"]
    real = vae_train.evaluate
    monkeypatch.setattr(vae_train, "evaluate", interrupted)  # at the end of the first epoch
    assert main([*train, "--epochs", "2", "--threads", "1"]) == 130
    assert not run.exists()
    monkeypatch.setattr(vae_train, "evaluate", real)
    assert main([*train, "--epochs", "1", "--threads", "1"]) == 0
    monkeypatch.setattr(vae_train, "evaluate", interrupted)
    assert main([*train, "--epochs", "2", "--threads", "1", "--resume"]) == 130
    assert (run / "checkpoint.pt").is_file()  # resumable: kept

    ppo_run = tmp_path / "ppo"
    monkeypatch.setattr(ppo, "_callback", interrupted)  # the folder made, no rollout yet
    assert main(["train-ppo", "--out", str(ppo_run), "--timesteps", "64", "--no-progress"]) == 130
    assert not ppo_run.exists()
    ppo_run.mkdir()  # a folder that was there before is not this command's to remove
    assert main(["train-ppo", "--out", str(ppo_run), "--timesteps", "64", "--no-progress"]) == 130
    assert ppo_run.is_dir()
    capsys.readouterr()


def test_resume_from_a_damaged_checkpoint_names_it(data, tmp_path, capsys):
    run = tmp_path / "run"
    tiny = ["--hidden-dim", "16", "--latent-dim", "4", "--max-tokens", "24", "--batch-size", "16"]
    train = ["train-vae", "--data", str(data), "--out", str(run), *tiny, "--no-progress"]
    assert main([*train, "--epochs", "1", "--threads", "1"]) == 0
    ckpt = run / "checkpoint.pt"
    good = ckpt.read_bytes()
    ckpt.write_bytes(good[:100])
    assert main([*train, "--epochs", "2", "--resume"]) == 2
    assert f"{ckpt}: not a leaps_mj checkpoint (truncated" in one_line_error(capsys)
    import torch

    ckpt.write_bytes(good)
    data_ = torch.load(ckpt, weights_only=True)
    del data_["optimizer_state"]
    torch.save(data_, ckpt)
    assert main([*train, "--epochs", "2", "--resume"]) == 2
    assert "missing key 'optimizer_state'" in one_line_error(capsys)


def test_resumed_metrics_have_each_epoch_once(data, tmp_path):
    """A kill between the metrics line and the checkpoint used to leave an epoch twice."""
    run = tmp_path / "run"
    tiny = ["--hidden-dim", "16", "--latent-dim", "4", "--max-tokens", "24", "--batch-size", "16"]
    train = ["train-vae", "--data", str(data), "--out", str(run), *tiny, "--no-progress"]
    assert main([*train, "--epochs", "1", "--threads", "1"]) == 0
    metrics = run / "metrics.jsonl"
    lines = metrics.read_text().splitlines()
    metrics.write_text("\n".join([*lines, lines[0].replace('"epoch": 1', '"epoch": 2')]) + "\n")
    assert main([*train, "--epochs", "2", "--resume", "--threads", "1"]) == 0
    epochs = [json.loads(x)["epoch"] for x in metrics.read_text().splitlines()]
    assert epochs == [1, 2]


def test_bad_meta_controller_and_policy_files(tmp_path, capsys):
    from leaps_mj.search.neural import shipped_neural_path
    from leaps_mj.search.ppo import shipped_meta_controller_path

    junk = tmp_path / "junk.zip"
    junk.write_bytes(os.urandom(3000))
    (tmp_path / "junk.json").write_text("{not json")
    search = ["search", "--goal", "1,1", "--out", str(tmp_path / "o"), "--ppo"]
    assert main([*search, str(junk)]) == 2  # the policy is read first: a VAE has a card too
    assert f"{junk}: not a meta-controller (truncated, or not a zip" in one_line_error(capsys)
    mc = tmp_path / "mc.zip"
    mc.write_bytes(shipped_meta_controller_path().read_bytes())
    (tmp_path / "mc.json").write_text("{not json")
    assert main([*search, str(mc)]) == 2
    assert "not a meta-controller card" in one_line_error(capsys)
    (tmp_path / "mc.json").write_text(json.dumps({"config": {}}))
    assert main([*search, str(mc)]) == 2
    assert "missing key 'vae'" in one_line_error(capsys)
    assert main([*search, str(shipped_weights_path())]) == 2
    assert one_line_error(capsys) == (
        f"leaps-mj search: --ppo: {shipped_weights_path()}: a leaps_mj checkpoint (a VAE: search "
        "--vae), not a meta-controller"
    )
    argv = ["baseline", "ppo-neural", "--goal", "1,1", "--out", str(tmp_path / "o")]
    assert main([*argv, "--policy", str(junk)]) == 2
    assert "not a stable-baselines3 PPO policy" in one_line_error(capsys)

    # cut in half, it ends in the index of the torch zip inside it: not "no 'data' in it"
    half = tmp_path / "half.zip"
    whole = shipped_neural_path().read_bytes()
    half.write_bytes(whole[: len(whole) // 2])
    assert main([*argv, "--policy", str(half)]) == 2
    assert one_line_error(capsys) == (
        f"{half}: not a stable-baselines3 PPO policy (a truncated or damaged zip archive)"
    )
    assert main([*argv, "--policy", str(shipped_weights_path())]) == 2
    assert one_line_error(capsys) == (
        f"{shipped_weights_path()}: a leaps_mj checkpoint (a VAE: search --vae), not a "
        "stable-baselines3 PPO policy"
    )

    # A real PPO, for the wrong environment: the latent-space meta-controller.
    assert main([*argv, "--policy", str(shipped_meta_controller_path())]) == 2
    assert "its action_space has shape (64,)" in one_line_error(capsys)
    assert not (tmp_path / "o").exists()


def test_a_program_longer_than_the_model_reads_is_named(data, tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train-vae", "--data", str(data), "--out", str(run), "--max-tokens", "5"]
    assert main([*argv, "--no-progress"]) == 2
    line = one_line_error(capsys)
    assert (
        line.startswith(f"{data / 'train.txt'}:") and "more than the model's max_tokens 5" in line
    )
    assert not run.exists()


def test_a_rezipped_policy_with_bad_weights_is_named(tmp_path, capsys):
    """A whole zip (CRCs fine) whose policy.pth torch refuses: the loader's own failure."""
    from leaps_mj.search.ppo import shipped_meta_controller_path

    good = shipped_meta_controller_path()
    bad = tmp_path / "m.zip"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, b"garbage" if name == "policy.pth" else src.read(name))
    (tmp_path / "m.json").write_bytes(good.with_suffix(".json").read_bytes())
    assert main(["search", "--goal", "1,1", "--out", str(tmp_path / "o"), "--ppo", str(bad)]) == 2
    assert one_line_error(capsys) == (
        f"leaps-mj search: --ppo: {bad}: not a meta-controller (its policy.pth is not torch "
        "weights: damaged, or not written by torch.save)"
    )
    argv = ["baseline", "ppo-neural", "--goal", "1,1", "--out", str(tmp_path / "o")]
    assert main([*argv, "--policy", str(bad)]) == 2
    assert "not a stable-baselines3 PPO policy (its policy.pth is not" in one_line_error(capsys)
    # torch weights holding more than tensors: torch's refusal came with its advice to load
    # the file with weights_only=False ("arbitrary code execution")
    import io

    import torch

    weights = io.BytesIO()
    torch.save({"w": torch.zeros(1), "odd": zipfile.ZipInfo("x")}, weights)
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            dst.writestr(name, weights.getvalue() if name == "policy.pth" else src.read(name))
    assert main([*argv, "--policy", str(bad)]) == 2
    assert one_line_error(capsys) == (
        f"{bad}: not a stable-baselines3 PPO policy (its weights hold more than tensors, or are "
        "damaged)"
    )


def test_a_folder_in_the_way_of_a_later_episodes_video(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "v_2.png").mkdir()
    assert main(["run", str(SEEK), "--episodes", "2", "--video", "v.png"]) == 2
    assert (
        one_line_error(capsys) == "leaps-mj run: v_2.png: is a directory; cannot write a file there"
    )
    assert files_under(tmp_path) == {"v_2.png"}


def test_a_dataset_directory_follows_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "d"
        argv = ["dataset", "--n", "10", "--min-tokens", "4", "--max-tokens", "20"]
        assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    finally:
        os.umask(old)
    assert out.stat().st_mode & 0o777 == 0o755


# --- the scripts keep it too ----------------------------------------------------------------


@pytest.mark.parametrize(
    "script, args, says",
    [
        ("compare.py", ["--out", "o", "--budget", "0"], "argument --budget: must be >= 1, got 0"),
        ("compare.py", ["--out", "o", "--seed", "x"], "argument --seed: expected an integer"),
        ("case_gallery.py", ["--per-case", "-1"], "argument --per-case: must be >= 1, got -1"),
        ("case_gallery.py", ["--out", "cases.jpg"], "argument --out: 'cases.jpg' must end in .png"),
    ],
)
def test_scripts_refuse_bad_options_in_one_line(tmp_path, capsys, monkeypatch, script, args, says):
    import runpy

    path = Path(__file__).resolve().parents[2] / "scripts" / script
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(path), *args])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(path), run_name="__main__")
    assert done.value.code == 2
    assert one_line_error(capsys).startswith(f"{script}: {says}")
    assert files_under(tmp_path) == set()


@pytest.mark.parametrize("delay", [0.1, 0.25, 0.5])
def test_ctrl_c_while_the_command_still_imports_is_one_line_and_130(delay):
    """Python's own traceback used to answer a Ctrl-C in the first ~0.3 s, while leaps_mj.cli
    imported; later ones were one line. (Before leaps_mj's first line runs, Python itself is
    starting: a few hundredths of a second no package can reach.)"""
    import signal
    import time

    command = str(Path(sys.executable).parent / "leaps-mj")
    child = subprocess.Popen(
        [command, "eval", str(SEEK), "--per-corner", "400"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as a terminal has it
    )
    time.sleep(delay)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err
    assert err.strip() in ("leaps-mj: interrupted", "leaps-mj eval: interrupted"), err
