"""`leaps-mj run` and `leaps-mj eval` as a user calls them: plain, explained and JSON output."""

from __future__ import annotations

import json
import math

import pytest

from leaps_mj.cli import main

SEEK = """\
WHILE NOT NEAR_GOAL 0.200 DO {
  IF FACING_GOAL 0.500 {
    MOVE 0.100
  } ELSE {
    TURN 0.500
  }
}
"""


@pytest.fixture
def seek(tmp_path):
    path = tmp_path / "seek.prog"
    path.write_text(SEEK)
    return path


def test_explain_lines_for_a_fixed_start(seek, capsys):
    args = ["run", str(seek), "--start", f"0.25,0.25,{math.pi}", "--goal", "0,0", "--explain"]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "start (0.250, 0.250, 3.142)  goal (0, 0)"
    assert lines[2] == (
        "  step  1  line  5  TURN 0.500  because NOT NEAR_GOAL 0.200: distance 0.354 >= 0.200; "
        "FACING_GOAL 0.500: angle 0.785 >= 0.500 (false)  | reward -0.10 (idle -0.10)"
    )
    assert lines[3].startswith(
        "  step  2  line  3  MOVE 0.100  because NOT NEAR_GOAL 0.200: distance 0.354 >= 0.200; "
        "FACING_GOAL 0.500: angle 0.285 < 0.500  | reward +"
    )
    assert "(potential +" in lines[3]
    assert lines[-8] == "program (cyclic mode):"  # the default, as every found program is


def test_run_and_eval_default_to_cyclic_mode_and_once_is_the_references(seek, capsys):
    start = ["--start", "0.1,0.1,0", "--goal", "0,1"]  # further than one WHILE entry reaches
    assert main(["run", str(seek), *start, "--json"]) == 0
    cyclic = json.loads(capsys.readouterr().out)
    assert main(["run", str(seek), *start, "--json", "--mode", "once"]) == 0
    once = json.loads(capsys.readouterr().out)
    assert (cyclic["mode"], once["mode"]) == ("cyclic", "once")
    # run once, the program ends after its WHILE's 10 iterations; cyclic, it enters it again
    assert once["episodes"][0]["end"] == "program_end" and once["episodes"][0]["steps"] == 10
    assert cyclic["episodes"][0]["steps"] > 10
    assert main(["eval", str(seek), "--per-corner", "2", "--json", "--mode", "once"]) == 0
    assert json.loads(capsys.readouterr().out)["mode"] == "once"


def test_json_document_contract(seek, capsys):
    assert (
        main(["run", str(seek), "--json", "--episodes", "3", "--seed", "5", "--mode", "cyclic"])
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["schema_version"] == 1 and doc["mode"] == "cyclic"
    assert doc["program"] == SEEK.rstrip("\n")
    assert len(doc["episodes"]) == 3
    for ep in doc["episodes"]:
        for key in (
            "return",
            "success",
            "crashed",
            "steps",
            "start",
            "final",
            "goal",
            "trajectory",
            "trace",
        ):
            assert key in ep
        assert len(ep["trajectory"]) == ep["steps"] + 1 == len(ep["trace"]) + 1
        assert ep["trajectory"][0] == ep["start"] and ep["trajectory"][-1] == ep["final"]
        assert ep["return"] == pytest.approx(sum(t["reward"] for t in ep["trace"]))
        assert tuple(ep["goal"]) in {(0, 0), (0, 1), (1, 0), (1, 1)}
        first = ep["trace"][0]
        assert first["step"] == 1 and first["because"][0]["keyword"] == "WHILE"
        assert set(first["reward_parts"]) == {
            "reward/potential",
            "reward/goal",
            "reward/crash",
            "reward/bounce",
            "reward/idle",
        }
    s = doc["summary"]
    rets = [ep["return"] for ep in doc["episodes"]]
    assert s["mean_return"] == pytest.approx(sum(rets) / 3)
    assert s["success_rate"] == pytest.approx(sum(ep["success"] for ep in doc["episodes"]) / 3)
    # The same seed gives the same document.
    assert (
        main(["run", str(seek), "--json", "--episodes", "3", "--seed", "5", "--mode", "cyclic"])
        == 0
    )
    assert json.loads(capsys.readouterr().out) == doc


def test_run_rejects_bad_program_and_bad_start(tmp_path, seek, capsys):
    bad = tmp_path / "bad.prog"
    bad.write_text("MOVE 0.1\nTURN 2\n")
    assert main(["run", str(bad)]) == 2
    assert capsys.readouterr().err.startswith(f"{bad}:2:6: TURN parameter 2 is outside")
    assert main(["run", str(seek), "--start", "0.5,0.5,0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("leaps-mj run: --start 0.5,0.5,0: ") and "inside the obstacle" in err
    assert main(["run", str(seek), "--goal", "1"]) == 2
    assert capsys.readouterr().err == (
        "leaps-mj run: argument --goal: takes 2 comma-separated numbers, got '1'\n"
    )
    assert main(["run", str(seek), "--goal", "0.5,0.5"]) == 2
    assert capsys.readouterr().err == (
        "leaps-mj run: --goal 0.5,0.5: goal (0.5, 0.5) is inside the obstacle\n"
    )


def test_eval_json_has_corners_and_overall(seek, capsys):
    assert main(["eval", str(seek), "--per-corner", "3", "--seed", "2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["schema_version"] == 1 and doc["mode"] == "cyclic"
    assert [c["goal"] for c in doc["corners"]] == [[0, 0], [0, 1], [1, 0], [1, 1]]
    for c in doc["corners"] + [doc["overall"]]:
        for key in ("success_rate", "mean_return", "mean_return_fraction", "path_ratio"):
            assert key in c
    assert doc["overall"]["episodes"] == 12 and len(doc["episodes"]) == 12
    assert main(["eval", str(seek), "--per-corner", "3"]) == 0
    assert "overall" in capsys.readouterr().out


def test_explain_shows_each_probes_measured_distance(tmp_path, capsys):
    """From (0.2, 0.5) facing +x, the ray ahead meets the block's face at x = 0.4: 0.2 away."""
    path = tmp_path / "probe.prog"
    path.write_text("IF BLOCKED_AHEAD 0.25 { TURN 0.5 } ELSE { MOVE 0.1 }\n")
    args = ["run", str(path), "--start", "0.2,0.5,0", "--goal", "1,1", "--explain"]
    assert main([*args, "--mode", "once"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[2] == (
        "  step  1  line  1  TURN 0.500  because BLOCKED_AHEAD 0.250: ray 0.200 < 0.250  "
        "| reward -0.10 (idle -0.10)"
    )
