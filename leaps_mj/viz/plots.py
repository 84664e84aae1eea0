"""Figures from recorded results: CEM curves, meta-controller training, final poses."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from leaps_mj.sim.geometry import Layout  # noqa: E402


def _save(fig, path: str | Path) -> Path:
    """Saves atomically (temp file, then rename): a figure is whole or absent."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    try:
        fig.savefig(tmp, dpi=120, bbox_inches="tight")
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    os.replace(tmp, path)
    return path


def cem_curve(iterations: Sequence[dict], path: str | Path, title: str = "CEM") -> Path:
    """Best-so-far, iteration best and elite-mean fitness against program evaluations."""
    ev = np.array([i["evaluations"] for i in iterations])
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(ev, [i["best_fitness"] for i in iterations], lw=2, label="best so far")
    ax.plot(ev, [i["iteration_best"] for i in iterations], lw=1, alpha=0.7, label="iteration best")
    ax.plot(ev, [i["elite_mean"] for i in iterations], lw=1, alpha=0.7, label="elite mean")
    for k in sorted({i["restart"] for i in iterations})[1:]:
        first = next(i for i in iterations if i["restart"] == k)
        ax.axvline(first["evaluations"], color="grey", ls=":", lw=1)
    ax.set_xlabel("program episodes (evaluations)")
    ax.set_ylabel("fitness on the training starts")
    ax.set_title(title + "  (dotted: restarts)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def training_curve(curve: Sequence[dict], path: str | Path, title: str = "PPO") -> Path:
    """Mean return and success rate per rollout against timesteps."""
    t = [c["timesteps"] for c in curve]
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.plot(t, [c["return"] for c in curve], color="C0", label="return")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("mean episode return", color="C0")
    ax2 = ax.twinx()
    ax2.plot(t, [100 * c["success"] for c in curve], color="C1", label="success")
    ax2.set_ylabel("success (%)", color="C1")
    ax2.set_ylim(0, 100)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _arena(ax, layout: Layout, goal_colours: dict | None = None) -> None:
    """Obstacles in grey, goal regions in green (or each in its colour of ``goal_colours``)."""
    for b in layout.obstacles:
        ax.add_patch(plt.Rectangle((b.cx - b.hx, b.cy - b.hy), 2 * b.hx, 2 * b.hy, color="0.4"))
    h = layout.goal_half_size
    for gx, gy in layout.goals:
        colour = (goal_colours or {}).get((gx, gy), "C2")
        ax.add_patch(plt.Rectangle((gx - h, gy - h), 2 * h, 2 * h, color=colour, alpha=0.3))
    ax.set_xlim(layout.xmin, layout.xmax)
    ax.set_ylim(layout.ymin, layout.ymax)
    ax.set_aspect("equal")


def final_poses(
    finals: np.ndarray, success: np.ndarray, layout: Layout, path: str | Path, title: str = ""
) -> Path:
    """Quiver plot of final positions and headings (green: reached the goal, red: did not)."""
    finals = np.asarray(finals, float).reshape(-1, 3)
    success = np.asarray(success, bool)
    fig, ax = plt.subplots(figsize=(4.8, 4.8))
    _arena(ax, layout)
    for ok, color, label in ((True, "C2", "goal"), (False, "C3", "missed")):
        f = finals[success == ok]
        if len(f):
            ax.quiver(
                f[:, 0],
                f[:, 1],
                np.cos(f[:, 2]),
                np.sin(f[:, 2]),
                color=color,
                scale=30,
                width=0.004,
                label=f"{label} ({len(f)})",
            )
    if len(finals):
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.05), ncol=2, fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def trajectories(
    panels: Sequence[tuple[str, Sequence[dict]]], layout: Layout, path: str | Path
) -> Path:
    """One arena per panel, each episode's path drawn to its goal (solid: reached it, dashed:
    missed), start marked with a dot and final heading with an arrow.

    Args:
        panels: (title, episodes); an episode is ``{"poses": (n, 3), "goal": (gx, gy),
            "success": bool}``.
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.8), squeeze=False)
    colours = {g: f"C{i}" for i, g in enumerate(layout.goals)}
    for ax, (title, episodes) in zip(axes[0], panels, strict=True):
        _arena(ax, layout, colours)  # each goal region in its episodes' colour
        for ep in episodes:
            poses = np.asarray(ep["poses"], float).reshape(-1, 3)
            colour = colours.get(tuple(ep["goal"]), "k")
            style = "-" if ep["success"] else "--"
            ax.plot(poses[:, 0], poses[:, 1], style, color=colour, lw=1.4)
            ax.plot(*poses[0, :2], "o", color=colour, ms=4)
            x, y, th = poses[-1]
            ax.annotate(
                "",
                xy=(x + 0.04 * np.cos(th), y + 0.04 * np.sin(th)),
                xytext=(x, y),
                arrowprops={"arrowstyle": "->", "color": colour},
            )
        ax.set_title(title, fontsize=9)
    handles = [
        plt.Line2D([], [], color="k", ls="-", label="reached the goal"),
        plt.Line2D([], [], color="k", ls="--", label="missed"),
    ]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False)
    return _save(fig, path)


def vae_losses(histories: dict[str, Sequence[dict]], path: str | Path) -> Path:
    """Per VAE, the training losses by epoch: total, token, param and KL (one panel each)."""
    parts = ("loss/total", "loss/token", "loss/param", "loss/kl")
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.2))
    for name, history in sorted(histories.items()):
        epochs = [h["epoch"] for h in history]
        for ax, part in zip(axes, parts, strict=True):
            ax.plot(epochs, [h[part] for h in history], marker="o", ms=3, label=name)
    for ax, part in zip(axes, parts, strict=True):
        ax.set_title(part, fontsize=9)
        ax.set_xlabel("epoch")
    axes[0].legend(fontsize=7)
    return _save(fig, path)


def cem_curves(curves: dict[str, Sequence[dict]], path: str | Path) -> Path:
    """Every search's best-so-far fitness against program episodes (thin lines), and the mean
    over searches by iteration with a 95% confidence interval."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.6))
    # One colour per VAE (a unit id's first part, e.g. vae2 of vae2/ppo1/cem7); many curves are
    # drawn thin and translucent so that the bundle shows where they go.
    groups = list(dict.fromkeys(name.split("/")[0] for name in curves))
    many = len(curves) > 20
    for name, curve in curves.items():
        g = groups.index(name.split("/")[0])
        left.plot(
            [c["evaluations"] for c in curve],
            [c["best_fitness"] for c in curve],
            lw=0.6 if many else 0.8,
            alpha=0.35 if many else 1.0,
            color=f"C{g % 10}" if len(groups) > 1 else None,
        )
    if 1 < len(groups) <= 10:
        for g, name in enumerate(groups):
            left.plot([], [], color=f"C{g}", label=name)
        left.legend(fontsize=7, loc="lower right")
    left.set_xlabel("program episodes")
    left.set_ylabel("best fitness so far")
    left.set_title(f"{len(curves)} searches", fontsize=9)
    n = max((len(c) for c in curves.values()), default=0)
    if n:
        # A search that stopped early keeps its last best for the later iterations.
        best = np.array(
            [[c[min(i, len(c) - 1)]["best_fitness"] for i in range(n)] for c in curves.values()]
        )
        mean = best.mean(0)
        half = 1.96 * best.std(0, ddof=1) / np.sqrt(len(best)) if len(best) > 1 else 0 * mean
        it = np.arange(1, n + 1)
        right.plot(it, mean, color="C0")
        right.fill_between(it, mean - half, mean + half, color="C0", alpha=0.25, label="95% CI")
        right.legend(fontsize=8)
    right.set_xlabel("iteration")
    right.set_title("best fitness, mean over searches", fontsize=9)
    return _save(fig, path)


def generalisation(
    results: Sequence,
    path: str | Path,
    baseline: str | None = None,
    title: str = "a program found on the corners, tested on ...",
) -> Path:
    """One panel per case: its first test layout, the program's path (blue) and the baseline's
    (orange) from the same start; the title gives both success rates over the whole case."""
    fig, axes = plt.subplots(1, len(results), figsize=(3.6 * len(results), 3.9), squeeze=False)
    for ax, r in zip(axes[0], results, strict=True):
        ex = r.example
        layout = ex["arena"].layout
        _arena(ax, layout, {g: "C2" for g in layout.goals})
        if tuple(ex["goal"]) not in layout.goals:  # a free goal: its own region
            h = layout.goal_half_size
            gx, gy = ex["goal"]
            ax.add_patch(plt.Rectangle((gx - h, gy - h), 2 * h, 2 * h, color="C2", alpha=0.5))
        for key, colour in (("program", "C0"), ("baseline", "C1")):
            if ex.get(key) is None:
                continue
            poses = np.asarray(ex[key], float).reshape(-1, 3)
            ok = ex["ok"] if key == "program" else ex["baseline_ok"]
            ax.plot(poses[:, 0], poses[:, 1], "-" if ok else "--", color=colour, lw=1.4)
            ax.plot(*poses[0, :2], "o", color="k", ms=4)
        head = f"{r.name}: program {100 * r.program.success_rate:.0f}%"
        if r.baseline is not None:
            head += f", PPO {100 * r.baseline.success_rate:.0f}%"
        ax.set_title(head, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    handles = [plt.Line2D([], [], color="C0", label="program")]
    if baseline is not None:
        handles.append(plt.Line2D([], [], color="C1", label=f"PPO ({baseline})"))
    handles.append(plt.Line2D([], [], color="k", ls="--", label="missed"))
    fig.suptitle(title, fontsize=10)
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=8, frameon=False)
    return _save(fig, path)


def case_gallery(cases: dict[str, Sequence], path: str | Path) -> Path:
    """A row per generalisation case, a column per example episode: its layout, start (dot and
    heading) and goal region (green)."""
    names = list(cases)
    cols = max(len(v) for v in cases.values())
    fig, axes = plt.subplots(
        len(names), cols, figsize=(2.4 * cols, 2.3 * len(names)), squeeze=False
    )
    for row, name in zip(axes, names, strict=True):
        for k, ax in enumerate(row):
            ax.set_xticks([])
            ax.set_yticks([])
            if k >= len(cases[name]):
                ax.axis("off")
                continue
            e = cases[name][k]
            layout = e.arena.layout
            _arena(ax, layout, {g: "0.85" for g in layout.goals})
            h = layout.goal_half_size
            gx, gy = e.goal
            ax.add_patch(plt.Rectangle((gx - h, gy - h), 2 * h, 2 * h, color="C2", alpha=0.6))
            x, y, th = e.start
            ax.plot(x, y, "o", color="C0", ms=4)
            ax.annotate(
                "",
                xy=(x + 0.08 * np.cos(th), y + 0.08 * np.sin(th)),
                xytext=(x, y),
                arrowprops={"arrowstyle": "->", "color": "C0"},
            )
        row[0].set_ylabel(name, fontsize=10)
    return _save(fig, path)
