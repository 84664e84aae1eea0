"""The built wheel carries the arena and the shipped weights: installed apart from the source
tree, it runs an episode and the demo's first search (tiny budget) on the shipped VAE and
meta-controller."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

EPISODE = """
import gymnasium as gym, leaps_mj
from leaps_mj.dsl.ast import Action, Cond, Program, While
from leaps_mj.dsl.interpreter import run_program
from leaps_mj.dsl.tokens import Tok
from leaps_mj.sim.arena import asset_path
env = gym.make("leaps_mj/Arena-v0", obs_mode="vector").unwrapped
env.reset(seed=0)
program = Program((While(Cond(Tok.NEAR_GOAL, 0.2, nots=1), (Action(Tok.MOVE, 0.3),)),))
result = run_program(program, env)
print(leaps_mj.__file__)
print(asset_path())
print(result.steps, env.steps)
"""


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git to list the source files")
def test_wheel_contains_the_arena_and_runs_an_episode(tmp_path):
    # Build from a copy of the tracked and untracked-but-not-ignored sources, so the test never
    # writes build/ or egg-info into the working tree.
    files = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard", "leaps_mj", "assets"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    src = tmp_path / "src"
    for name in [*files, "pyproject.toml", "README.md"]:
        target = src / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, target, follow_symlinks=False)
    dist, site = tmp_path / "dist", tmp_path / "site"
    build = [sys.executable, "-m", "build", "--wheel", "--no-isolation", "--skip-dependency-check"]
    subprocess.run([*build, "--outdir", str(dist)], cwd=src, capture_output=True, check=True)
    (wheel,) = dist.glob("leaps_mj-*.whl")
    assert "leaps_mj/assets/arena.xml" in zipfile.ZipFile(wheel).namelist()

    # Only the wheel is installed; its dependencies come from the running environment.
    pip = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet"]
    subprocess.run([*pip, "--target", str(site), str(wheel)], capture_output=True, check=True)
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run(
        [sys.executable, "-c", EPISODE], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    module, asset, steps = out.stdout.strip().splitlines()
    assert module.startswith(str(site)) and asset.startswith(str(site))
    assert Path(asset).is_file()
    n, env_steps = map(int, steps.split())
    assert n == env_steps > 0

    # The demo's first search, on a tiny budget, from the wheel's own weights.
    out = tmp_path / "search"
    search = [sys.executable, "-m", "leaps_mj.cli", "search", "--goal", "1,1", "--seed", "0"]
    tiny = ["--budget", "30", "--refine", "0", "--heldout-per-corner", "2", "--no-video"]
    tiny += ["--no-progress"]
    r = subprocess.run(
        [*search, *tiny, "--out", str(out)], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["sources"]["vae"].startswith(str(site))
    assert result["sources"]["meta_controller"].startswith(str(site))
