"""Training writes atomic checkpoints that resume exactly; mismatched checkpoints fail clearly."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from leaps_mj.dsl.dataset import DatasetConfig, read_split, write_dataset
from leaps_mj.vae.checkpoint import CheckpointMismatch, load_checkpoint, load_vae
from leaps_mj.vae.evaluate import evaluate
from leaps_mj.vae.model import VAEConfig
from leaps_mj.vae.train import CHECKPOINT, TrainConfig, train

from .tiny import TINY, TINY_SAMPLER

QUICK = TrainConfig(
    epochs=2, batch_size=16, warmup_steps=5, eval_programs=8, prior_samples=8, num_threads=1
)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    write_dataset(out, DatasetConfig(n=80, seed=0, sampler=TINY_SAMPLER))
    return out


def _train(data_dir, run, epochs: int, resume: bool = False, model: VAEConfig = TINY, **kw):
    config = TrainConfig(**{**QUICK.__dict__, "epochs": epochs, **kw})
    return train(data_dir, run, model, config, resume=resume, progress=False)


def test_run_directory_contents(data_dir, tmp_path) -> None:
    result = _train(data_dir, tmp_path / "run", epochs=2)
    run = tmp_path / "run"
    assert result.epochs_done == 2
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == [1, 2]
    for key in ("loss/token", "loss/param", "loss/kl", "val/token_acc", "val/prior_valid_masked"):
        assert np.isfinite(lines[-1][key]), key
    assert lines[-1]["val/prior_valid_masked"] == 1.0
    assert list(run.glob("events.out.tfevents.*"))
    config = json.loads((run / "config.json").read_text())
    assert config["model_config"]["hidden_dim"] == TINY.hidden_dim
    assert not list(run.glob("*.tmp"))  # atomic writes leave no temp file
    ckpt = load_checkpoint(run / CHECKPOINT)
    assert ckpt["epoch"] == 2 and ckpt["vocabulary"]["vocab_version"] >= 1


def test_resume_continues_exactly(data_dir, tmp_path) -> None:
    _train(data_dir, tmp_path / "straight", epochs=2)
    _train(data_dir, tmp_path / "split", epochs=1)
    _train(data_dir, tmp_path / "split", epochs=2, resume=True)
    a = load_checkpoint(tmp_path / "straight" / CHECKPOINT)
    b = load_checkpoint(tmp_path / "split" / CHECKPOINT)
    assert b["epoch"] == 2 and len(b["history"]) == 2
    for k, v in a["model_state"].items():
        assert torch.equal(b["model_state"][k], v), k
    with pytest.raises(FileExistsError, match="resume it"):
        _train(data_dir, tmp_path / "split", epochs=3)


def test_resume_with_another_config_names_the_field(data_dir, tmp_path) -> None:
    _train(data_dir, tmp_path / "run", epochs=1)
    other = VAEConfig(**{**TINY.to_dict(), "hidden_dim": 32})
    with pytest.raises(CheckpointMismatch, match=r"model\.hidden_dim is 64 .* but 32"):
        _train(data_dir, tmp_path / "run", epochs=2, resume=True, model=other)
    with pytest.raises(CheckpointMismatch, match=r"train\.beta"):
        _train(data_dir, tmp_path / "run", epochs=2, resume=True, beta=0.5)


def test_checkpoint_of_another_vocabulary_fails_to_load(data_dir, tmp_path) -> None:
    _train(data_dir, tmp_path / "run", epochs=1)
    path = tmp_path / "run" / CHECKPOINT
    data = torch.load(path, weights_only=True)
    data["vocabulary"]["tokens"][3] = "JUMP"
    torch.save(data, tmp_path / "bad.pt")
    with pytest.raises(CheckpointMismatch, match=r"'tokens' differs .*item 3.*'JUMP'"):
        load_vae(tmp_path / "bad.pt")
    data["vocabulary"]["vocab_version"] = 999
    torch.save(data, tmp_path / "bad.pt")
    with pytest.raises(CheckpointMismatch, match="vocab_version"):
        load_vae(tmp_path / "bad.pt")


def test_loaded_model_decodes_and_evaluates(data_dir, tmp_path) -> None:
    _train(data_dir, tmp_path / "run", epochs=1)
    model = load_vae(tmp_path / "run" / CHECKPOINT)
    assert not model.training
    programs = read_split(data_dir, "test")
    m = evaluate(model, programs, rng=np.random.default_rng(0), prior_samples=20)
    assert m.programs == len(programs) == 4
    assert 0 <= m.token_acc <= 1 and 0 <= m.program_acc <= 1 and m.kl >= 0
    assert m.prior_valid_masked == 1.0
    assert len(model.decode(model.encode(programs))) == 4
