"""`leaps-mj search` and `train-ppo` end to end on the shipped VAE, with tiny budgets."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from leaps_mj.cli import main

TINY = [
    "--iterations",
    "2",
    "--population",
    "8",
    "--tune-first",
    "48",
    "--train-per-corner",
    "4",
    "--heldout-per-corner",
    "20",
    "--refine",
    "0",  # a test below runs the refinement at a tiny size of its own
    "--no-progress",
]


def _search(out, *extra, seed="0", goal="1,1"):
    args = ["search", "--goal", goal, "--seed", seed, "--out", str(out), *TINY, *extra]
    assert main(args) == 0
    return json.loads((out / "result.json").read_text())


def test_search_writes_its_outputs_and_the_heldout_figure_is_evals(tmp_path, capsys):
    doc = _search(tmp_path / "s", "--no-ppo")
    out = tmp_path / "s"
    for name in ("best.prog", "cem.png", "best.mp4", "best.rrd"):
        assert (out / name).stat().st_size > 0
    assert doc["schema_version"] == 2 and doc["mode"] == "cyclic" and doc["init"] == "prior"
    assert doc["goals"] == [[1.0, 1.0]] and len(doc["training_starts"]) == 4
    assert len(doc["iterations"]) == 2 and doc["evaluations"] > 0
    assert doc["best"]["length"]["tokens"] > 0
    assert doc["logged_episode"]["start"] == doc["training_starts"][0]["start"]
    heldout = doc["heldout"]
    assert heldout["config"]["seed"] != doc["seed"]
    # the printed command reproduces the held-out figure exactly
    command = doc["eval_command"].split()
    assert command[:2] == ["leaps-mj", "eval"] and command[2] == str(out / "best.prog")
    capsys.readouterr()
    assert main([*command[1:], "--json"]) == 0
    fresh = json.loads(capsys.readouterr().out)
    assert fresh["overall"] == heldout["overall"]
    assert fresh["corners"] == heldout["corners"]


def test_same_seed_same_program_serial_and_parallel(tmp_path):
    a = _search(tmp_path / "a", "--no-ppo", "--workers", "1", "--no-video", seed="3")
    b = _search(tmp_path / "b", "--no-ppo", "--workers", "2", "--no-video", seed="3")
    assert a["best"]["text"] == b["best"]["text"]
    assert a["iterations"] == b["iterations"]
    c = _search(tmp_path / "c", "--no-ppo", "--workers", "1", "--no-video", seed="4")
    assert c["training_starts"] != a["training_starts"]
    # the header of best.prog is a command that finds the same program again
    header = (tmp_path / "a" / "best.prog").read_text().splitlines()[0]
    assert header.startswith("# found by: leaps-mj search ") and "--no-ppo" in header
    command = header.removeprefix("# found by: leaps-mj ").rsplit(" (", 1)[0].split()
    out = tmp_path / "d"
    assert main([*command, "--out", str(out), "--no-video", "--no-progress"]) == 0
    assert json.loads((out / "result.json").read_text())["best"]["text"] == a["best"]["text"]


def test_search_from_a_trained_meta_controller(tmp_path, capsys):
    run = tmp_path / "ppo"
    assert (
        main(
            [
                "train-ppo",
                "--out",
                str(run),
                "--timesteps",
                "16",
                "--figure-episodes",
                "4",
                "--no-progress",
            ]
        )
        == 0
    )
    assert (run / "training_curve.png").is_file() and (run / "final_poses.png").is_file()
    doc = _search(tmp_path / "s", "--ppo", str(run), "--no-video", goal="all")
    assert doc["init"] == "meta-controller" and doc["sources"]["meta_controller"] == str(run)
    assert len(doc["goals"]) == 4 and len(doc["training_starts"]) == 16
    assert len(doc["heldout"]["corners"]) == 4


@pytest.mark.parametrize(
    "args, message",
    [
        (["--goal", "0.5,0.5"], "not a goal corner"),
        (["--goal", "north"], "--goal takes X,Y or all"),
        (["--goal", "1,1", "--population", "1"], "population"),
        (["--goal", "1,1", "--ppo", "nowhere.zip"], "nowhere.zip"),
        (["--goal", "1,1", "--seed", "-1"], "argument --seed: must be in [0, "),
        (["--goal", "1,1", "--budget", "0"], "budget"),
        (["--goal", "1,1", "--sigma", "nan"], "sigma"),
        (["--goal", "1,1", "--refine", "-1"], "argument --refine: must be in [0, 100]"),
        (["--goal", "1,1", "--refine", "two"], "argument --refine"),
    ],
)
def test_search_refuses_bad_input_with_one_line(tmp_path, capsys, args, message):
    """Exit 2, one line naming what was wrong, nothing written."""
    assert main(["search", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("name", ["random", "hill-climb", "cem-prior"])
def test_each_baseline_runs_on_a_tiny_budget_and_is_judged_alike(tmp_path, capsys, name):
    out = tmp_path / name
    args = [
        "baseline",
        name,
        "--goal",
        "0,1",
        "--out",
        str(out),
        "--budget",
        "300",
        "--train-per-corner",
        "4",
        "--heldout-per-corner",
        "10",
        "--no-video",
        "--no-progress",
    ]
    if name == "cem-prior":
        args += ["--iterations", "2", "--population", "8"]
    assert main(args) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["method"] == ("cem" if name == "cem-prior" else name)
    assert doc["sources"]["meta_controller"] is None
    # the budget holds up to one batch past it
    assert 0 < doc["evaluations"] <= 300 + 256 * 4
    capsys.readouterr()
    assert main([*doc["eval_command"].split()[1:], "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["overall"] == doc["heldout"]["overall"]


def test_neural_baseline_trains_saves_and_is_judged_on_the_same_starts(tmp_path, monkeypatch):
    import tempfile

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where SB3's default logger writes
    out = tmp_path / "nn"
    args = [
        "baseline",
        "ppo-neural",
        "--goal",
        "all",
        "--out",
        str(out),
        "--env-steps",
        "512",
        "--heldout-per-corner",
        "5",
        "--no-progress",
    ]
    assert main(args) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["env_steps"] == 512 and (out / "policy.zip").is_file()
    assert not list(scratch.glob("SB3-*"))  # no empty log folder left in the temp folder
    assert doc["heldout"]["overall"]["episodes"] == 20
    again = tmp_path / "again"
    assert (
        main(
            [
                "baseline",
                "ppo-neural",
                "--goal",
                "all",
                "--out",
                str(again),
                "--policy",
                str(out / "policy.zip"),
                "--heldout-per-corner",
                "5",
            ]
        )
        == 0
    )
    doc2 = json.loads((again / "result.json").read_text())
    assert doc2["heldout"]["overall"] == doc["heldout"]["overall"]


def test_ctrl_c_during_a_search_exits_130_with_one_line(tmp_path, capsys, monkeypatch):
    import leaps_mj.search.search as search_mod

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(search_mod, "run_search", interrupted)
    args = ["search", "--goal", "1,1", "--no-ppo", "--out", str(tmp_path / "s"), "--no-progress"]
    assert main(args) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["leaps-mj search: interrupted"]
    assert not (tmp_path / "s" / "result.json").exists()


def test_no_while_decodes_control_laws_only(tmp_path):
    import numpy as np

    from leaps_mj.dsl.ast import While, walk
    from leaps_mj.dsl.tokens import Tok
    from leaps_mj.vae import load_vae

    vae = load_vae()
    z = np.random.default_rng(0).standard_normal((200, vae.config.latent_dim)).astype(np.float32)
    plain = vae.decode(z)
    laws = vae.decode(z, forbid=(Tok.WHILE,))
    assert any(isinstance(s, While) for p in plain for s in walk(p.body))
    assert not any(isinstance(s, While) for p in laws for s in walk(p.body))
    with pytest.raises(ValueError, match="can be forbidden"):
        vae.decode(z[:1], forbid=(Tok.MOVE,))
    doc = _search(tmp_path / "s", "--no-ppo", "--no-while", "--no-video")
    assert doc["config"]["cem"]["no_while"] is True
    assert "WHILE" not in doc["best"]["text"]


def test_search_refuses_an_output_it_cannot_write_before_any_work(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["search", "--goal", "1,1", "--out", str(blocker / "sub")]) == 2
    assert "cannot write there" in capsys.readouterr().err
    # a folder holding a file the search would write: refused, the file kept as it was
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "best.prog").write_text("MOVE 0.2\n")
    assert main(["search", "--goal", "1,1", "--out", str(mine)]) == 2
    assert "holds best.prog, which the command writes" in capsys.readouterr().err
    assert (mine / "best.prog").read_text() == "MOVE 0.2\n"
    # a file of a name the search does not write with these options is no obstacle
    other = tmp_path / "other"
    other.mkdir()
    (other / "best.mp4").write_text("mine")
    _search(other, "--no-ppo", "--no-video")
    assert (other / "best.mp4").read_text() == "mine"


def _tiny_refinement(monkeypatch):
    """The CLI sets rounds, chains, programs and tuning; the grid and the race are test_refine's."""
    from dataclasses import replace

    import leaps_mj.search.search as search_mod
    from tests.search.test_refine import TINY

    real = search_mod.run_search

    def tiny(vae, cfg, *args, **kwargs):
        r = cfg.refine
        tuning = replace(TINY.choice_tuning, evals=r.choice_tuning.evals)
        small = replace(
            TINY, rounds=r.rounds, chains=r.chains, programs=r.programs, choice_tuning=tuning
        )
        return real(vae, replace(cfg, refine=small), *args, **kwargs)

    monkeypatch.setattr(search_mod, "run_search", tiny)


def test_search_refine_prints_and_records_the_stage(tmp_path, capsys, monkeypatch):
    from tests.search.test_refine import TINY

    _tiny_refinement(monkeypatch)
    doc = _search(  # two workers: the two programs are refined side by side
        tmp_path / "s",
        "--no-ppo",
        "--no-video",
        "--refine",
        "1",
        "--chains",
        "3",
        "--programs",
        "2",
        "--tune",
        "64",
        "--workers",
        "2",
    )
    out, err = capsys.readouterr()
    assert "refinement: 1 rounds on " in out and f"on {TINY.per_corner} training starts" in out
    assert "refined 2 programs" in out
    assert "# refine start 1, round 1 (chain 1):" in err
    assert "# refine start 2, round 1 (chain 1):" in err
    header = (tmp_path / "s" / "best.prog").read_text().splitlines()[0]
    assert "--refine 1 --chains 3 --programs 2 --tune 64 " in header
    assert doc["config"]["refine"]["choice_tuning"]["evals"] == 64
    assert "(the fittest there tuned there)" in out
    assert doc["config"]["refine"]["rounds"] == 1 and doc["config"]["refine"]["chains"] == 3
    assert [x["origin"] for x in doc["refined_programs"]] == [0, 1]
    # one round: each chain's record is the shared first round
    assert {x["round"] for x in doc["refine"]["rounds"]} == {0}
    assert 1 <= len(doc["refine"]["rounds"]) <= 3
    assert main([*doc["eval_command"].split()[1:], "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["overall"] == doc["heldout"]["overall"]


EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
FROM = ["--goal", "1,1", "--train-per-corner", "4", "--heldout-per-corner", "8", "--no-video"]


def test_search_from_a_program_refines_it_without_cem_or_the_vae(tmp_path, capsys, monkeypatch):
    """--from puts a program where CEM's best would be: no VAE is loaded, nothing is decoded,
    and the refinement and the choice's tuning start from it; the header finds it again."""
    import leaps_mj.vae.checkpoint as checkpoint

    def no_vae(*args, **kwargs):
        raise AssertionError("search --from loaded a VAE")

    monkeypatch.setattr(checkpoint, "load_vae", no_vae)
    _tiny_refinement(monkeypatch)
    start = str(EXAMPLES / "two_rules.prog")
    out = tmp_path / "s"
    args = ["search", "--from", start, *FROM, "--refine", "1", "--tune", "64"]
    assert main([*args, "--out", str(out)]) == 0  # progress on: a line a round, no bar
    doc = json.loads((out / "result.json").read_text())
    printed, err = capsys.readouterr()
    assert "# refine start 1, round 1 (chain 1): " in err and "\r" not in err
    assert doc["method"] == "program" and doc["init"] == "the given program"
    assert doc["sources"] == {"vae": None, "meta_controller": None, "program": start}
    assert doc["iterations"] == [] and doc["config"]["refine"]["programs"] == 1
    assert doc["episode_budget"] is None and not (out / "cem.png").exists()
    assert "refined 1 program (the given program)" in printed
    from leaps_mj.dsl.parser import parse
    from leaps_mj.dsl.printer import to_line, to_text

    given = to_text(parse(Path(start).read_text()))
    assert doc["cem_best"]["text"] == given and doc["config"]["from_program"] == given
    refine = doc["refine"]
    assert refine["start"]["line"] == to_line(parse(given))  # the rounds began from it
    assert doc["refined_programs"][0]["tuned"] is not None  # and the choice's tuning ran
    assert refine["best"]["fitness"]["fitness"] >= refine["start"]["fitness"]["fitness"]
    assert doc["best"]["text"] != given  # changed: the start's own held-out figure stays beside
    assert doc["heldout_cem_best"] != doc["heldout"]
    header = (out / "best.prog").read_text().splitlines()[0]
    assert header.startswith(f"# found by: leaps-mj search --from {shlex.quote(start)} ")
    assert "--programs 1 --tune 64 " in header
    command = shlex.split(header.removeprefix("# found by: leaps-mj ").rsplit(" (", 1)[0])
    again = tmp_path / "again"
    rest = ["--heldout-per-corner", "8", "--no-video", "--no-progress"]
    assert main([*command, "--out", str(again), *rest]) == 0
    assert json.loads((again / "result.json").read_text())["best"]["text"] == doc["best"]["text"]


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--iterations", "2"], "--iterations goes with CEM; --from starts from a program"),
        (["--no-ppo"], "--no-ppo goes with CEM"),
        (["--vae", "v.pt"], "--vae goes with CEM"),
        (["--ppo", "p.zip"], "--ppo goes with CEM"),
        (["--budget", "10"], "--budget goes with CEM"),
        (["--population", "8"], "--population goes with CEM"),
        (["--sigma", "0.5"], "--sigma goes with CEM"),
        (["--restarts", "0"], "--restarts goes with CEM"),
        (["--no-while"], "--no-while goes with CEM"),
        (["--programs", "2"], "--programs 2: --from refines the one program it names"),
    ],
)
def test_search_from_refuses_cems_options_with_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / "x"
    args = ["search", "--from", str(EXAMPLES / "two_rules.prog"), *FROM, "--out", str(out), *extra]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not out.exists()


def test_search_from_a_bad_program_names_its_file_line_and_column(tmp_path, capsys):
    bad = tmp_path / "bad.prog"
    bad.write_text("IF FACING_GOAL 0.5 {\n  TURN 0.3\n  MOVE 9\n}\n")
    out = tmp_path / "x"
    assert main(["search", "--from", str(bad), *FROM, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{bad}:3:")
    assert not out.exists()


def test_kinematic_physics_finds_mujocos_program_and_is_checked_on_mujoco(tmp_path, capsys):
    """Candidates scored by the closed-form physics (the default) lead the search where MuJoCo's
    scores lead it; the best program's fitness is scored again on MuJoCo and printed."""
    kin = _search(tmp_path / "k", "--no-ppo", "--no-video", seed="2")
    out, _ = capsys.readouterr()
    assert "(kinematic physics; MuJoCo's: fitness " in out
    muj = _search(tmp_path / "m", "--no-ppo", "--no-video", "--physics", "mujoco", seed="2")
    assert kin["config"]["fitness"]["physics"] == "kinematic"
    assert muj["config"]["fitness"]["physics"] == "mujoco"
    assert kin["best"]["text"] == muj["best"]["text"]
    assert kin["evaluations"] == muj["evaluations"]
    check = kin["best_mujoco_fitness"]
    assert check["success_rate"] == kin["best"]["fitness"]["success_rate"]
    assert check["fitness"] == pytest.approx(kin["best"]["fitness"]["fitness"], abs=1e-5)
    assert muj["best_mujoco_fitness"] is None
    assert "--physics mujoco" in (tmp_path / "m" / "best.prog").read_text().splitlines()[0]


def test_the_parsers_refinement_defaults_are_the_configs():
    from leaps_mj.cli.search import REFINE_CHAINS, REFINE_PROGRAMS, REFINE_ROUNDS, REFINE_TUNE
    from leaps_mj.search.refine import RefineConfig

    r = RefineConfig()
    assert (r.rounds, r.chains, r.programs, r.choice_tuning.evals) == (
        REFINE_ROUNDS,
        REFINE_CHAINS,
        REFINE_PROGRAMS,
        REFINE_TUNE,
    )


def test_tune_0_turns_the_tuning_off_and_chooses_by_the_search_fitness(tmp_path, monkeypatch):
    import leaps_mj.search.search as search_mod
    from leaps_mj.search.fitness import FitnessConfig
    from leaps_mj.search.refine import RefineConfig

    seen = []

    def stop(vae, cfg, *args, **kwargs):
        seen.append(cfg.refine)
        raise KeyboardInterrupt

    monkeypatch.setattr(search_mod, "run_search", stop)
    for extra in ([], ["--tune", "0"], ["--tune", "5000"]):
        out = tmp_path / f"o{len(seen)}"
        assert main(["search", "--goal", "1,1", "--out", str(out), "--no-progress", *extra]) == 130
    default, off, small = seen
    assert default == RefineConfig()
    assert off.choice_tuning.evals == 0
    assert off.choose_success_bonus == FitnessConfig().success_bonus
    assert small.choice_tuning.evals == 5000
    assert small.choose_success_bonus == default.choose_success_bonus


def test_a_start_program_goes_with_method_program_and_only_with_it():
    from leaps_mj.search.cem import CEMConfig
    from leaps_mj.search.refine import RefineConfig
    from leaps_mj.search.search import SearchConfig

    one = RefineConfig(programs=1)
    prog = "MOVE 0.1"
    SearchConfig(goals=((1.0, 1.0),), method="program", from_program=prog, refine=one)
    for bad in (
        {"method": "program", "refine": one},  # no program
        {"method": "cem", "from_program": prog},  # a program CEM would ignore
        {"method": "program", "from_program": prog},  # six programs refined from one
        {"method": "program", "from_program": prog, "refine": one, "cem": CEMConfig(no_while=True)},
    ):
        with pytest.raises(ValueError):
            SearchConfig(goals=((1.0, 1.0),), **bad)


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["search", "--goal", "1,1", "--starts", "2"],
            "leaps-mj search: --starts is now --programs",
        ),
        (["search", "--goal", "1,1", "--starts=2"], "leaps-mj search: --starts is now --programs"),
        (
            ["search", "--goal", "1,1", "--polish-evals", "10"],
            "leaps-mj search: --polish-evals is now --tune-first",
        ),
        (
            ["baseline", "random", "--goal", "1,1", "--polish-evals", "0"],
            "leaps-mj baseline: --polish-evals is now --tune-first",
        ),
    ],
)
def test_an_option_under_its_old_name_is_refused_naming_the_new_one(
    tmp_path, capsys, argv, message
):
    out = tmp_path / "x"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [message]
    assert not out.exists()
