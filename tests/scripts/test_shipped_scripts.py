"""The scripts that remake the shipped weights default to what the shipped cards record: run as
they are, they remake what ships."""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WEIGHTS = ROOT / "leaps_mj" / "weights"


def _default(script: str, name: str) -> str:
    text = (ROOT / "scripts" / script).read_text()
    m = re.search(rf"^{name}=\$\{{{name}:-([^}}]+)\}}", text, re.M)
    assert m, f"scripts/{script} sets no {name}"
    return m.group(1)


def test_the_vae_script_trains_as_the_shipped_vae_was():
    card = json.loads((WEIGHTS / "vae.json").read_text())["train_config"]
    assert int(_default("train_shipped.sh", "WARMUP")) == card["warmup_steps"]
    assert int(_default("train_shipped.sh", "EPOCHS")) == card["epochs"]
    assert int(_default("train_shipped.sh", "THREADS")) == card["num_threads"]
    assert _default("train_shipped.sh", "DATA") == card["data"]


def test_the_meta_controller_script_trains_as_the_shipped_one_was():
    card = json.loads((WEIGHTS / "meta_controller.json").read_text())
    assert int(_default("train_shipped_ppo.sh", "TIMESTEPS")) == card["config"]["timesteps"]
    assert int(_default("train_shipped_ppo.sh", "SEED")) == card["config"]["seed"]


def test_the_neural_script_trains_as_the_shipped_policy_was():
    card = json.loads((WEIGHTS / "ppo_neural.json").read_text())
    assert int(_default("train_shipped_neural.sh", "STEPS")) == card["env_steps"]
    assert f"--env-steps {card['env_steps']}" in card["command"]
