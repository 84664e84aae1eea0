"""What a line of a sweep's ``results.jsonl`` holds, by the kind of its unit: checked as the line
is read, so that a damaged or hand-edited line is one error naming the line and the field, not a
traceback in the report."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from leaps_mj.errors import UserError

STATUSES = ("ok", "failed")
KINDS = ("dataset", "vae", "ppo", "cem")


class RecordError(UserError):
    """A results line that is not the record its unit's kind writes (the message names the
    line and the field)."""


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _flag(v: Any) -> bool:
    return isinstance(v, bool)


def _text(v: Any) -> bool:
    return isinstance(v, str) and v != ""


def _pose(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 3 and all(_number(x) and math.isfinite(x) for x in v)


def _point(v: Any) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(_number(x) and math.isfinite(x) for x in v)


def _poses(v: Any) -> bool:
    return isinstance(v, list) and len(v) >= 1 and all(_pose(p) for p in v)


_WHAT = {
    _number: "a number",
    _count: "a whole number >= 0",
    _flag: "true or false",
    _text: "non-empty text",
    _pose: "[x, y, theta]",
    _point: "[x, y]",
    _poses: "a list of [x, y, theta] poses",
}

Fields = dict[str, Callable[[Any], bool]]
_CURVE_CEM: Fields = {"evaluations": _number, "best_fitness": _number}
_EPOCH: Fields = {
    "epoch": _number,
    "loss/total": _number,
    "loss/token": _number,
    "loss/param": _number,
    "loss/kl": _number,
}


def _items(fields: Fields, least: int = 0):
    """A list of at least ``least`` objects, each with ``fields``."""
    return ("list", fields, least)


OUTPUTS: dict[str, dict[str, Any]] = {
    "dataset": {"programs": _count},
    "vae": {
        "history": _items(_EPOCH, least=1),
        "test": {"token_acc": _number, "program_acc": _number},
    },
    "ppo": {"curve": _items({}), "finals?": _items({"final": _pose, "success": _flag})},
    "cem": {
        "fitness": {"mean_return": _number},
        "heldout": {"success_rate": _number, "mean_return_fraction": _number},
        "length": {"tokens": _count},
        "curve": _items(_CURVE_CEM),
        "episodes?": _items({"goal": _point, "poses": _poses, "success": _flag}),
    },
}
"""What the sweep's report reads of an ``ok`` line's ``outputs``, by kind (``name?``: may be
absent)."""


def check_record(record: Any, where: str) -> None:
    """Refuses a results line that is not the record its kind writes.

    Raises:
        RecordError: ``where: field ... is ..., expected ...``.
    """
    if not isinstance(record, dict):
        raise RecordError(f"{where}: not a results record (a JSON object)")
    _check(record, {"unit": _text}, where, "")
    for field, allowed in (("kind", KINDS), ("status", STATUSES)):
        if field not in record:
            raise RecordError(f"{where}: field {field} is missing")
        if record[field] not in allowed:
            shown = repr(record[field])[:40]
            raise RecordError(f"{where}: field {field} is {shown}, expected one of {allowed}")
    if "config" in record and not isinstance(record["config"], dict):
        raise RecordError(f"{where}: field config is not an object")
    if record["status"] == "ok":
        _check(record, {"outputs": OUTPUTS[record["kind"]]}, where, "")


def _check(value: Any, spec: Any, where: str, path: str) -> None:
    if isinstance(spec, dict):
        if not isinstance(value, dict):
            raise RecordError(f"{where}: field {path or 'the line'} is not an object")
        for name, inner in spec.items():
            optional = name.endswith("?")
            key = name.rstrip("?")
            field = f"{path}.{key}" if path else key
            if key not in value:
                if optional:
                    continue
                raise RecordError(f"{where}: field {field} is missing")
            _check(value[key], inner, where, field)
    elif isinstance(spec, tuple):
        _, fields, least = spec
        if not isinstance(value, list):
            raise RecordError(f"{where}: field {path} is not a list")
        if len(value) < least:
            raise RecordError(f"{where}: field {path} is empty")
        for k, item in enumerate(value):
            _check(item, fields, where, f"{path}[{k}]")
    elif not spec(value):
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise RecordError(f"{where}: field {path} is {shown}, expected {_WHAT[spec]}")
