"""A search's result.json: an old file reads in today's names, with today's shape."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from leaps_mj.errors import UserError
from leaps_mj.search.refine import RefineConfig
from leaps_mj.search.result import RESULT_SCHEMA, read_result, upgrade_result
from leaps_mj.search.search import SearchConfig

OLD = Path(__file__).parent / "data" / "result_v1.json"
"""What `leaps-mj search --from examples/follow_short.prog --goal all --train-on layouts --seed 0`
wrote before the renames of schema 2 (its long lists cut short)."""


def test_a_schema_1_result_reads_in_todays_names():
    doc = read_result(OLD)
    assert doc["schema_version"] == RESULT_SCHEMA == 2
    for gone, now in (
        ("refine_starts", "refined_programs"),
        ("polished", "tuned_first"),
        ("heldout_before_polish", "heldout_cem_best"),
    ):
        assert gone not in doc and now in doc
    old = json.loads(OLD.read_text())
    assert doc["refined_programs"] == old["refine_starts"]
    assert doc["heldout_cem_best"] == old["heldout_before_polish"]
    refine = doc["config"]["refine"]
    assert refine["programs"] == old["config"]["refine"]["starts"] == 1
    assert refine["finalists"] == 4 and refine["choice_tuned"] == 2
    assert refine["round_tuning"] == {"evals": 6000, "sigma": 0.15}
    assert refine["choice_tuning"] == {"evals": 200000, "sigma": 0.05}
    assert doc["config"]["from_program"] == old["config"]["start"]
    assert doc["config"]["tune_first"] == {"evals": 0, "sigma": 0.1}
    assert "polish_evals" not in doc["config"]["cem"]


def test_an_upgraded_config_has_the_fields_of_todays():
    today = SearchConfig(goals=((1.0, 1.0),)).to_dict()
    doc = read_result(OLD)
    assert set(doc["config"]) == set(today)
    assert set(doc["config"]["refine"]) == set(RefineConfig().to_dict())
    assert set(doc["config"]["cem"]) == set(today["cem"])


def test_a_schema_2_result_is_read_as_it_is():
    doc = {"schema_version": 2, "refined_programs": []}
    assert upgrade_result(doc) is doc


def test_an_unreadable_or_unknown_result_is_one_user_error(tmp_path):
    bad = tmp_path / "result.json"
    for text, says in (("{", "not a result.json"), ("[]", "a JSON object"), ('{"a": 1}', "None")):
        bad.write_text(text)
        with pytest.raises(UserError, match=f"{bad}: .*{says}"):
            read_result(bad)
    with pytest.raises(UserError, match="cannot read"):
        read_result(tmp_path / "missing.json")
