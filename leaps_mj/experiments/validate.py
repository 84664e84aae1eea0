"""The validation sweep: datasets -> VAEs -> PPO meta-controllers -> CEM searches, resumable.

Units of work are pure functions of their config and their inputs' bytes
(:func:`leaps_mj.experiments.units.run_unit`); they know nothing of where they run. The driver
alone writes the sweep directory: each finished unit appends one JSON line to ``results.jsonl``
(written whole, fsync'd) and its files under ``units/<unit>/``. Rerunning the same command
skips units already ``ok``, retries failed ones, and cuts a torn last line left by a crash. The
backend is chosen in one place, ``_executor``: a local process pool, or Ray (``ray.init()``
starts a local instance; an address joins a cluster, which needs no shared filesystem).
"""

from __future__ import annotations

import json
import os
import signal
import time
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from leaps_mj.atomic import write_text
from leaps_mj.errors import UserError
from leaps_mj.experiments.records import check_record
from leaps_mj.experiments.units import FAIL_UNITS, files_of, run_unit
from leaps_mj.workers import end_workers

SCHEMA_VERSION = 1
RESULTS = "results.jsonl"
SWEEP = "sweep.json"


class SweepMismatch(UserError):
    """The sweep directory was made with another config (the message names the field)."""


@dataclass(frozen=True)
class SweepConfig:
    """The sweep's structure and the size of each unit."""

    vaes: int = 5
    ppos: int = 5
    """Meta-controllers per VAE."""
    cems: int = 10
    """Searches per meta-controller."""
    seed: int = 0
    programs: int = 50_000
    """Dataset size (one dataset for every VAE)."""
    max_tokens: int = 64
    vae_epochs: int = 10
    vae_warmup_steps: int = 2000
    """The VAE's learning-rate warm-up (TrainConfig's default): a short one stalls some seeds."""
    vae_min_program_acc: float = 0.95
    """The VAE floor: a VAE whose whole-program accuracy on the validation split is below it
    after ``vae_epochs`` is trained again from a fresh seed, up to ``vae_retries`` times, and the
    try best on the validation split is kept: a seed that stalls does not recover with more
    epochs. The test split, which decides nothing, gives the reported figures."""
    vae_retries: int = 2
    latent_dim: int = 64
    hidden_dim: int = 128
    ppo_timesteps: int = 20_000
    ppo_n_steps: int = 64
    cem_budget: int = 50_000
    """Program episodes per search (the search's default)."""
    cem_iterations: int = 40
    cem_physics: str = "kinematic"
    """How a search's candidates run (``FitnessConfig.physics``; the search's default). The
    held-out judgement always runs on MuJoCo."""
    train_per_corner: int = 64
    heldout_per_corner: int = 250
    goal: str = "random"
    """``random``: one corner drawn per search (the reference); ``all``: every corner at once."""

    def __post_init__(self) -> None:
        for name in (
            "vaes",
            "ppos",
            "cems",
            "programs",
            "vae_epochs",
            "ppo_timesteps",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("seed", "vae_retries"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.goal not in ("random", "all"):
            raise ValueError(f"goal must be 'random' or 'all', got {self.goal!r}")
        if self.cem_physics not in ("kinematic", "mujoco"):
            raise ValueError(f"cem_physics must be kinematic or mujoco, got {self.cem_physics!r}")


PRESETS: dict[str, SweepConfig] = {
    # 2 x 2 x 2 at tiny sizes: the whole path in about a minute on 2 cores (the tests use it).
    "quick": SweepConfig(
        vaes=2,
        ppos=2,
        cems=2,
        programs=300,
        max_tokens=24,
        vae_epochs=1,
        vae_warmup_steps=200,
        vae_min_program_acc=0.0,
        vae_retries=0,
        latent_dim=8,
        hidden_dim=32,
        ppo_timesteps=64,
        ppo_n_steps=8,
        cem_budget=150,
        cem_iterations=2,
        train_per_corner=2,
        heldout_per_corner=5,
    ),
    # The reference's 5 x 5 x 10 structure at the search's default sizes.
    "full": SweepConfig(),
}


@dataclass(frozen=True)
class Unit:
    id: str
    kind: str  # dataset, vae, ppo, cem
    config: dict[str, Any]
    deps: tuple[str, ...] = ()


def plan(cfg: SweepConfig) -> list[Unit]:
    """Every unit of the sweep, dependencies before dependants."""

    def seed(*path: int) -> int:
        """A unit's seed: independent streams for every unit and sweep seed, < 2**31."""
        return int(np.random.SeedSequence([cfg.seed, *path]).generate_state(1)[0]) % 2**31

    units = [
        Unit(
            "dataset",
            "dataset",
            {"n": cfg.programs, "seed": cfg.seed, "max_tokens": cfg.max_tokens},
        )
    ]
    corners = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
    for i in range(cfg.vaes):
        vae_id = f"vae{i}"
        units.append(
            Unit(
                vae_id,
                "vae",
                {
                    "seed": seed(i, 0xFAE),
                    # k from 1: SeedSequence pads with zeros, so (i, 0xFAE, 0) is (i, 0xFAE)
                    "retry_seeds": [seed(i, 0xFAE, k) for k in range(1, cfg.vae_retries + 1)],
                    "epochs": cfg.vae_epochs,
                    "warmup_steps": cfg.vae_warmup_steps,
                    "min_program_acc": cfg.vae_min_program_acc,
                    "latent_dim": cfg.latent_dim,
                    "hidden_dim": cfg.hidden_dim,
                    "max_tokens": cfg.max_tokens,
                },
                ("dataset",),
            )
        )
        for j in range(cfg.ppos):
            ppo_id = f"{vae_id}/ppo{j}"
            units.append(
                Unit(
                    ppo_id,
                    "ppo",
                    {
                        "seed": seed(i, j, 0x990),
                        "timesteps": cfg.ppo_timesteps,
                        "n_steps": cfg.ppo_n_steps,
                    },
                    (vae_id,),
                )
            )
            for k in range(cfg.cems):
                rng = np.random.default_rng([cfg.seed, i, j, k, 0xC0])
                goals = corners if cfg.goal == "all" else [corners[int(rng.integers(4))]]
                units.append(
                    Unit(
                        f"{ppo_id}/cem{k}",
                        "cem",
                        {
                            "seed": seed(i, j, k, 0xCE4),
                            "goals": [list(g) for g in goals],
                            "budget": cfg.cem_budget,
                            "iterations": cfg.cem_iterations,
                            "physics": cfg.cem_physics,
                            "train_per_corner": cfg.train_per_corner,
                            "heldout_per_corner": cfg.heldout_per_corner,
                        },
                        (vae_id, ppo_id),
                    )
                )
    return units


# --- the driver ----------------------------------------------------------------------------


@dataclass
class SweepSummary:
    done: int
    failed: list[tuple[str, str]]
    skipped: list[str]
    """Units not run because a unit they depend on failed."""
    seconds: float
    lines: list[dict] = field(default_factory=list)


def read_results(path: Path, repair: bool = True) -> list[dict]:
    """The results file's lines. A torn last line (a crash mid-write) is left out and, with
    ``repair``, cut from the file; a damaged line before the last is an error naming it (it is
    not a crash's trace, and cutting there would lose the good lines after it).

    Raises:
        SweepMismatch: a line before the last is not a whole JSON record.
        RecordError: a whole line is not the record its unit's kind writes (the message names
            the line and the field).
    """
    if not path.exists():
        return []
    data = path.read_bytes()
    raws = data.splitlines(keepends=True)
    good, lines = 0, []
    for n, raw in enumerate(raws, start=1):
        try:
            record = json.loads(raw) if raw.endswith(b"\n") else None
        except (json.JSONDecodeError, UnicodeDecodeError):
            record = None
        if not isinstance(record, dict):
            if n < len(raws):
                raise SweepMismatch(f"{path}:{n}: not a results record; fix or remove that line")
            break  # the torn last line
        check_record(record, f"{path}:{n}")
        lines.append(record)
        good += len(raw)
    if repair and good != len(data):
        with path.open("r+b") as f:
            f.truncate(good)
    return lines


def _append(path: Path, record: dict) -> None:
    line = (json.dumps(record) + "\n").encode()
    with path.open("ab") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def check_sweep_dir(out: Path) -> None:
    """Refuses a sweep folder that the sweep cannot write into, before any work: a file where its
    ``units`` folder goes, a folder where one of its files goes.

    Raises:
        SweepMismatch: naming the path.
    """
    if out.exists() and not out.is_dir():
        raise SweepMismatch(f"{out}: exists and is not a directory")
    units = out / "units"
    if units.exists() and not units.is_dir():
        raise SweepMismatch(f"{units}: is a file, where the sweep keeps its units' files")
    files = (RESULTS, SWEEP, "table.md", "table.csv", "vae_losses.png", "cem_curves.png")
    for name in (*files, "trajectories.png", "ppo_quiver.png"):
        if (out / name).is_dir():
            raise SweepMismatch(f"{out / name}: is a directory, where the sweep writes a file")


def _check_sweep_file(out: Path, cfg: SweepConfig) -> bool:
    """Refuses a folder made by another sweep config; True when sweep.json is still to write."""
    path = out / SWEEP
    ours = {"schema_version": SCHEMA_VERSION, "config": asdict(cfg)}
    if path.exists():
        try:
            saved = json.loads(path.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise SweepMismatch(f"{path}: not a sweep file ({e})") from None
        theirs = saved.get("config") if isinstance(saved, dict) else None
        if not isinstance(theirs, dict):
            raise SweepMismatch(f"{path}: not a sweep file (no config)")
        for key in sorted(set(theirs) | set(ours["config"])):
            if theirs.get(key) != ours["config"].get(key):
                raise SweepMismatch(
                    f"{out}: made with {key}={theirs.get(key)!r}, this command asks for "
                    f"{key}={ours['config'].get(key)!r}; use another --out"
                )
        return False
    if out.is_dir() and any(out.iterdir()):
        raise SweepMismatch(
            f"{out}: exists and is not a sweep directory (no {SWEEP}); use another --out"
        )
    return True


def _write_sweep_file(out: Path, cfg: SweepConfig) -> None:
    out.mkdir(parents=True, exist_ok=True)
    ours = {"schema_version": SCHEMA_VERSION, "config": asdict(cfg)}
    write_text(out / SWEEP, json.dumps(ours, indent=1) + "\n")


BACKENDS = ("local", "ray")
STAGES = ("dataset", "vae", "ppo", "cem")


RAY_CONNECT_TIMEOUT = "LEAPS_MJ_RAY_CONNECT_TIMEOUT"
"""Environment variable: seconds to wait for a Ray cluster to answer (60 by default): Ray itself
retries an address that does not answer forever."""


def _join(ray, address: str, kwargs: dict[str, Any]) -> None:
    """``ray.init(address=...)`` within the connection timeout, or one error.

    Raises:
        UserError: The address does not parse, nothing listens there, or what listens does not
            answer as a Ray cluster within the timeout.
    """
    import socket
    import threading

    timeout = float(os.environ.get(RAY_CONNECT_TIMEOUT, "60"))
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise UserError(f"Ray cluster at {address!r}: expected HOST:PORT")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as e:
        reason = e.strerror or str(e) or type(e).__name__
        raise UserError(f"Ray cluster at {address}: cannot connect ({reason})") from None
    done, failed = threading.Event(), []

    def init() -> None:  # in a thread of its own: a Ray that never answers is left behind
        try:
            ray.init(address=address, **kwargs)
        except Exception as e:  # noqa: BLE001 - reported below, in the caller's thread
            failed.append(e)
        done.set()

    threading.Thread(target=init, daemon=True).start()
    if not done.wait(timeout):
        raise UserError(f"Ray cluster at {address}: no answer as a Ray cluster in {timeout:g} s")
    if failed:
        raise UserError(f"Ray cluster at {address}: cannot join it ({failed[0]})") from None


class _RayPool:
    """The same ``run_unit`` as a Ray task (one CPU each); ``submit`` gives concurrent.futures
    futures, so the driver loop is the backend's only contact. ``address``: join a running
    cluster; else a local instance with ``workers`` CPUs is started (and stopped after)."""

    def __init__(self, workers: int, address: str | None):
        import ray

        env = {k: os.environ[k] for k in (FAIL_UNITS,) if k in os.environ}
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            kwargs: dict[str, Any] = {"runtime_env": {"env_vars": env}, "log_to_driver": False}
            if address:
                _join(ray, address, kwargs)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, **kwargs)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_unit)

    def submit(self, fn, *args) -> Future:
        assert fn is run_unit
        return self._remote.remote(*args).future()

    def __enter__(self) -> _RayPool:
        return self

    def __exit__(self, *exc) -> None:
        if self._started:
            self._ray.shutdown()


class _LocalPool(ProcessPoolExecutor):
    """Spawned processes (no torch state shared with the driver) that Ctrl-C does not reach:
    the driver alone answers it (exit 130, one line) and ends them, so that no worker prints a
    traceback of its own and none is left for the interpreter's exit to wait on."""

    def __init__(self, workers: int) -> None:
        super().__init__(max_workers=workers, mp_context=get_context("spawn"))

    def submit(self, fn, /, *args, **kwargs) -> Future:
        # Workers start inside submit. A process started with SIGINT blocked keeps it blocked
        # (the mask is inherited), from its first import on; the driver's Ctrl-C, if one comes
        # meanwhile, waits until the mask is lifted.
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            return super().submit(fn, *args, **kwargs)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            return super().__exit__(exc_type, exc, tb)
        end_workers(self)  # unwinding (Ctrl-C, an error): the sweep resumes their units
        return False


def _executor(backend: str, workers: int, address: str | None = None):
    """The one place the backend is chosen: a local pool of spawned processes, or Ray."""
    if backend == "ray":
        return _RayPool(workers, address)
    return _LocalPool(workers)


def _inputs(out: Path, unit: Unit) -> dict[str, bytes]:
    files = {}
    for dep in unit.deps:
        folder = out / "units" / dep
        prefix = "dataset/" if dep == "dataset" else ""
        files.update(files_of(folder, prefix))
    return files


def run_sweep(
    out: Path,
    cfg: SweepConfig,
    workers: int = 1,
    on_change: Callable[[int, int, int, int], None] | None = None,
    backend: str = "local",
    address: str | None = None,
) -> SweepSummary:
    """Runs (or resumes) the sweep into ``out``; ``on_change(done, running, failed, total)``.

    ``workers`` units run at once (each on one core); with ``backend="ray"`` and ``address``,
    on a cluster, whose workers send results and files back: only this process writes ``out``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    t0 = time.perf_counter()
    check_sweep_dir(out)
    new = _check_sweep_file(out, cfg)
    results_path = out / RESULTS
    lines = read_results(results_path)
    ok = {r["unit"] for r in lines if r["status"] == "ok"}
    units = plan(cfg)
    # Stage by stage (every VAE before any meta-controller, ...): a sweep that spans sittings
    # soon needs no dataset or VAE files again, and the chain's longest units start first.
    staged = sorted(units, key=lambda u: STAGES.index(u.kind))
    by_id = {u.id: u for u in units}
    failed: dict[str, str] = {}
    running: dict[Future, Unit] = {}

    def report() -> None:
        if on_change is not None:
            on_change(len(ok & set(by_id)), len(running), len(failed), len(units))

    report()
    pool = _executor(backend, max(1, workers), address)
    if new:  # once the backend is up: a sweep that could not start leaves nothing behind
        _write_sweep_file(out, cfg)
    try:
        while True:
            blocked = {u.id for u in units if any(d in failed for d in u.deps)}
            ready = [
                u
                for u in staged
                if u.id not in ok
                and u.id not in failed
                and u.id not in blocked
                and u not in running.values()
                and all(d in ok for d in u.deps)
            ]
            for u in ready[: max(0, max(1, workers) - len(running))]:
                running[pool.submit(run_unit, u.kind, u.config, _inputs(out, u), u.id)] = u
            report()
            if not running:
                break
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            broken = False
            for fut in finished:
                u = running.pop(fut)
                record = {"unit": u.id, "kind": u.kind, "config": u.config, "deps": list(u.deps)}
                try:
                    res = fut.result()
                except BrokenProcessPool as e:  # a worker died (OOM, a signal): not this unit's
                    record |= {"status": "failed", "error": f"worker died: {e}"}
                    failed[u.id] = f"worker died: {e}"
                    broken = True
                except Exception as e:  # noqa: BLE001 - a failing unit is recorded, the rest go on
                    tb = traceback.format_exception(e)
                    record |= {"status": "failed", "error": "".join(tb)[-2000:]}
                    failed[u.id] = str(e) or type(e).__name__
                else:
                    folder = out / "units" / u.id
                    folder.mkdir(parents=True, exist_ok=True)
                    for name, data in res["files"].items():
                        tmp = folder / f".{name}.tmp"
                        tmp.write_bytes(data)
                        os.replace(tmp, folder / name)
                    record |= {
                        "status": "ok",
                        "wall_seconds": res.get("wall_seconds"),
                        "host": res.get("host"),
                        "outputs": res["outputs"],
                    }
                    ok.add(u.id)
                _append(results_path, record)
            if broken:  # a broken local pool takes no more work: start a fresh one
                pool.shutdown(wait=False, cancel_futures=True)
                pool = _executor(backend, max(1, workers), address)
                broken = False
            report()
    except BaseException as e:
        pool.__exit__(type(e), e, e.__traceback__)
        raise
    pool.__exit__(None, None, None)
    blocked = [u.id for u in units if u.id not in ok and u.id not in failed]
    return SweepSummary(
        done=len(ok & set(by_id)),
        failed=sorted(failed.items()),
        skipped=blocked,
        seconds=time.perf_counter() - t0,
        lines=read_results(results_path),
    )
