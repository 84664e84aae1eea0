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


# --- the house: module size, import direction, what scripts may use -----------------------------

MAX_MODULE_LINES = 700
"""A module over this does more than one job: split it by job before it crosses the line."""


def _modules() -> dict[str, Path]:
    """Every module of the package by its dotted name (a package by its own name)."""
    out = {}
    for path in sorted((ROOT / "leaps_mj").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, int]]:
    """Every module ``tree`` imports, with the line: top-level, inside functions, under
    ``TYPE_CHECKING`` and through ``importlib.import_module("...")`` alike."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = module if is_package else module.rpartition(".")[0]
                for _ in range(node.level - 1):
                    package = package.rpartition(".")[0]
                base = f"{package}.{base}" if base else package
            found += [(f"{base}.{a.name}", node.lineno) for a in node.names] + [(base, node.lineno)]
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append((node.args[0].value, node.lineno))
    return found


def _import_graph() -> dict[str, dict[str, int]]:
    """module -> {module of the package it imports: line}."""
    modules = _modules()
    graph: dict[str, dict[str, int]] = {m: {} for m in modules}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        for name, line in _imports(tree, module, path.name == "__init__.py"):
            if name in modules and name != module:
                graph[module].setdefault(name, line)
    return graph


def test_no_module_of_the_package_is_over_700_lines():
    long = {
        str(p.relative_to(ROOT)): n
        for p in _modules().values()
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert long == {}, f"split by job: over {MAX_MODULE_LINES} lines"


def test_no_import_circle_between_modules_of_the_package():
    import networkx as nx

    graph = _import_graph()
    g = nx.DiGraph([(a, b) for a, targets in graph.items() for b in targets])
    cycles = [
        " -> ".join(f"{m} (line {graph[m][c[(k + 1) % len(c)]]})" for k, m in enumerate(c))
        for c in nx.simple_cycles(g)
    ]
    assert cycles == [], "import circles (function-local and TYPE_CHECKING imports count)"


def test_the_import_graph_sees_every_kind_of_import():
    tree = ast.parse(
        "import leaps_mj.dsl.ast\n"
        "from leaps_mj.sim import arena\n"
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from leaps_mj.vae import model\n"
        "def f():\n    from .. import errors\n"
        "    importlib.import_module('leaps_mj.viz.text')\n"
    )
    names = {n for n, _ in _imports(tree, "leaps_mj.search.cem", False)}
    assert {
        "leaps_mj.dsl.ast",
        "leaps_mj.sim.arena",
        "leaps_mj.vae.model",
        "leaps_mj.errors",
        "leaps_mj.viz.text",
    } <= names


def _private_uses(tree: ast.AST) -> list[str]:
    """Names of leaps_mj a file reaches that begin with an underscore (``_parse``,
    ``leaps_mj.cli._x``, ``from leaps_mj._impl import y``)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("leaps_mj"):
            parts = node.module.split(".") + [a.name for a in node.names]
            out += [f"{node.module}: {p}" for p in parts if p.startswith("_")]
        elif isinstance(node, ast.Import):
            out += [
                a.name
                for a in node.names
                if a.name.startswith("leaps_mj")
                and any(p.startswith("_") for p in a.name.split("."))
            ]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_"):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id == "leaps_mj":
                out.append(ast.unparse(node))
    return out


def test_scripts_use_no_private_name_of_the_package():
    used = {
        str(p.relative_to(ROOT)): bad
        for p in sorted((ROOT / "scripts").rglob("*.py"))
        if (bad := _private_uses(ast.parse(p.read_text(), str(p))))
    }
    assert used == {}, "scripts import the package's public names only"


def test_private_names_are_found():
    tree = ast.parse(
        "from leaps_mj.cli import _seed, boundary\nimport leaps_mj._x\nleaps_mj.cli._parser\n"
    )
    assert len(_private_uses(tree)) == 3
