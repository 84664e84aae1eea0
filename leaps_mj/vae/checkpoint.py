"""VAE checkpoints: atomic save, load with vocabulary/config checks, and the shipped weights."""

from __future__ import annotations

import os
import pickle
import zipfile
from dataclasses import fields
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from leaps_mj.dsl.tokens import MODEL_TOKENS, PARAM_RANGES, VOCAB_SIZE, VOCAB_VERSION
from leaps_mj.errors import CheckpointError
from leaps_mj.vae.model import ProgramVAE, VAEConfig

CHECKPOINT_SCHEMA = 1
SHIPPED_WEIGHTS = "vae.pt"  # in the package folder leaps_mj/weights/


class CheckpointMismatch(CheckpointError):
    """A checkpoint that does not fit this code's vocabulary or the requested config."""


def vocabulary() -> dict[str, Any]:
    """What a checkpoint records of the vocabulary: version, token names in id order, ranges."""
    return {
        "vocab_version": VOCAB_VERSION,
        "tokens": [t.name for t in MODEL_TOKENS],
        "param_ranges": {
            t.name: [r.lo, r.hi, r.squash] for t, r in PARAM_RANGES.items() if t in MODEL_TOKENS
        },
    }


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> None:
    """Writes ``payload`` plus the vocabulary atomically (temp file, then os.replace)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = {"schema_version": CHECKPOINT_SCHEMA, "vocabulary": vocabulary(), **payload}
    tmp = path.with_name(path.name + ".tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)


def check_zip(path: str | Path, what: str) -> list[str]:
    """Checks that ``path`` is a whole zip archive (torch and stable-baselines3 both save one)
    and returns its members' names.

    Raises:
        CheckpointError: no such file, a directory, not a zip archive (random bytes, JSON), a
            truncated one (the archive's index sits at its end: a file cut short either has none
            or ends in the index of a zip stored inside it), or a member whose CRC fails.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: is a directory, not {what}")
    if not path.exists():
        raise CheckpointError(f"{path}: no such file ({what})")
    truncated = f"{path}: not {what} (a truncated or damaged zip archive)"
    try:
        if not zipfile.is_zipfile(path):
            raise CheckpointError(f"{path}: not {what} (truncated, or not a zip archive)")
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            # zipfile reads members at offsets past "data before the archive" when the index
            # found is not the file's: the first member of a whole archive starts at byte 0
            if not infos or min(i.header_offset for i in infos) > 0:
                raise CheckpointError(truncated)
            damaged = z.testzip()
    except (OSError, zipfile.BadZipFile, EOFError) as e:
        raise CheckpointError(f"{path}: not {what} (unreadable archive: {e})") from None
    if damaged is not None:
        raise CheckpointError(
            f"{path}: not {what} (a damaged zip archive: member {damaged} fails its CRC check)"
        )
    return [i.filename for i in infos]


def is_sb3_zip(names: list[str]) -> bool:
    """Whether a zip's members are a stable-baselines3 save's (``data`` and ``policy.pth``)."""
    return "data" in names and "policy.pth" in names


def is_torch_zip(names: list[str]) -> bool:
    """Whether a zip's members are ``torch.save``'s (``NAME/data.pkl`` and the tensors)."""
    return any(n.count("/") == 1 and n.endswith("/data.pkl") for n in names)


def require_keys(data: Any, keys: tuple[str, ...], where: str) -> None:
    """Raises CheckpointError naming the first of ``keys`` that ``data`` lacks."""
    if not isinstance(data, dict):
        raise CheckpointError(f"{where}: not a leaps_mj checkpoint (holds {type(data).__name__})")
    for key in keys:
        if key not in data:
            raise CheckpointError(f"{where}: not a whole leaps_mj checkpoint: missing key {key!r}")


def load_checkpoint(path: str | Path, keys: tuple[str, ...] = ()) -> dict[str, Any]:
    """Reads a checkpoint and checks its vocabulary and that it holds ``keys``.

    Raises:
        CheckpointError: not a leaps_mj checkpoint, truncated, a missing key, or a vocabulary
            that differs from this code's (CheckpointMismatch, naming the field).
    """
    path = Path(path)
    names = check_zip(path, "a leaps_mj checkpoint")
    if is_sb3_zip(names):
        raise CheckpointError(
            f"{path}: a stable-baselines3 policy, not a leaps_mj checkpoint (a VAE's .pt); "
            "policies go to search --ppo and baseline --policy"
        )
    if not is_torch_zip(names):
        raise CheckpointError(
            f"{path}: not a leaps_mj checkpoint (a zip archive, but not one torch.save wrote)"
        )
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointError(f"{path}: not a leaps_mj checkpoint ({first})") from None
    require_keys(data, ("schema_version",), str(path))
    if data.get("schema_version") != CHECKPOINT_SCHEMA:
        raise CheckpointMismatch(
            f"{path}: checkpoint schema_version {data.get('schema_version')!r}, this code reads "
            f"{CHECKPOINT_SCHEMA}"
        )
    require_keys(data, ("vocabulary",), str(path))
    require_keys(data["vocabulary"], (), f"{path}: vocabulary")
    check_vocabulary(data["vocabulary"], str(path))
    require_keys(data, keys, str(path))
    return data


def check_vocabulary(saved: dict[str, Any], where: str) -> None:
    ours = vocabulary()
    for key in ("vocab_version", "tokens", "param_ranges"):
        if saved.get(key) != ours[key]:
            detail = _first_difference(saved.get(key), ours[key])
            raise CheckpointMismatch(
                f"{where}: vocabulary field {key!r} differs from this code's ({detail}); the "
                f"checkpoint was made for another vocabulary: retrain it (scripts/train_shipped.sh)"
            )


def check_config(
    saved: dict[str, Any], wanted: Any, section: str, where: str, ignore: tuple[str, ...] = ()
) -> None:
    """Raises CheckpointMismatch naming the first field of dataclass ``wanted`` that differs."""
    for f in fields(wanted):
        if f.name in ignore:
            continue
        ours = getattr(wanted, f.name)
        theirs = saved.get(f.name, "<missing>")
        if theirs != ours:
            raise CheckpointMismatch(
                f"{where}: {section}.{f.name} is {theirs!r} in the checkpoint but {ours!r} here"
            )


def _first_difference(a: Any, b: Any) -> str:
    if isinstance(a, list) and isinstance(b, list):
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            if x != y:
                return f"item {i}: checkpoint {x!r}, code {y!r}"
        return f"length: checkpoint {len(a)}, code {len(b)}"
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return f"{k}: checkpoint {a.get(k)!r}, code {b.get(k)!r}"
    return f"checkpoint {a!r}, code {b!r}"


MODEL_KEYS = ("model_config", "model_state")
MAX_SIZE = 4096  # largest config field (a dimension) a checkpoint may ask this code to build


def model_from_checkpoint(data: dict[str, Any], where: str = "<checkpoint>") -> ProgramVAE:
    """The model a checkpoint describes, its weights checked against its config key by key.

    Raises:
        CheckpointError: a config field unknown, missing or not a positive integer; a weight
            missing, unexpected or of the wrong shape (the message names it).
    """
    require_keys(data, MODEL_KEYS, where)
    saved = data["model_config"]
    require_keys(saved, (), f"{where}: model_config")
    known = {f.name for f in fields(VAEConfig)}
    unknown = sorted(set(saved) - known)
    if unknown:
        raise CheckpointMismatch(f"{where}: model config field {unknown[0]!r} unknown to this code")
    for name in sorted(known):
        value = saved.get(name)
        if name not in saved:
            raise CheckpointError(f"{where}: model_config is missing {name!r}")
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SIZE:
            raise CheckpointError(
                f"{where}: model_config.{name} is {value!r}, not a size in [0, {MAX_SIZE}]"
            )
    if saved.get("vocab_size") != VOCAB_SIZE:
        raise CheckpointMismatch(
            f"{where}: model.vocab_size is {saved.get('vocab_size')!r} in the checkpoint but "
            f"{VOCAB_SIZE} here"
        )
    model = ProgramVAE(VAEConfig(**saved))
    state = data["model_state"]
    require_keys(state, (), f"{where}: model_state")
    ours = model.state_dict()
    for name, tensor in ours.items():
        theirs = state.get(name)
        if not isinstance(theirs, torch.Tensor):
            raise CheckpointError(f"{where}: model_state is missing key {name!r}")
        if tuple(theirs.shape) != tuple(tensor.shape):
            raise CheckpointError(
                f"{where}: model_state[{name!r}] has shape {tuple(theirs.shape)}, its model_config "
                f"gives {tuple(tensor.shape)}"
            )
    extra = sorted(set(state) - set(ours))
    if extra:
        raise CheckpointError(f"{where}: model_state has unexpected key {extra[0]!r}")
    model.load_state_dict(state)
    return model


def shipped_weights_path() -> Path:
    """Where the shipped VAE lives inside the installed package."""
    return Path(str(resources.files("leaps_mj") / "weights" / SHIPPED_WEIGHTS))


def load_vae(path: str | Path | None = None, device: str | torch.device = "cpu") -> ProgramVAE:
    """The VAE of a checkpoint (default: the shipped weights), in eval mode.

    Raises:
        CheckpointError: no such file, not a leaps_mj checkpoint, truncated, a missing key, or a
            vocabulary or model config that does not fit this code (the message names it).
    """
    path = shipped_weights_path() if path is None else Path(path)
    data = load_checkpoint(path, MODEL_KEYS)
    model = model_from_checkpoint(data, str(path))
    return model.to(device).eval()


def export_weights(checkpoint: str | Path, out: str | Path) -> None:
    """Copies a training checkpoint without its optimizer state (the shipped file is small)."""
    data = load_checkpoint(checkpoint)
    keep = ("model_config", "model_state", "train_config", "epoch", "metrics", "data")
    save_checkpoint(out, {k: data[k] for k in keep if k in data})


def fingerprint(model: ProgramVAE) -> dict[str, Any]:
    """What identifies a VAE to the stages trained on it: its config and a hash of its weights.

    A meta-controller records it and refuses a VAE whose fingerprint differs (its latents would
    decode to other programs)."""
    import hashlib

    h = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return {"model_config": model.config.to_dict(), "weights_sha256": h.hexdigest()}


def check_fingerprint(saved: dict[str, Any], model: ProgramVAE, where: str) -> None:
    """Raises CheckpointMismatch naming what differs between ``saved`` and ``model``."""
    ours = fingerprint(model)
    for key, theirs in sorted(saved.get("model_config", {}).items()):
        if ours["model_config"].get(key) != theirs:
            raise CheckpointMismatch(
                f"{where}: trained with a VAE whose {key} is {theirs!r}, this VAE's is "
                f"{ours['model_config'].get(key)!r}"
            )
    if saved.get("weights_sha256") != ours["weights_sha256"]:
        raise CheckpointMismatch(
            f"{where}: trained with another VAE (weights sha256 "
            f"{str(saved.get('weights_sha256'))[:12]}..., "
            f"this VAE's {ours['weights_sha256'][:12]}...): pass the VAE it was trained with"
        )
