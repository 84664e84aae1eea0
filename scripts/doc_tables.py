"""The measured tables of README.md and docs/*.md, rendered from the result files they name.

    .venv/bin/python scripts/doc_tables.py            # check: every table says what its file says
    .venv/bin/python scripts/doc_tables.py --write    # rewrite the tables from their files

A table with a measured figure has a comment on the line above it that names its source:
``<!-- from: docs/results/compare_all.json -->`` (several files: comma-separated). The kind of
file picks the renderer (``RENDERERS``, by file name); ``<!-- from: FILE (machine) -->`` renders
the date and machine a benchmark's record holds instead. A table with a percentage in it and no
source is an error: every number a reader sees comes from a file committed beside it.
docs/experiments/ is history and is not checked. The test suite runs the check.
"""

from __future__ import annotations

import fnmatch
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

from leaps_mj.cli import boundary
from leaps_mj.cli.args import Parser

ROOT = Path(__file__).resolve().parents[1]
SOURCE = re.compile(r"^<!-- from: (?P<files>.+?)(?: \((?P<view>[a-z_]+)\))? -->$")
PERCENT = re.compile(r"\d%")


def pages(root: Path = ROOT) -> list[Path]:
    """The pages whose tables are checked: the README and the manual, not its history."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def _pct(v: float | None, digits: int = 1) -> str:
    return "-" if v is None else f"{100 * v:.{digits}f}%"


def _num(v: float | None, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def _count(v: int | None) -> str:
    return "-" if v is None else f"{v:,}"


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table(head: list[str], rows: list[list[str]], align: str | None = None) -> list[str]:
    rule = "|" + "|".join(" --- " if c == "l" else " ---: " for c in (align or "l" * len(head)))
    return [_row(head), rule + "|", *(_row(r) for r in rows)]


# --- renderers: one per kind of result file -------------------------------------------------


def compare_table(docs: list[dict]) -> list[str]:
    """``scripts/compare.py``'s compare.json: every method, held out."""
    (doc,) = docs
    head = ["method", "success", "clear", "blocked", "median path / shortest", "statements"]
    head += ["program episodes", "wall s"]
    rows = [
        [
            r["method"],
            _pct(r["success"]),
            _pct(r["clear"]),
            _pct(r["blocked"]),
            _num(r.get("path_ratio")),
            "-" if r["statements"] is None else str(r["statements"]),
            _count(r["evaluations"]),
            "-" if r["seconds"] is None else f"{r['seconds']:.0f}",
        ]
        for r in doc["rows"]
    ]
    return _table(head, rows, "lrrrrrrr")


def vae_table(docs: list[dict]) -> list[str]:
    """The shipped VAE's card (``leaps_mj/weights/vae.json``): its test-split metrics."""
    (doc,) = docs
    m = doc["metrics"]
    rows = [
        ["token accuracy", _pct(m["token_acc"], 2)],
        ["whole-program accuracy", _pct(m["program_acc"], 2)],
        ["parameter MAE, physical units (exact tokens)", f"{m['param_mae']:.4f}"],
        ["token loss (teacher forced, nats a token)", f"{m['loss_token']:.4f}"],
        ["parameter MSE, fractions of the range", f"{m['loss_param']:.5f}"],
        ["mean KL a program (nats)", f"{m['kl']:.1f}"],
        ["valid decodes of 1,000 prior samples, masked", _pct(m["prior_valid_masked"])],
        ["strictly valid decodes of the same, unmasked", _pct(m["prior_valid_unmasked"])],
    ]
    return _table(["metric", "value"], rows)


def demo_table(docs: list[dict]) -> list[str]:
    """``leaps-mj demo``'s demo.json: one row a search."""
    (doc,) = docs
    head = ["search", "statements", "tokens", "success", "clear", "blocked", "program episodes"]
    head += ["wall s"]
    rows = [
        [
            s["name"],
            str(s["statements"]),
            str(s["tokens"]),
            _pct(s["success"]),
            _pct(s["clear_success"]),
            _pct(s["blocked_success"]),
            _count(s["evaluations"]),
            f"{s['seconds']:.0f}",
        ]
        for s in doc["searches"]
    ]
    return _table(head, rows, "lrrrrrrr")


def generalise_table(docs: list[dict], names: list[str]) -> list[str]:
    """``leaps-mj generalise PROG --json`` of several programs side by side, a column each (named
    by the file: ``generalise_NAME.json``), and the neural policy of the first file that ran it
    beside its program."""
    neural = next((d for d in docs if d.get("baseline")), None)
    head = ["case", *names] + (["neural PPO"] if neural else [])
    cases = [c["case"] for c in docs[0]["cases"]]
    rows = []
    for case in cases:
        cells = [case]
        for d in docs:
            c = next(c for c in d["cases"] if c["case"] == case)
            cells.append(_pct(c["program"]["success_rate"]))
        if neural:
            c = next(c for c in neural["cases"] if c["case"] == case)
            cells.append(_pct(c["baseline"]["success_rate"]))
        rows.append(cells)
    return _table(head, rows, "l" + "r" * (len(head) - 1))


def sweep_table(paths: list[Path]) -> list[str]:
    """A sweep's results.jsonl: the table ``leaps-mj report`` writes."""
    from leaps_mj.experiments.report import rows, table_md
    from leaps_mj.experiments.validate import read_results

    (path,) = paths
    text = table_md(rows(read_results(path, repair=False)))
    return [line for line in text.splitlines() if line.startswith("|")]


def bench_env_table(docs: list[dict]) -> list[str]:
    """``scripts/bench_env.py --json``: program execution, env.step, and the search's physics."""
    (doc,) = docs
    once, cyclic = doc["program_execution_once"], doc["program_execution_cyclic"]
    grid, kin, rays = doc["env_step_grid"], doc["kinematic_cyclic"], doc["rangefinders"]
    rows = [
        [
            "program execution on MuJoCo, once mode",
            f"{once['primitives_per_s']:,.0f}",
            f"{once['ratio_to_bare_mj_step']:.2f} of bare `mj_step`",
            "-",
        ],
        [
            "program execution on MuJoCo, cyclic mode",
            f"{cyclic['primitives_per_s']:,.0f}",
            f"{cyclic['ratio_to_bare_mj_step']:.2f} of bare `mj_step`",
            "-",
        ],
        ["`env.step` with the grid observation", f"{grid['steps_per_s']:,.0f}", "-", "-"],
        [
            "the closed form in Python, cyclic mode",
            "-",
            f"{kin['ratio_to_mujoco']:.3f} of MuJoCo",
            f"{kin['episodes_ending_differently']} episodes",
        ],
        [
            "the compiled loop, cyclic mode",
            "-",
            f"{kin['compiled_ratio_to_mujoco']:.4f} of MuJoCo, "
            f"{kin['compiled_ratio_to_kinematic']:.3f} of the Python loop",
            f"{kin['compiled_returns_differing']} returns",
        ],
        [
            "`mj_step` with the probes' three rangefinders",
            "-",
            f"{rays['mj_step_ratio_to_without']:.3f} of without them; a reading of the three "
            f"{rays['us_per_reading_of_three']:.1f} us, "
            f"{100 * rays['reading_share_of_a_primitive']:.0f}% of a primitive's `mj_step`",
            "-",
        ],
    ]
    head = ["what runs", "primitives/s", "time ratio", "differing from the reference"]
    return _table(head, rows, "lrrr")


def bench_vae_table(docs: list[dict]) -> list[str]:
    """``scripts/bench_vae.py --json``: decoding and encoding rates, and the training time."""
    (doc,) = docs
    r = doc["rates_per_s"]
    target = doc["decode_target_per_s"]
    names = {
        "decode_masked_tokens": "masked greedy decode of prior latents, to tokens",
        "decode_masked_programs": "the same, to `Program`s (strict parse included)",
        "decode_test_latents_tokens": "masked decode of the test split's latents, to tokens",
        "decode_test_latents_programs": "the same, to `Program`s",
        "decode_unmasked_programs": "unmasked decode, lenient parse",
        "encode_programs": "encoding programs",
    }
    rows = [
        [names[k], f"{r[k]:,.0f}", f"{r[k] / target:.2f}" if "decode_masked" in k else "-"]
        for k in names
        if k in r
    ]
    return _table(["what", "programs/s", f"ratio to {target:,.0f}/s"], rows, "lrr")


def bench_search_table(docs: list[dict]) -> list[str]:
    """``scripts/bench_search.py --json``: default searches against their time targets."""
    (doc,) = docs
    rows = [
        [
            f"`leaps-mj search --goal {r['goal']}`",
            f"{r['wall_s']:.1f}",
            f"{r['target_s']:.0f}",
            f"{r['ratio_to_target']:.2f}",
            f"{r['episodes_per_s']:,.0f}",
            _pct(r["heldout_success"]),
        ]
        for r in doc["rows"]
    ]
    head = ["search", "wall s", "target s", "ratio", "program episodes/s", "held-out success"]
    return _table(head, rows, "lrrrrr")


def bench_refine_table(docs: list[dict]) -> list[str]:
    """``scripts/bench_refine.py --json``: settings of the refinement from one start."""
    (doc,) = docs
    rows = [
        [
            r["setting"],
            f"{r['episodes']:,} ({r['episodes_ratio']:.2f}x)",
            f"{r['seconds_ratio']:.2f}x",
            f"{r['fitness']:.2f}",
            _pct(r["heldout_success"]),
        ]
        for r in doc["rows"]
    ]
    head = ["setting", "program episodes", "time", "fitness", "held-out success"]
    return _table(head, rows, "lrrrr")


def machine_table(docs: list[dict]) -> list[str]:
    """The date and machine a benchmark's record holds."""
    (doc,) = docs
    m = doc["machine"]
    return _table(
        ["measured", "CPU", "cores", "Python"],
        [[m["date"], m["cpu"], str(m["cores"]), m["python"]]],
    )


RENDERERS: dict[str, Callable] = {
    "docs/results/compare_*.json": compare_table,
    "leaps_mj/weights/vae.json": vae_table,
    "docs/results/demo*.json": demo_table,
    "docs/results/generalise_*.json": generalise_table,
    "docs/validation/*/results.jsonl": sweep_table,
    "docs/results/bench_env.json": bench_env_table,
    "docs/results/bench_vae.json": bench_vae_table,
    "docs/results/bench_search.json": bench_search_table,
    "docs/results/bench_refine.json": bench_refine_table,
}
"""File pattern -> renderer (the kind of a table is its first file's)."""


def render(files: list[str], root: Path = ROOT, view: str | None = None) -> list[str]:
    """The table the files make (``view`` "machine": the benchmark record's date and machine)."""
    fn = next((f for pat, f in RENDERERS.items() if fnmatch.fnmatch(files[0], pat)), None)
    if view == "machine":
        fn = machine_table
    elif view is not None:
        raise ValueError(f"{files[0]}: no view {view!r} (the one view is 'machine')")
    if fn is None:
        raise ValueError(f"{files[0]}: no renderer for this kind of file")
    targets = [root / f for f in files]
    if fn is sweep_table:
        return fn(targets)
    docs = [json.loads(t.read_text()) for t in targets]
    if fn is generalise_table:
        return fn(docs, [f"`{Path(f).stem.removeprefix('generalise_')}`" for f in files])
    return fn(docs)


# --- finding the tables in a page -----------------------------------------------------------


def tables(text: str) -> list[tuple[int, int, list[str] | None, str | None]]:
    """Every markdown table of a page: (first line, end line, its source files or None, the
    view asked for), line numbers from 0; tables inside fenced code are not tables."""
    lines = text.splitlines()
    out, fenced, i = [], False, 0
    while i < len(lines):
        if lines[i].startswith("```"):
            fenced = not fenced
        if not fenced and lines[i].startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            m = SOURCE.match(lines[i - 1]) if i else None
            files = [f.strip() for f in m.group("files").split(",")] if m else None
            out.append((i, j, files, m.group("view") if m else None))
            i = j
            continue
        i += 1
    return out


def check(root: Path = ROOT) -> list[str]:
    """Every problem found: a table unlike its source, a measured table with none."""
    problems = []
    for page in pages(root):
        text = page.read_text()
        lines = text.splitlines()
        rel = page.relative_to(root)
        for start, end, files, view in tables(text):
            table = lines[start:end]
            if files is None:
                if any(PERCENT.search(line) for line in table):
                    problems.append(f"{rel}:{start + 1}: a measured table without its source")
                continue
            missing = [f for f in files if not (root / f).is_file()]
            if missing:
                problems.append(f"{rel}:{start}: {missing[0]}: no such result file")
                continue
            want = render(files, root, view)
            if [line.rstrip() for line in table] != want:
                problems.append(f"{rel}:{start + 1}: the table differs from {', '.join(files)}")
    return problems


def write(root: Path = ROOT) -> list[str]:
    """Rewrites every sourced table from its files (those whose files are all there); returns
    the pages changed."""
    changed = []
    for page in pages(root):
        text = page.read_text()
        lines = text.splitlines()
        for start, end, files, view in reversed(tables(text)):
            if files is not None and all((root / f).is_file() for f in files):
                lines[start:end] = render(files, root, view)
        new = "\n".join(lines) + "\n"
        if new != text:
            page.write_text(new)
            changed.append(str(page.relative_to(root)))
    return changed


def main() -> int:
    p = Parser(prog="doc_tables.py", description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help="rewrite the tables from their files")
    args = p.parse_args()
    if args.write:
        for page in write():
            print(f"rewritten: {page}")
    problems = check()
    for problem in problems:
        print(problem, file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(boundary(main, lambda: "doc_tables.py"))
