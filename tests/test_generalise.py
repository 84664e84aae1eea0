"""Commands on arena variants (`--arena`), the `generalise` suite and `search --train-on`."""

from __future__ import annotations

import json

import imageio.v3 as iio
import numpy as np
import pytest

from leaps_mj.cli import main
from leaps_mj.dsl.parser import parse
from leaps_mj.experiments.generalise import run_case
from leaps_mj.search.evaluate import summarize
from leaps_mj.sim.cases import episodes

SEEK = "WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.5 { MOVE 0.1 } ELSE { TURN 0.5 } }\n"
EXTRA = {
    "name": "extra block",
    "obstacles": [
        {"center": [0.5, 0.5], "size": [0.2, 0.2]},
        {"center": [0.2, 0.75], "size": [0.16, 0.16]},
    ],
}


@pytest.fixture
def files(tmp_path):
    (tmp_path / "seek.prog").write_text(SEEK)
    (tmp_path / "extra.json").write_text(json.dumps(EXTRA))
    return tmp_path / "seek.prog", tmp_path / "extra.json"


def test_eval_and_run_take_an_arena_and_record_it(files, tmp_path, capsys):
    prog, arena = files
    assert main(["eval", str(prog), "--arena", str(arena), "--per-corner", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["config"]["arena"]["obstacles"][1] == {"center": [0.2, 0.75], "size": [0.16, 0.16]}
    assert doc["overall"]["episodes"] == 12
    args = ["run", str(prog), "--arena", str(arena), "--start", "0.2,0.5,1.57", "--json"]
    assert main([*args, "--goal", "0,1"]) == 0
    run = json.loads(capsys.readouterr().out)
    assert run["episodes"][0]["arena"]["name"] == "extra block"


def _obstacle_pixels(png, x0, y0, x1, y1, size):
    """Share of reddish (obstacle-coloured) pixels in the arena rectangle [x0, x1] x [y0, y1]:
    the top camera shows [-0.05, 1.05]^2 in a square frame."""
    img = iio.imread(png).astype(int)

    def px(v):
        return int((v + 0.05) / 1.1 * size)

    patch = img[size - px(y1) : size - px(y0), px(x0) : px(x1)]
    red = (patch[..., 0] > 120) & (patch[..., 0] > patch[..., 1] + 50)
    return red.mean()


def test_a_variant_renders_and_logs_its_own_obstacles(files, tmp_path):
    prog, arena = files
    still, rrd = tmp_path / "still.png", tmp_path / "run.rrd"
    base = ["run", str(prog), "--start", "0.8,0.2,0", "--goal", "1,1"]
    assert main([*base, "--arena", str(arena), "--video", str(still), "--rrd", str(rrd)]) == 0
    assert main([*base, "--video", str(tmp_path / "base.png")]) == 0
    size = iio.imread(still).shape[1]
    assert _obstacle_pixels(still, 0.14, 0.69, 0.26, 0.81, size) > 0.9  # the extra block
    assert _obstacle_pixels(tmp_path / "base.png", 0.14, 0.69, 0.26, 0.81, size) == 0
    from rerun.chunk import RrdReader

    chunks = list(RrdReader(str(rrd)).stream().collect().stream())
    (obstacles,) = [c for c in chunks if str(c.entity_path) == "/arena/obstacles"]
    batch = obstacles.to_record_batch()
    col = [n for n in batch.schema.names if n.endswith("half_sizes")][0]
    halves = batch.column(col).to_pylist()[0]
    assert len(halves) == 2 and np.allclose(halves[1], [0.08, 0.08])


def test_a_bad_arena_file_is_one_line_and_exit_2(files, tmp_path, capsys):
    prog, _ = files
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"goals": [[0.5, 0.5]]}))
    assert main(["eval", str(prog), "--arena", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "--arena" in err and "bad.json: goals[0] [0.5, 0.5] is inside obstacles[0]" in err
    assert main(["run", str(prog), "--arena", str(tmp_path / "none.json")]) == 2
    assert "no such arena file" in capsys.readouterr().err


def test_generalise_end_to_end_and_its_figures_are_the_suites(files, tmp_path, capsys):
    prog, _ = files
    fig = tmp_path / "gen.png"
    args = ["generalise", str(prog), "--per-case", "3", "--seed", "7", "--no-progress"]
    assert main([*args, "--figure", str(fig), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [c["case"] for c in doc["cases"]] == ["goals", "moved", "extra", "big", "passage"]
    assert all(c["baseline"]["episodes"] == 3 for c in doc["cases"])
    assert fig.stat().st_size > 0
    # The table's figures are the program's on that case's episodes.
    ours, _, _ = run_case(parse(SEEK), None, episodes("extra", 3, 7), "cyclic")
    assert doc["cases"][2]["program"]["success_rate"] == summarize(ours).success_rate
    crashed = sum(s.crashed for s in ours) / 3
    assert doc["cases"][2]["program"]["crash_rate"] == summarize(ours).crash_rate == crashed
    assert main([*args, "--cases", "big,moved", "--no-baseline"]) == 0
    out = capsys.readouterr().out
    assert "big " in out and "moved " in out and "passage" not in out
    assert main([*args, "--cases", "bigger"]) == 2
    assert "'bigger' is not one of goals" in capsys.readouterr().err
    assert main([*args, "--cases", "extra,big,extra"]) == 2
    assert "argument --cases: 'extra' is named twice" in capsys.readouterr().err


def test_search_trains_on_layouts_from_streams_the_suite_never_uses(tmp_path):
    out = tmp_path / "s"
    args = ["search", "--goal", "all", "--train-on", "layouts", "--out", str(out), "--no-ppo"]
    tiny = ["--iterations", "1", "--population", "6", "--polish-evals", "0", "--no-video"]
    tiny += ["--train-per-corner", "3", "--heldout-per-corner", "2", "--no-progress"]
    tiny += ["--refine", "0"]
    assert main([*args, *tiny, "--workers", "1"]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["config"]["fitness"]["train_on"] == "layouts"
    starts = doc["training_starts"]
    assert len(starts) == 12
    names = {s.get("arena", {}).get("name", "base") for s in starts}
    assert {"moved", "extra", "big", "passage"} <= names
    test = {
        tuple(e.start)
        for c in ("goals", "moved", "extra", "big", "passage")
        for e in episodes(c, 50, 0)
    }
    assert not test & {tuple(s["start"]) for s in starts}
    assert "--train-on layouts" in (out / "best.prog").read_text()


def test_a_search_in_a_variant_records_it_and_its_eval_command_reproduces(files, tmp_path, capsys):
    _, arena = files
    out = tmp_path / "s"
    args = ["search", "--goal", "0,1", "--arena", str(arena), "--out", str(out), "--no-ppo"]
    tiny = ["--iterations", "1", "--population", "6", "--polish-evals", "0", "--no-video"]
    tiny += ["--train-per-corner", "3", "--heldout-per-corner", "6", "--no-progress"]
    tiny += ["--refine", "0"]
    assert main([*args, *tiny, "--workers", "1"]) == 0
    doc = json.loads((out / "result.json").read_text())
    assert doc["config"]["arena"]["name"] == "extra block"
    assert json.loads((out / "arena.json").read_text())["obstacles"] == EXTRA["obstacles"]
    command = doc["eval_command"].split()
    assert "--arena" in command
    capsys.readouterr()
    assert main([*command[1:], "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["overall"] == doc["heldout"]["overall"]


def test_the_demos_searches_run_in_its_arena():
    from leaps_mj.experiments.demo import DemoConfig
    from leaps_mj.sim.variants import from_dict

    v = from_dict(EXTRA)
    searches = DemoConfig(arena=v).searches(v.layout.goals)
    assert len(searches) == 5
    assert all(c.arena == v and c.heldout_config().arena == v for _, c in searches)


@pytest.mark.parametrize(
    "arena, start, message",
    [
        ({"goals": [[0.2, 0.8]]}, "0.2,0.75,0", "lies in every goal region"),
        (
            {"size": [0.5, 0.5], "obstacles": [], "goals": "free"},
            "0.25,0.25,0",
            "lies in the goal region of every free goal drawn",
        ),
    ],
)
def test_a_start_no_random_goal_can_avoid_is_one_line(
    files, tmp_path, capsys, arena, start, message
):
    prog, _ = files
    path = tmp_path / "a.json"
    path.write_text(json.dumps(arena))
    assert main(["run", str(prog), "--arena", str(path), "--start", start]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--start" in err and message in err


def test_train_on_layouts_refuses_an_arena(files, tmp_path, capsys):
    _, arena = files
    args = ["search", "--goal", "all", "--train-on", "layouts", "--arena", str(arena)]
    assert main([*args, "--out", str(tmp_path / "s")]) == 2
    assert "--arena goes with --train-on corners" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


def test_shared_failures_script_counts_what_the_suite_scores(tmp_path, capsys, monkeypatch):
    import runpy
    import sys
    from pathlib import Path

    seek, spin = tmp_path / "seek.prog", tmp_path / "spin.prog"
    seek.write_text(SEEK)
    spin.write_text("TURN 0.5\n")  # never reaches a goal: fails every episode
    script = Path(__file__).resolve().parents[1] / "scripts" / "shared_failures.py"
    argv = [str(script), str(seek), str(spin), "--per-case", "6", "--seed", "3"]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    assert done.value.code == 0
    out = capsys.readouterr().out.splitlines()
    ours, _, _ = run_case(parse(SEEK), None, episodes("extra", 6, 3), "cyclic")
    lost = sum(not s.success for s in ours)
    assert out[0].split()[:3] == [str(lost), "of", "6"] and out[0].endswith(str(seek))
    assert out[1].split()[:3] == ["6", "of", "6"]
    assert out[2].split()[0] == str(lost)  # shared with a program that fails them all
    assert out[3] == f"best of them, episode by episode: {1 - lost / 6:.1%}"


@pytest.mark.parametrize("gap, by_wall", [(1e-9, False), (1.0, True)])
def test_shared_failures_script_splits_by_obstacles_near_a_wall(
    tmp_path, capsys, monkeypatch, gap, by_wall
):
    """No obstacle of extra's stands within 1e-9 of a wall, and every one within 1.0: all the
    episodes and every crash fall on one side of the split."""
    import runpy
    import sys
    from pathlib import Path

    seek = tmp_path / "seek.prog"
    seek.write_text(SEEK)
    script = Path(__file__).resolve().parents[1] / "scripts" / "shared_failures.py"
    argv = [str(script), str(seek), "--per-case", "6", "--seed", "3", "--wall-gap", str(gap)]
    monkeypatch.setattr(sys, "argv", argv)
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    assert done.value.code == 0
    split = capsys.readouterr().out.splitlines()[1]
    ours, _, _ = run_case(parse(SEEK), None, episodes("extra", 6, 3), "cyclic")
    won = f"{sum(s.success for s in ours) / 6:.1%} of 6"
    crashes = sum(s.crashed for s in ours)
    assert crashes > 0  # so the count of crashes by what they hit is put to the test
    near, rest = (won, "none") if by_wall else ("none", won)
    assert split.strip() == (
        f"with an obstacle within {gap:g} of a wall: {near}; the rest: {rest}; "
        f"crashes into one by a wall: {crashes if by_wall else 0}, "
        f"in the open: {0 if by_wall else crashes}"
    )


def test_shared_failures_split_counts_each_crash_against_the_box_it_hit():
    """One box by a wall and one in the open: an episode is by a wall if any box is, and each
    crash counts against the box nearest where the disc stopped."""
    import runpy
    from pathlib import Path
    from types import SimpleNamespace

    from leaps_mj.sim.cases import Episode
    from leaps_mj.sim.geometry import Box
    from leaps_mj.sim.variants import Variant

    script = Path(__file__).resolve().parents[1] / "scripts" / "shared_failures.py"
    by_walls = runpy.run_path(str(script))["by_walls"]
    by_wall = Box(0.5, 0.93, 0.05, 0.05)  # 0.02 from the top wall
    central = Box(0.5, 0.5, 0.1, 0.1)
    mixed = Episode(Variant(obstacles=(central, by_wall)), (0.0, 0.0), (0.2, 0.2, 0.0))
    open_only = Episode(Variant(obstacles=(central,)), (0.0, 0.0), (0.2, 0.2, 0.0))

    def run(success, crashed, at=(0.2, 0.2)):
        return SimpleNamespace(success=success, crashed=crashed, poses=np.array([[*at, 0.0]]))

    eps = [mixed, mixed, mixed, open_only, open_only]
    runs = [
        run(False, True, (0.5, 0.86)),  # stopped on the box by the wall
        run(False, True, (0.5, 0.38)),  # on the central block
        run(True, False),
        run(True, False),
        run(False, True, (0.62, 0.5)),  # on the central block
    ]
    assert by_walls(runs, eps, 0.06).strip() == (
        "with an obstacle within 0.06 of a wall: 33.3% of 3; the rest: 50.0% of 2; "
        "crashes into one by a wall: 1, in the open: 2"
    )


@pytest.mark.parametrize(
    "args, says",
    [
        (["missing.prog"], "missing.prog: cannot read"),
        (["bad.prog"], "bad.prog:1:"),
        (["seek.prog", "--per-case", "0"], "argument --per-case: must be >= 1, got 0"),
        (["seek.prog", "--case", "walls"], "argument --case: invalid choice: 'walls'"),
        (["seek.prog", "--wall-gap", "0"], "argument --wall-gap: must be > 0, got 0"),
    ],
)
def test_shared_failures_script_keeps_the_commands_contract(
    tmp_path, capsys, monkeypatch, args, says
):
    """Bad input is one line naming what and where, and exit 2, as for every command."""
    import runpy
    import sys
    from pathlib import Path

    (tmp_path / "seek.prog").write_text(SEEK)
    (tmp_path / "bad.prog").write_text("MOVE 0.1 }\n")
    monkeypatch.chdir(tmp_path)
    script = Path(__file__).resolve().parents[1] / "scripts" / "shared_failures.py"
    monkeypatch.setattr(sys, "argv", [str(script), *args])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    assert done.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
