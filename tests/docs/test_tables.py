"""Every measured table in README.md and docs/*.md says what the result file it names says
(scripts/doc_tables.py), and a measured table without a source is caught."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts"))

import doc_tables  # noqa: E402


def test_every_table_says_what_its_result_file_says():
    assert doc_tables.check() == []


def test_the_pages_have_sourced_tables():
    sourced = [
        (page, files)
        for page in doc_tables.pages()
        for _, _, files, _ in doc_tables.tables(page.read_text())
        if files is not None
    ]
    assert any(page.name == "README.md" for page, _ in sourced)
    assert len(sourced) >= 4


def _site(tmp_path: Path, page: str) -> Path:
    """A copy of the repository's pages and result files with ``page`` as its README."""
    (tmp_path / "docs" / "results").mkdir(parents=True)
    shutil.copy(ROOT / "docs" / "results" / "demo.json", tmp_path / "docs" / "results")
    (tmp_path / "README.md").write_text(page)
    return tmp_path


def test_a_number_that_drifted_from_its_file_is_found_and_rewritten(tmp_path):
    doc = json.loads((ROOT / "docs" / "results" / "demo.json").read_text())
    table = doc_tables.render(["docs/results/demo.json"])
    drifted = [table[0], table[1], table[2].replace("%", "1%", 1), *table[3:]]
    page = "intro\n\n<!-- from: docs/results/demo.json -->\n" + "\n".join(drifted) + "\n"
    root = _site(tmp_path, page)
    assert doc_tables.check(root) == ["README.md:4: the table differs from docs/results/demo.json"]
    assert doc_tables.write(root) == ["README.md"]
    assert doc_tables.check(root) == []
    assert doc["searches"][0]["name"] in (root / "README.md").read_text()


def test_a_measured_table_without_a_source_is_found(tmp_path):
    page = "| method | success |\n| --- | ---: |\n| search | 98.3% |\n"
    unmeasured = "| field | meaning |\n| --- | --- |\n| mode | once or cyclic |\n"
    fenced = "```\n| not | a table | 50% |\n```\n"
    root = _site(tmp_path, page + "\n" + unmeasured + "\n" + fenced)
    assert doc_tables.check(root) == ["README.md:1: a measured table without its source"]


def test_a_missing_result_file_is_named(tmp_path):
    page = "<!-- from: docs/results/compare_none.json -->\n| a |\n| --- |\n| 1% |\n"
    root = _site(tmp_path, page)
    assert doc_tables.check(root) == [
        "README.md:1: docs/results/compare_none.json: no such result file"
    ]
