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
    # Again into the same folder: the finished searches are kept, nothing is searched again.
    stamps = {n: (out / n / "result.json").stat().st_mtime_ns for n in SEARCHES}
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert all(
        f"== {n}: finished by an earlier run of this demo, kept" in printed for n in SEARCHES
    )
    assert {n: (out / n / "result.json").stat().st_mtime_ns for n in SEARCHES} == stamps
    again = json.loads((out / "demo.json").read_text())
    assert [r["text"] for r in again["searches"]] == [r["text"] for r in doc["searches"]]
    # An interrupted demo (a search's folder without its result) runs what is missing.
    (out / "corner_1_0" / "result.json").unlink()
    (out / "demo.json").unlink()
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "corner_1_0: finished by an earlier run" not in printed
    assert (out / "corner_1_0" / "result.json").stat().st_mtime_ns > stamps["corner_1_0"]
    assert (out / "demo.json").is_file()
    # Another config into the same folder is refused before any work, and nothing changes.
    assert main([*argv, "--seed", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corner_0_0: holds a search made with fitness.seed=0" in err[0]
    assert "this demo asks for fitness.seed=1; choose another --out" in err[0]
    assert (out / "demo.json").is_file()


def test_demo_checks_every_path_it_writes_before_any_work(tmp_path, capsys, monkeypatch):
    import leaps_mj.experiments.demo as demo

    def never(*args, **kwargs):
        raise AssertionError("the demo searched before refusing")

    monkeypatch.setattr(demo, "run_search", never)
    out = tmp_path / "demo"
    (out / "corner_0_0").parent.mkdir(parents=True)
    (out / "corner_0_0").write_text("a file")
    assert main(["demo", "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"{out / 'corner_0_0'}: is a file, where the demo writes a search's folder"
    )
    (out / "corner_0_0").unlink()
    (out / "all_corners" / "best.prog").mkdir(parents=True)
    assert main(["demo", "--out", str(out), "--no-progress"]) == 2
    assert capsys.readouterr().err.strip() == (
        f"{out / 'all_corners' / 'best.prog'}: is a directory, where the demo writes a file"
    )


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
