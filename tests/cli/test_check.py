"""The `leaps-mj` command's check and simplify sub-commands, as a user calls them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from leaps_mj.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "spec_example.prog"


def test_check_prints_the_canonical_form(capsys):
    """The example is written in canonical form below its header: check prints it back."""
    assert main(["check", str(EXAMPLE)]) == 0
    header, body = EXAMPLE.read_text().split("\n", 1)
    assert header.startswith("# ") and capsys.readouterr().out == body


def test_check_reports_file_line_column_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.prog"
    bad.write_text("MOVE 0.2\nWHILE NOT NEAR_GOAL 0.22 DO {\n  TURN 1.5\n}\n")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"{bad}:3:8: TURN parameter 1.5 is outside its bounds [-1, 1]"


def test_simplify_reports_the_rewrites(tmp_path, capsys):
    src = tmp_path / "p.prog"
    src.write_text("TURN 0.1\nTURN 0.2\nIF NEAR_GOAL 0.2 { } ELSE { MOVE 0.1 }\n")
    assert main(["simplify", str(src)]) == 0
    out = capsys.readouterr()
    assert out.out == "TURN 0.300\nIF NOT NEAR_GOAL 0.200 {\n  MOVE 0.100\n}\n"
    assert "# merge adjacent TURNs: 1" in out.err and "-> IF NOT c {s}: 1" in out.err


def test_simplify_fails_on_malformed_files_like_check(tmp_path, capsys):
    src = tmp_path / "p.prog"
    src.write_text("IF NEAR_GOAL 0.2 {\n")
    assert main(["simplify", str(src)]) == 2
    assert capsys.readouterr().err.startswith(f"{src}:2:1: expected '}}' to close the IF block")


def test_console_script_runs(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "leaps_mj.cli", "check", str(EXAMPLE)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == "MOVE 0.219"


def test_missing_file_is_a_usage_error(tmp_path, capsys):
    missing = tmp_path / "nope.prog"
    assert main(["check", str(missing)]) == 2
    assert capsys.readouterr().err.strip() == f"{missing}: cannot read: No such file or directory"


def test_python_m_leaps_mj_cli_is_the_command(tmp_path):
    """The scripts that remake the shipped weights call `python -m leaps_mj.cli`."""
    r = subprocess.run(
        [sys.executable, "-m", "leaps_mj.cli", "check", str(EXAMPLE)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0 and r.stdout.startswith("MOVE 0.219\n")
    r = subprocess.run(
        [sys.executable, "-m", "leaps_mj.cli", "nope"], capture_output=True, text=True
    )
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
