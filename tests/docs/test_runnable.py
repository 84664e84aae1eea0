"""The runnable blocks of README.md and docs/*.md run: each fenced block after a
`<!-- runnable -->` comment is extracted and executed in a scratch folder (bash through the
installed `leaps-mj`, python with this interpreter). `<!-- runnable; tiny: A => B | C => D -->`
first replaces A by B and C by D, so long jobs run at tiny sizes; blocks without the comment
(full training, sweeps, a viewer) are not run."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(
    r"<!-- runnable(?:; tiny: (?P<tiny>.*?))? -->\n```(?P<lang>\w+)\n(?P<code>.*?)```", re.S
)


def runnable_blocks(text: str) -> list[tuple[int, str, str]]:
    """(line, language, code with its tiny replacements made) of every runnable block."""
    out = []
    for m in BLOCK.finditer(text):
        code = m.group("code")
        line = text.count("\n", 0, m.start()) + 1
        for rule in (m.group("tiny") or "").split(" | "):
            if rule.strip():
                old, new = (part.strip() for part in rule.split("=>"))
                assert old in code, f"line {line}: {old!r} is not in the block"
                code = code.replace(old, new)
        out.append((line, m.group("lang"), code))
    return out


BLOCKS = [
    (page.relative_to(ROOT), line, lang, code)
    for page in PAGES
    for line, lang, code in runnable_blocks(page.read_text())
]


def test_the_readme_is_a_front_door_of_at_most_300_lines():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 300


def test_the_readme_has_runnable_blocks_of_both_languages():
    readme = [b for b in BLOCKS if str(b[0]) == "README.md"]
    assert {lang for *_, lang, _ in readme} == {"bash", "python"} and len(readme) >= 4


def test_a_tiny_rule_that_no_longer_matches_is_an_error():
    text = "<!-- runnable; tiny: --seed 0 => --seed 1 -->\n```bash\nleaps-mj check x\n```\n"
    with pytest.raises(AssertionError, match="--seed 0"):
        runnable_blocks(text)
    ok = "<!-- runnable; tiny: x => y -->\n```bash\nleaps-mj check x\n```\n"
    assert runnable_blocks(ok) == [(1, "bash", "leaps-mj check y\n")]


@pytest.mark.parametrize("page, line, lang, code", BLOCKS, ids=[f"{b[0]}:{b[1]}" for b in BLOCKS])
def test_block_runs(tmp_path, page, line, lang, code):
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    bindir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bindir + os.pathsep + os.environ.get("PATH", "")}
    if lang == "bash":
        cmd = ["bash", "-euo", "pipefail", "-c", code]
    else:
        cmd = [sys.executable, "-c", code]
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, f"{page}:{line}:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
