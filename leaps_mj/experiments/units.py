"""The sweep's units: the dataset, a VAE, a meta-controller, a search, each a pure function of
its config and its inputs' bytes, run in a worker (inputs and outputs are bytes and JSON: no
shared filesystem)."""

from __future__ import annotations

import json
import os
import socket
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

HELDOUT_SEED = 1_000_000
"""Every found program is judged on the same held-out starts: this eval seed, its corner."""


FAIL_UNITS = "LEAPS_MJ_FAIL_UNITS"
"""Environment variable: comma-separated unit ids that raise instead of running, to exercise the
sweep's failure path (tests, drills)."""


class InjectedFailure(RuntimeError):
    """Raised by a unit named in LEAPS_MJ_FAIL_UNITS."""


def run_unit(
    kind: str, config: dict[str, Any], inputs: dict[str, bytes], unit_id: str = ""
) -> dict[str, Any]:
    """Runs one unit; returns ``{"outputs": JSON-able, "files": {name: bytes}}``."""
    import torch

    if unit_id and unit_id in os.environ.get(FAIL_UNITS, "").split(","):
        raise InjectedFailure(f"{unit_id}: failure injected through {FAIL_UNITS}")

    torch.set_num_threads(1)  # one core per worker: workers scale instead of fighting
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, data in inputs.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_bytes(data)
        out = {"dataset": _dataset, "vae": _vae, "ppo": _ppo, "cem": _cem}[kind](config, tmp)
    out["wall_seconds"] = round(time.perf_counter() - t0, 2)
    out["host"] = socket.gethostname()
    return out


def files_of(folder: Path, prefix: str = "") -> dict[str, bytes]:
    """The files of a folder (not its subfolders) by name, with ``prefix``."""
    return {prefix + p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _dataset(c: dict, tmp: Path) -> dict:
    from leaps_mj.dsl.dataset import DatasetConfig, write_dataset
    from leaps_mj.dsl.sampler import SamplerConfig

    sampler = SamplerConfig(min_tokens=min(10, c["max_tokens"]), max_tokens=c["max_tokens"])
    stats = write_dataset(tmp / "data", DatasetConfig(n=c["n"], seed=c["seed"], sampler=sampler))
    return {"outputs": {"programs": stats["all"]["programs"]}, "files": files_of(tmp / "data")}


def _vae(c: dict, tmp: Path) -> dict:
    from leaps_mj.dsl.dataset import read_split
    from leaps_mj.vae.checkpoint import export_weights, load_vae
    from leaps_mj.vae.evaluate import evaluate
    from leaps_mj.vae.model import VAEConfig
    from leaps_mj.vae.train import TrainConfig, train

    data = tmp / "dataset"
    model = VAEConfig(
        latent_dim=c["latent_dim"], hidden_dim=c["hidden_dim"], max_tokens=c["max_tokens"]
    )
    tries, best = [], None
    for k, seed in enumerate([c["seed"], *c.get("retry_seeds", [])]):
        run = tmp / f"run{k}"
        result = train(
            data,
            run,
            model,
            TrainConfig(
                epochs=c["epochs"], seed=seed, warmup_steps=c["warmup_steps"], num_threads=1
            ),
            progress=False,
        )
        val_acc = result.metrics["val/program_acc"]
        tries.append({"seed": seed, "val_program_acc": val_acc, "seconds": result.seconds})
        if best is None or val_acc > tries[best]["val_program_acc"]:
            best = k
        if val_acc >= c.get("min_program_acc", 0.0):
            break
    run = tmp / f"run{best}"
    export_weights(run / "checkpoint.pt", tmp / "vae.pt")
    vae = load_vae(tmp / "vae.pt")
    test = evaluate(vae, read_split(data, "test"), rng=np.random.default_rng(tries[best]["seed"]))
    history = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    return {
        "outputs": {
            "history": history,
            "test": test.to_dict(),
            "seconds": sum(t["seconds"] for t in tries),
            "epochs": c["epochs"],
            "seed": tries[best]["seed"],
            "tries": tries,
        },
        "files": {"vae.pt": (tmp / "vae.pt").read_bytes()},
    }


def _ppo(c: dict, tmp: Path) -> dict:
    from leaps_mj.search.ppo import PPOConfig, train_ppo
    from leaps_mj.vae.checkpoint import load_vae

    vae = load_vae(tmp / "vae.pt")
    n_envs = PPOConfig.n_envs
    cfg = PPOConfig(
        seed=c["seed"],
        timesteps=c["timesteps"],
        n_steps=c["n_steps"],
        batch_size=min(PPOConfig.batch_size, c["n_steps"] * n_envs),  # a factor of the rollout
    )
    run = train_ppo(vae, tmp / "ppo", cfg, vae_path="vae.pt", progress=False)
    curve = run.card["curve"]
    return {
        "outputs": {
            "curve": curve,
            "seconds": run.card["seconds"],
            "finals": _meta_controller_finals(vae, tmp / "ppo", c["seed"]),
        },
        "files": {
            "checkpoint.zip": (tmp / "ppo" / "checkpoint.zip").read_bytes(),
            "card.json": (tmp / "ppo" / "card.json").read_bytes(),
        },
    }


QUIVER_EPISODES = 16
"""Fresh episodes per meta-controller whose final poses the report's quiver plot shows."""


def _meta_controller_finals(vae, ppo_dir: Path, seed: int) -> list[dict]:
    """Final pose and success of the meta-controller's own program (one latent per start, no
    search) on QUIVER_EPISODES fresh episodes: the reference's PPO quiver plot."""
    from leaps_mj.experiments.figures import meta_controller_finals
    from leaps_mj.search.ppo import load_meta_controller

    mc = load_meta_controller(ppo_dir, vae)
    first = HELDOUT_SEED + seed % 1000 * QUIVER_EPISODES
    finals = meta_controller_finals(mc, vae, range(first, first + QUIVER_EPISODES))
    return [{"final": [round(float(v), 4) for v in f.final], "success": f.success} for f in finals]


def _cem(c: dict, tmp: Path) -> dict:
    from leaps_mj.dsl.printer import to_text
    from leaps_mj.search.cem import CEMConfig
    from leaps_mj.search.evaluate import EvalConfig, evaluate
    from leaps_mj.search.fitness import FitnessConfig
    from leaps_mj.search.ppo import load_meta_controller
    from leaps_mj.search.refine import RefineConfig
    from leaps_mj.search.result import length
    from leaps_mj.search.search import SearchConfig, run_search
    from leaps_mj.sim.env import ArenaEnv
    from leaps_mj.sim.rollout import rollout
    from leaps_mj.vae.checkpoint import load_vae

    vae = load_vae(tmp / "vae.pt")
    ppo_dir = tmp / "ppo"
    ppo_dir.mkdir(exist_ok=True)
    for name in ("checkpoint.zip", "card.json"):
        (tmp / name).replace(ppo_dir / name)
    mc = load_meta_controller(ppo_dir, vae)
    goals = tuple(tuple(g) for g in c["goals"])
    cfg = SearchConfig(
        goals=goals,
        seed=c["seed"],
        cem=CEMConfig(iterations=c["iterations"]),
        refine=RefineConfig(rounds=0),  # the sweep measures latent search: CEM alone
        fitness=FitnessConfig(
            seed=c["seed"], per_corner=c["train_per_corner"], physics=c["physics"]
        ),
        budget=c["budget"],
        heldout_per_corner=0,  # judged below on the sweep's common held-out starts
        workers=1,
    )
    result = run_search(vae, cfg, mc)
    hc = EvalConfig(
        per_corner=c["heldout_per_corner"], seed=HELDOUT_SEED, mode="cyclic", goals=goals
    )
    report = evaluate(result.program, hc)
    overall = report.overall()
    # The best program from the first held-out start of each searched corner, for the report's
    # trajectory plot (poses rounded: the results file stays small).
    episodes, env = [], ArenaEnv(obs_mode="vector")
    for goal in goals:
        start = next(e.start for e in report.episodes if e.goal == goal)
        t = rollout(result.program, env, goal=goal, start=start, mode="cyclic")
        episodes.append(
            {
                "goal": list(goal),
                "poses": np.round(t.poses, 4).tolist(),
                "success": t.success,
            }
        )
    return {
        "outputs": {
            "program": to_text(result.program),
            "length": length(result.program),
            "fitness": asdict(result.final.score),
            "curve": [asdict(i) for i in result.cem.iterations],
            "evaluations": result.evaluations,
            "heldout": asdict(overall),
            "episodes": episodes,
            "seconds": result.seconds,
        },
        "files": {"best.prog": (to_text(result.program) + "\n").encode()},
    }
