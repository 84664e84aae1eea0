"""The dataset, train-vae and eval-vae commands, end to end on a tiny dataset and model."""

from __future__ import annotations

import json

import pytest

from leaps_mj.cli import main

TINY_MODEL = ["--hidden-dim", "32", "--latent-dim", "8", "--max-tokens", "24"]
FAST = ["--batch-size", "16", "--threads", "1", "--no-progress"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "data"
    args = ["dataset", "--n", "60", "--seed", "1", "--max-tokens", "20", "--min-tokens", "4"]
    assert main([*args, "--out", str(out), "--no-progress"]) == 0
    return out


def test_dataset_command_is_reproducible(data, tmp_path, capsys) -> None:
    args = ["dataset", "--n", "60", "--seed", "1", "--max-tokens", "20", "--min-tokens", "4"]
    assert main([*args, "--out", str(tmp_path / "again"), "--no-progress"]) == 0
    for name in ("train.txt", "val.txt", "test.txt", "stats.json", "config.json"):
        assert (data / name).read_bytes() == (tmp_path / "again" / name).read_bytes()
    assert len((data / "train.txt").read_text().splitlines()) == 54
    assert main(["dataset", "--n", "5", "--min-tokens", "90", "--out", str(tmp_path)]) == 2
    assert "--min-tokens 90 is above --max-tokens 64 (the default);" in capsys.readouterr().err


def test_train_resume_and_eval_commands(data, tmp_path, capsys) -> None:
    run = tmp_path / "run"
    train = ["train-vae", "--data", str(data), "--out", str(run), *TINY_MODEL, *FAST]
    assert main([*train, "--epochs", "1"]) == 0
    assert main([*train, "--epochs", "2"]) == 2  # exists: needs --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*train, "--epochs", "2", "--resume"]) == 0
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [1, 2]
    other = [*train, "--epochs", "3", "--resume", "--hidden-dim", "16"]
    assert main(other) == 2
    assert "model.hidden_dim is 32 in the checkpoint but 16 here" in capsys.readouterr().err

    capsys.readouterr()
    ckpt = str(run / "checkpoint.pt")
    args = ["eval-vae", ckpt, "--data", str(data), "--split", "test", "--prior-samples", "20"]
    assert main([*args, "--json", "--threads", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["schema_version"] == 1 and report["split"] == "test"
    assert report["metrics"]["programs"] == 3
    assert report["metrics"]["prior_valid_masked"] == 1.0


def test_eval_vae_defaults_to_the_shipped_weights(data, capsys) -> None:
    args = ["eval-vae", "--data", str(data), "--split", "val", "--prior-samples", "10"]
    assert main([*args, "--json", "--threads", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["checkpoint"].endswith("vae.pt")
    assert report["metrics"]["programs"] == 3


def test_eval_vae_reports_a_missing_split(tmp_path, capsys) -> None:
    assert main(["eval-vae", "--data", str(tmp_path), "--split", "test"]) == 2
    assert "no such split" in capsys.readouterr().err
