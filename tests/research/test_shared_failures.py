"""scripts/research/shared_failures.py: which test episodes of a case each program fails, and
the split by obstacles near a wall."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from leaps_mj.dsl.parser import parse
from leaps_mj.experiments.generalise import run_case
from leaps_mj.sim.cases import Episode, episodes
from leaps_mj.sim.geometry import Box
from leaps_mj.sim.variants import Variant

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "research" / "shared_failures.py"
SEEK = "WHILE NOT NEAR_GOAL 0.2 DO { IF FACING_GOAL 0.5 { MOVE 0.1 } ELSE { TURN 0.5 } }\n"


def test_shared_failures_script_counts_what_the_suite_scores(tmp_path, capsys, monkeypatch):

    seek, spin = tmp_path / "seek.prog", tmp_path / "spin.prog"
    seek.write_text(SEEK)
    spin.write_text("TURN 0.5\n")  # never reaches a goal: fails every episode
    script = SCRIPT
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

    seek = tmp_path / "seek.prog"
    seek.write_text(SEEK)
    script = SCRIPT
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

    script = SCRIPT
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

    (tmp_path / "seek.prog").write_text(SEEK)
    (tmp_path / "bad.prog").write_text("MOVE 0.1 }\n")
    monkeypatch.chdir(tmp_path)
    script = SCRIPT
    monkeypatch.setattr(sys, "argv", [str(script), *args])
    with pytest.raises(SystemExit) as done:
        runpy.run_path(str(script), run_name="__main__")
    assert done.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
