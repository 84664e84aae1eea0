"""Declared dependencies are exactly those the package uses: imported, or loaded at run time as
a plugin; nothing is imported that is not declared."""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Used without an import statement in leaps_mj, each for a stated reason.
RUNTIME_PLUGINS = {
    "imageio-ffmpeg": "imageio's ffmpeg plugin, which writes the .mp4 videos",
    "tensorboard": "the writer behind torch.utils.tensorboard (train-vae, train-ppo logs)",
    "rich": "stable-baselines3's progress bar (progress_bar=True)",
}


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _names(requirements: list[str]) -> set[str]:
    return {_normalise(re.split(r"[<>=!~\[; ]", d, maxsplit=1)[0]) for d in requirements}


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def declared() -> set[str]:
    """The dependencies, plus the extras that package code imports for an optional feature."""
    project = _project()
    return _names(project["dependencies"]) | _names(project["optional-dependencies"]["ray"])


def imported_modules() -> set[str]:
    names = set()
    for path in (ROOT / "leaps_mj").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - {"leaps_mj"} - set(sys.stdlib_module_names) - {"__future__"}


def test_every_import_is_declared_and_every_declaration_is_used():
    by_module = packages_distributions()
    used, undeclared = set(), set()
    for module in imported_modules():
        dists = {_normalise(d) for d in by_module.get(module, ())}
        assert dists, f"leaps_mj imports {module!r}, which no installed distribution provides"
        # A module several distributions ship (mujoco's wheels): one of them must be declared.
        if dists & declared():
            used |= dists & declared()
        else:
            undeclared.add(module)
    plugins = {_normalise(p) for p in RUNTIME_PLUGINS}
    assert undeclared == set(), "imported but not declared in pyproject.toml"
    assert declared() - used - plugins == set(), "declared but nothing imports or loads it"
    assert plugins <= declared()


def test_optional_features_are_extras_not_dependencies():
    """Ray serves only `leaps-mj validate --backend ray`: an extra, imported inside it."""
    project = _project()
    assert "ray" not in _names(project["dependencies"])
    assert "ray" in _names(project["optional-dependencies"]["ray"])
