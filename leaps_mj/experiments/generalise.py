"""The generalisation suite: a program and the neural PPO baseline on layouts they never saw."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from leaps_mj.dsl.ast import Program
from leaps_mj.search.evaluate import Summary, score_episode, summarize
from leaps_mj.sim.cases import CASES, Episode, episodes
from leaps_mj.sim.env import ArenaEnv
from leaps_mj.sim.rollout import rollout
from leaps_mj.sim.variants import Variant

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class GeneraliseConfig:
    per_case: int = 250
    """Episodes per case (each with its own layout where the case draws layouts)."""
    seed: int = 0
    """Seeds the cases' test streams (disjoint from every stream a search trains on)."""
    mode: str = "cyclic"
    cases: tuple[str, ...] = tuple(CASES)

    def __post_init__(self) -> None:
        if self.per_case < 1:
            raise ValueError(f"per_case must be >= 1, got {self.per_case}")
        unknown = [c for c in self.cases if c not in CASES]
        if unknown:
            raise ValueError(f"unknown case {unknown[0]!r} (cases: {', '.join(CASES)})")


@dataclass
class CaseResult:
    name: str
    description: str
    program: Summary
    baseline: Summary | None
    example: dict[str, Any] = field(default_factory=dict)
    """The first episode of the case, for the figure: its arena and both paths."""


class EnvCache:
    """One env per arena variant met (the model compiled once, cached by the variant)."""

    def __init__(self):
        self._envs: dict[Variant, ArenaEnv] = {}

    def __call__(self, v: Variant) -> ArenaEnv:
        if v not in self._envs:
            if len(self._envs) > 64:
                self._envs.clear()
            self._envs[v] = ArenaEnv(obs_mode="vector", arena=v.arena())
        return self._envs[v]


def run_case(
    program: Program, baseline, eps: list[Episode], mode: str, envs: EnvCache | None = None
) -> tuple[list, list | None, dict]:
    """Scores the program (and the baseline policy, if any) on the same episodes."""
    from leaps_mj.search.neural import policy_episode

    envs = envs or EnvCache()
    ours, theirs, example = [], [] if baseline is not None else None, {}
    for k, e in enumerate(eps):
        env = envs(e.arena)
        t = rollout(program, env, goal=e.goal, start=e.start, mode=mode)
        ours.append(score_episode(t, e.goal, e.start, env.layout))
        if k == 0:
            example = {"arena": e.arena, "goal": e.goal, "program": t.poses, "ok": t.success}
        if baseline is not None:
            p = policy_episode(baseline, env, e.goal, e.start)
            theirs.append(score_episode(p, e.goal, e.start, env.layout))
            if k == 0:
                example |= {"baseline": p.poses, "baseline_ok": p.success}
    return ours, theirs, example


def run_suite(
    program: Program,
    baseline,
    cfg: GeneraliseConfig,
    on_case: Callable[[str], None] | None = None,
) -> list[CaseResult]:
    """Every case of ``cfg``: the program's and the baseline's summaries on the same episodes."""
    envs, out = EnvCache(), []
    for name in cfg.cases:
        if on_case is not None:
            on_case(name)
        eps = episodes(name, cfg.per_case, cfg.seed)
        ours, theirs, example = run_case(program, baseline, eps, cfg.mode, envs)
        out.append(
            CaseResult(
                name=name,
                description=CASES[name].description,
                program=summarize(ours),
                baseline=summarize(theirs) if theirs is not None else None,
                example=example,
            )
        )
    return out


def suite_json(
    results: list[CaseResult], cfg: GeneraliseConfig, program: str, baseline: str | None
) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "program": program,
        "baseline": baseline,
        "config": asdict(cfg),
        "cases": [
            {
                "case": r.name,
                "description": r.description,
                "program": asdict(r.program),
                "baseline": asdict(r.baseline) if r.baseline is not None else None,
            }
            for r in results
        ],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
