"""The validation sweep on the quick preset: end to end, killed and resumed, a torn results line,
a failing unit, a changed config, and a table that the results file alone rebuilds."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from leaps_mj.cli import main
from leaps_mj.experiments.report import rows
from leaps_mj.experiments.validate import PRESETS, RESULTS, plan, read_results

UNITS = {u.id for u in plan(PRESETS["quick"])}


def ok_units(out: Path) -> list[str]:
    return [r["unit"] for r in read_results(out / RESULTS) if r["status"] == "ok"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    # One worker, so the results file's order is the stage order (checked below); the tests that
    # kill, fail and resume run with two.
    out = tmp_path_factory.mktemp("sweep") / "quick"
    assert main(["validate", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    return out


def test_quick_sweep_runs_every_unit_once(sweep):
    assert len(UNITS) == 15
    assert sorted(ok_units(sweep)) == sorted(UNITS)
    figures = ("vae_losses.png", "cem_curves.png", "trajectories.png", "ppo_quiver.png")
    for name in ("table.md", "table.csv", "sweep.json", *figures):
        assert (sweep / name).is_file()
    lines = {r["unit"]: r for r in read_results(sweep / RESULTS)}
    # What the trajectory and quiver figures are drawn from travels in the results file.
    (episode,) = lines["vae0/ppo1/cem0"]["outputs"]["episodes"]  # one corner per search
    assert len(episode["poses"][0]) == 3 and episode["goal"] in ([0, 0], [0, 1], [1, 0], [1, 1])
    assert all(r["wall_seconds"] > 0 and r["host"] for r in lines.values())
    finals = lines["vae1/ppo0"]["outputs"]["finals"]
    assert len(finals) == 16 and all(len(f["final"]) == 3 for f in finals)
    assert (sweep / "units" / "vae1" / "ppo0" / "cem1" / "best.prog").is_file()


def test_table_numbers_equal_those_recomputed_from_the_results(sweep, capsys):
    lines = read_results(sweep / RESULTS)
    by = {r["unit"]: r for r in lines}
    table = rows(lines)
    assert [r.vae for r in table] == ["vae0", "vae1"]
    for r in table:
        cems = [by[u]["outputs"] for u in by if u.startswith(r.vae + "/") and "cem" in u]
        returns = [c["fitness"]["mean_return"] for c in cems]
        assert r.searches == len(cems) == 4
        assert r.cem_return_mean == pytest.approx(np.mean(returns))
        assert r.cem_return_best == pytest.approx(max(returns))
        assert r.heldout_success == pytest.approx(
            np.mean([c["heldout"]["success_rate"] for c in cems])
        )
        assert r.token_loss == by[r.vae]["outputs"]["history"][-1]["loss/token"]
        assert r.tries == len(by[r.vae]["outputs"]["tries"]) == 1
    csv = (sweep / "table.csv").read_text().splitlines()
    assert csv[0].startswith("vae,tries,token_loss") and len(csv) == 3
    # `leaps-mj report` rebuilds the same table from the results file alone.
    before = (sweep / "table.md").read_text()
    (sweep / "table.md").unlink()
    assert main(["report", str(sweep)]) == 0
    assert (sweep / "table.md").read_text() == before
    assert not math.isnan(table[0].cem_return_mean)


def test_an_interrupted_report_leaves_the_last_one_whole(sweep, tmp_path, monkeypatch):
    from leaps_mj.viz import plots

    out = tmp_path / "report"
    out.mkdir()
    for name in (RESULTS, "sweep.json", "table.md", "table.csv"):
        (out / name).write_bytes((sweep / name).read_bytes())
    (out / "table.md").write_text("the last report's table\n")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "cem_curves", interrupted)  # after both tables were written
    assert main(["report", str(out)]) == 130
    assert (out / "table.md").read_text() == "the last report's table\n"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [RESULTS, "sweep.json", "table.md", "table.csv"]
    )


def test_rerun_skips_finished_units_and_a_changed_config_is_refused(sweep, capsys):
    n = len(read_results(sweep / RESULTS))
    assert main(["validate", "--out", str(sweep), "--workers", "1", "--no-progress"]) == 0
    assert len(read_results(sweep / RESULTS)) == n  # nothing ran again
    capsys.readouterr()
    assert main(["validate", "--out", str(sweep), "--cems", "3", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "made with cems=2, this command asks for cems=3" in err
    assert main(["validate", "--out", str(sweep / "units"), "--no-progress"]) == 2
    assert "exists and is not a sweep directory" in capsys.readouterr().err


def test_a_torn_last_line_is_cut_and_its_unit_rerun(sweep, tmp_path):
    out = tmp_path / "torn"
    out.mkdir()
    for name in (RESULTS, "sweep.json"):
        (out / name).write_bytes((sweep / name).read_bytes())
    shutil.copytree(sweep / "units", out / "units")
    lines = (out / RESULTS).read_bytes().splitlines(keepends=True)
    last = json.loads(lines[-1])
    (out / RESULTS).write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    assert main(["validate", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    units = ok_units(out)
    assert sorted(units) == sorted(UNITS) and units.count(last["unit"]) == 1
    assert units[-1] == last["unit"]


def test_a_failing_unit_is_reported_and_the_rest_go_on(tmp_path, capsys, monkeypatch):
    out = tmp_path / "fail"
    monkeypatch.setenv("LEAPS_MJ_FAIL_UNITS", "vae0/ppo1")
    assert main(["validate", "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "failed: vae0/ppo1: vae0/ppo1: failure injected" in printed
    assert "not run (a unit it needs failed): vae0/ppo1/cem0" in printed
    lines = read_results(out / RESULTS)
    assert [r["unit"] for r in lines if r["status"] == "failed"] == ["vae0/ppo1"]
    assert len(ok_units(out)) == 15 - 3  # the failed unit and its two searches
    # A rerun retries it: every unit then has exactly one ok line.
    monkeypatch.delenv("LEAPS_MJ_FAIL_UNITS")
    assert main(["validate", "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    assert sorted(ok_units(out)) == sorted(UNITS)


def test_killed_with_sigkill_and_rerun_ends_with_every_unit_once(tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "leaps_mj.cli", "validate", "--out", str(out), "--workers", "2"]
    p = subprocess.Popen(
        [*cmd, "--no-progress"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(read_results(out / RESULTS, repair=False)) < 5:
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGKILL)  # the driver and its workers, mid-run
    p.wait()
    done_before = ok_units(out)
    assert 3 <= len(done_before) < 15
    assert main(["validate", "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    units = ok_units(out)
    assert sorted(units) == sorted(UNITS) and len(units) == len(set(units))


def test_ctrl_c_twice_ends_the_sweep_with_one_line_and_resumes(tmp_path):
    """Ctrl-C reaches the driver and its workers alike (one process group). The driver alone
    answers it: one line and 130, no worker's traceback, no worker left for the exit to wait
    on (a second Ctrl-C inside that wait once hung the command for good)."""
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "leaps_mj.cli", "validate", "--out", str(out), "--workers", "2"]
    p = subprocess.Popen(
        [*cmd, "--no-progress"],
        start_new_session=True,  # its own group, as a terminal's foreground job has
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    while time.time() < deadline and len(read_results(out / RESULTS, repair=False)) < 2:
        time.sleep(0.2)
    os.killpg(p.pid, signal.SIGINT)  # units running in both workers
    time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    try:
        _, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        raise
    assert p.returncode == 130, err
    assert err.splitlines() == ["leaps-mj validate: interrupted"], err
    assert main(["validate", "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    units = ok_units(out)
    assert sorted(units) == sorted(UNITS) and len(units) == len(set(units))


def test_the_quick_preset_through_a_real_local_ray_instance(sweep, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    argv = ["validate", "--out", str(out), "--backend", "ray", "--workers", "2", "--no-progress"]
    assert main(argv) == 0
    assert sorted(ok_units(out)) == sorted(UNITS)
    # The same units, seeds and configs give the same programs as the local backend.
    for unit in ("vae0/ppo0/cem0", "vae1/ppo1/cem1"):
        local = (sweep / "units" / unit / "best.prog").read_text()
        assert (out / "units" / unit / "best.prog").read_text() == local


def test_a_damaged_line_before_the_last_is_named_not_cut(sweep, tmp_path, capsys):
    out = tmp_path / "damaged"
    out.mkdir()
    (out / "sweep.json").write_bytes((sweep / "sweep.json").read_bytes())
    lines = (sweep / RESULTS).read_bytes().splitlines(keepends=True)
    (out / RESULTS).write_bytes(lines[0] + b"{oops\n" + b"".join(lines[1:]))
    before = (out / RESULTS).read_bytes()
    assert main(["validate", "--out", str(out), "--no-progress"]) == 2
    assert (
        capsys.readouterr().err.strip()
        == f"{out / RESULTS}:2: not a results record; fix or remove that line"
    )
    assert (out / RESULTS).read_bytes() == before  # nothing lost


def test_a_vae_below_the_floor_is_retrained_from_fresh_seeds_and_the_best_kept(tmp_path):
    from leaps_mj.experiments.units import run_unit

    quick = PRESETS["quick"]
    units = {u.id: u for u in plan(PRESETS["quick"])}
    full = {u.id: u for u in plan(replace(quick, vae_retries=2))}
    data = run_unit("dataset", units["dataset"].config, {})
    inputs = {f"dataset/{name}": blob for name, blob in data["files"].items()}
    config = full["vae0"].config
    assert len(set([config["seed"], *config["retry_seeds"]])) == 3
    floor = run_unit("vae", {**config, "min_program_acc": 1.01}, inputs)  # a floor none meets
    tries = floor["outputs"]["tries"]
    assert [t["seed"] for t in tries] == [config["seed"], *config["retry_seeds"]]
    best = max(tries, key=lambda t: t["val_program_acc"])
    assert floor["outputs"]["seed"] == best["seed"]
    assert floor["outputs"]["history"][-1]["val/program_acc"] == best["val_program_acc"]
    assert floor["outputs"]["seconds"] == pytest.approx(sum(t["seconds"] for t in tries))
    met = run_unit("vae", {**config, "min_program_acc": 0.0}, inputs)
    assert [t["seed"] for t in met["outputs"]["tries"]] == [config["seed"]]
    # The first try is the same training either way.
    assert met["outputs"]["tries"][0]["val_program_acc"] == tries[0]["val_program_acc"]


def test_units_run_stage_by_stage(sweep):
    # Every VAE before any meta-controller, every meta-controller before any search: a sweep
    # that spans sittings needs the dataset (17 MB at full size) and the VAEs only early on.
    kinds = [r["kind"] for r in read_results(sweep / RESULTS)]
    assert kinds == sorted(kinds, key=["dataset", "vae", "ppo", "cem"].index)
