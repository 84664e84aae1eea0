"""The README's runnable blocks run: each fenced block after a `<!-- runnable -->` comment is
extracted and executed in a scratch folder (bash through the installed `leaps-mj`, python with
this interpreter). `<!-- runnable; tiny: A => B | C => D -->` first replaces A by B and C by D,
so long jobs run at tiny sizes; blocks without the comment (full training, sweeps, a viewer)
are not run."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCK = re.compile(
    r"<!-- runnable(?:; tiny: (?P<tiny>.*?))? -->\n```(?P<lang>\w+)\n(?P<code>.*?)```", re.S
)


def runnable_blocks() -> list[tuple[int, str, str]]:
    text = (ROOT / "README.md").read_text()
    out = []
    for m in BLOCK.finditer(text):
        code = m.group("code")
        for rule in (m.group("tiny") or "").split(" | "):
            if rule.strip():
                old, new = (part.strip() for part in rule.split("=>"))
                assert old in code, f"README line {text.count(chr(10), 0, m.start()) + 1}: {old!r}"
                code = code.replace(old, new)
        out.append((text.count("\n", 0, m.start()) + 1, m.group("lang"), code))
    return out


BLOCKS = runnable_blocks()


def test_the_readme_has_runnable_blocks():
    assert {lang for _, lang, _ in BLOCKS} == {"bash", "python"} and len(BLOCKS) >= 6


@pytest.mark.parametrize("line, lang, code", BLOCKS, ids=[f"line{b[0]}" for b in BLOCKS])
def test_readme_block_runs(tmp_path, line, lang, code):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ.get("PATH", "")}
    if lang == "bash":
        cmd = ["bash", "-euo", "pipefail", "-c", code]
    else:
        cmd = [sys.executable, "-c", code]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"README line {line}:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
