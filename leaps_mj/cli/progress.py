"""Progress on stderr: bars for the long commands, fed by the stages' callbacks."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


class _NoBar:
    """What a bar's users call when the bar is off."""

    n = 0

    def update(self, n: int = 1) -> None:
        pass

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def set_description(self, text: str) -> None:
        pass

    def refresh(self) -> None:
        pass

    def close(self) -> None:
        pass


def make_bar(total: int | None, desc: str, unit: str, enabled: bool, **kwargs: Any):
    """A tqdm bar on stderr, or one that draws nothing."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, **kwargs)


class _EpisodeBar:
    """A bar over a budget of program episodes, moved by ``episodes(best, used)`` calls."""

    def __init__(self, bar, budget: int):
        self.bar, self.budget = bar, budget

    def episodes(self, best: float, used: int) -> None:
        self.bar.update(min(used, self.budget) - self.bar.n)
        self.bar.set_postfix(best=f"{best:.2f}")


@contextmanager
def bar(budget: int, desc: str, enabled: bool, **kwargs: Any) -> Iterator[_EpisodeBar]:
    """A bar over ``budget`` program episodes (``tune``), closed when the block ends."""
    b = make_bar(budget, desc, "ep", enabled, **kwargs)
    try:
        yield _EpisodeBar(b, budget)
    finally:
        b.close()


class SearchProgress:
    """A search's bar: CEM's iterations (a baseline's episodes), then the first tuning and the
    refinement's rounds. ``search --from`` runs no method to count: without a bar (or with
    ``--no-progress``) the refinement prints a line a round instead."""

    def __init__(self, cfg, enabled: bool):
        self.cfg = cfg
        method = cfg.method
        self.method = method
        self.bar = None
        if enabled and method != "program":
            if method == "cem":
                self.bar = make_bar(cfg.cem.iterations, "cem", "it", True)
            else:
                self.bar = make_bar(cfg.episode_budget, method, "ep", True)

    def __enter__(self) -> SearchProgress:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self.bar is not None and exc_type is None:
            self.bar.close()  # on an error the command's boundary ends every bar

    def on_iteration(self, rec) -> None:
        if self.bar is not None:
            self.bar.update(1 if self.method == "cem" else rec.evaluations - self.bar.n)
            self.bar.set_postfix(best=f"{rec.best_fitness:.2f}", restart=rec.restart)

    def on_tune(self, best: float, used: int) -> None:
        if self.bar is not None:
            self.bar.set_description("tune")
            self.bar.set_postfix(best=f"{best:.2f}", episodes=used)

    def on_refine(self, rec) -> None:
        r = self.cfg.refine
        if self.bar is not None:
            start = f"start {rec.origin + 1}/{r.programs} " if r.programs > 1 else ""
            self.bar.set_description(
                f"refine {start}{rec.round + 1}/{r.rounds} chain {rec.chain + 1}"
            )
            self.bar.set_postfix(best=f"{rec.best:.2f}", candidates=rec.candidates)
        else:
            print(
                f"# refine start {rec.origin + 1}, round {rec.round + 1} (chain {rec.chain + 1}): "
                f"{rec.candidates} candidates, fitness "
                f"{rec.best:.2f}{'' if rec.accepted else ' (no better: stop)'}",
                file=sys.stderr,
            )
