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
    assert [c["case"] for c in doc["cases"]] == [
        "goals",
        "moved",
        "extra",
        "big",
        "passage",
        "clutter",
    ]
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
    tiny = ["--iterations", "1", "--population", "6", "--tune-first", "0", "--no-video"]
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
    tiny = ["--iterations", "1", "--population", "6", "--tune-first", "0", "--no-video"]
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
