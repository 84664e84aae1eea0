"""`leaps-mj demo` end to end on a tiny budget: outputs, programs that parse, figures that open,
and held-out figures that a fresh `leaps-mj eval` reproduces."""

from __future__ import annotations

import json
import shlex

from PIL import Image

from leaps_mj.cli import main
from leaps_mj.dsl.parser import parse

SEARCHES = ["corner_0_0", "corner_0_1", "corner_1_0", "corner_1_1", "all_corners"]


def test_demo_on_a_tiny_budget(tmp_path, capsys):
    out = tmp_path / "demo"
    tiny = ["--corner-budget", "100", "--all-budget", "200", "--iterations", "1"]
    tiny += ["--population", "8", "--train-per-corner", "8", "--refine", "0"]
    argv = ["demo", "--out", str(out), *tiny, "--heldout-per-corner", "3", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "held-out: 3 unseen starts per searched corner" in printed
    assert "(CEM alone)" in printed
    doc = json.loads((out / "demo.json").read_text())
    assert doc["config"]["refine"]["rounds"] == 0
    assert [s["name"] for s in doc["searches"]] == SEARCHES
    for name in SEARCHES:
        folder = out / name
        for f in ("best.prog", "result.json", "cem.png", "best.mp4", "best.rrd"):
            assert (folder / f).is_file(), (name, f)
        program = parse((folder / "best.prog").read_text())
        result = json.loads((folder / "result.json").read_text())
        assert len(program) == result["best"]["length"]["tokens"]
        assert f"== {name}: held-out success" in printed
    # The all-corner program's held-out figure is what `leaps-mj eval` measures afresh.
    result = json.loads((out / "all_corners" / "result.json").read_text())
    command = shlex.split(result["eval_command"])
    assert command[:2] == ["leaps-mj", "eval"]
    assert main([*command[1:], "--json"]) == 0
    fresh = json.loads(capsys.readouterr().out)
    assert fresh["overall"] == result["heldout"]["overall"]
    row = doc["searches"][-1]
    assert row["success"] == result["heldout"]["overall"]["success_rate"]
    with Image.open(out / "trajectories.png") as im:
        assert im.size[0] > 2 * im.size[1] * 0.8  # two arenas side by side
    with Image.open(out / "all_corners" / "cem.png") as im:
        im.verify()
    # Again into the same folder, without videos: no file there is from the first run.
    before = {n: (out / n / "best.prog").read_text() for n in SEARCHES}
    assert main([*argv, "--seed", "1", "--no-video"]) == 0
    assert json.loads((out / "demo.json").read_text())["config"]["seed"] == 1
    assert any((out / n / "best.prog").read_text() != before[n] for n in SEARCHES)
    for name in SEARCHES:
        assert sorted(p.name for p in (out / name).iterdir()) == [
            "best.prog",
            "cem.png",
            "result.json",
        ]


def test_the_demo_refines_as_search_does(tmp_path, monkeypatch):
    """Without --refine the demo's searches refine with the search's own defaults; --refine 0
    turns it off."""
    import leaps_mj.experiments.demo as demo
    from leaps_mj.search.refine import RefineConfig

    seen = []

    def stop(vae, mc, out, cfg, *args, **kwargs):
        seen.append(cfg)
        raise KeyboardInterrupt

    monkeypatch.setattr(demo, "run_demo", stop)
    # the search's refinement; --refine 0: CEM alone
    full, off = RefineConfig(), RefineConfig(rounds=0)
    for extra, want in (([], full), (["--refine", "0"], off)):
        assert main(["demo", "--out", str(tmp_path / "o"), "--no-progress", *extra]) == 130
        assert seen[-1].refine == want
