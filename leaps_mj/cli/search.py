"""Commands that find programs: ``search``, ``tune`` and ``baseline``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from leaps_mj.cli.args import (
    UsageError,
    add_arena,
    arena_file,
    check_out,
    command_corners,
    corners_only,
    count,
    float_in,
    goals_text,
    int_in,
    out_file,
    positive,
    read_program,
    refuse_given,
    seed_value,
    workers_value,
)
from leaps_mj.cli.programs import MODES_HELP
from leaps_mj.dsl.printer import to_text
from leaps_mj.sim.cases import TRAIN_ON

REFINE_ROUNDS, REFINE_CHAINS, REFINE_PROGRAMS, REFINE_TUNE = 5, 2, 6, 200_000
"""RefineConfig's defaults (a test holds them equal; the parser does not import the search)."""
TUNE_BUDGET = 10_000_000
"""leaps_mj.search.tune.DEFAULT_BUDGET (a test holds them equal)."""
RENAMED = {"--starts": "--programs", "--polish-evals": "--tune-first"}
"""Options of ``search`` and ``baseline`` under their old names."""

BASELINES = ("random", "hill-climb", "cem-prior", "ppo-neural")

# search's options that shape CEM or what it decodes: refused with --from
_CEM_ONLY = ("vae", "ppo", "no_ppo", "budget", "iterations", "population", "sigma", "restarts")
_CEM_ONLY += ("no_while",)
_REFINE_ONLY = ("--chains", "--programs", "--tune")
"""search's options that shape the refinement: refused with --refine 0."""
_PROGRAM_BASELINES = ("--vae", "--mode", "--budget", "--iterations", "--population", "--sigma")
_PROGRAM_BASELINES += ("--restarts", "--tune-first", "--no-while", "--train-per-corner")
_PROGRAM_BASELINES += ("--physics", "--workers", "--no-video")
"""baseline's options that shape a program search: refused with ppo-neural."""
_NEURAL_ONLY = ("--env-steps", "--policy")


def add_cem_sizes(p: argparse.ArgumentParser) -> None:
    """CEM's iterations and population, and the training starts a corner it scores on."""
    p.add_argument(
        "--iterations", type=int_in(1, 100_000), default=None, help="CEM iterations (default 40)"
    )
    p.add_argument(
        "--population", type=int_in(2, 100_000), default=None, help="CEM population (default 64)"
    )
    p.add_argument(
        "--train-per-corner",
        type=int_in(1, 100_000),
        default=None,
        help="training starts a corner for the method (default 64)",
    )


def _add_search_args(p: argparse.ArgumentParser, baseline: bool = False) -> None:
    p.add_argument("--vae", default=None, metavar="CKPT", help="VAE checkpoint (default: shipped)")
    if not baseline:
        g = p.add_mutually_exclusive_group()
        g.add_argument(
            "--ppo",
            default=None,
            metavar="RUN|ZIP",
            help="meta-controller CEM starts from (default: the shipped one)",
        )
        g.add_argument("--no-ppo", action="store_true", help="start CEM at the prior's mean")
    p.add_argument(
        "--goal",
        type=goals_text,
        required=True,
        metavar="X,Y|all",
        help="a goal corner, or all four: one program for all of them",
    )
    add_arena(p)
    if not baseline:
        p.add_argument(
            "--train-on",
            choices=TRAIN_ON,
            default="corners",
            help="training episodes: the arena's corners (default), every generalisation case "
            "in turn (layouts) or one of them alone (see leaps-mj generalise); --goal then "
            "names the corners of the held-out judgement",
        )
    p.add_argument("--seed", type=seed_value, default=0, help="seeds every stage (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--mode", choices=("cyclic", "once"), default="cyclic", help=MODES_HELP)
    p.add_argument(
        "--budget",
        type=positive,
        default=None,
        help="program episodes for the method (default 50000 a corner)",
    )
    add_cem_sizes(p)
    p.add_argument(
        "--sigma",
        type=float_in(0.0, 100.0, lo_open=True),
        default=None,
        help="CEM's fixed sigma around the mean (default 1.0)",
    )
    p.add_argument("--restarts", type=count, default=None, help="CEM restarts (default 3)")
    p.add_argument(
        "--tune-first",
        type=count,
        default=None,
        metavar="EPISODES",
        help="tune the method's best program's numbers before anything else (CMA-ES, this many "
        "program episodes; default 0: off)",
    )
    p.add_argument(
        "--no-while", action="store_true", help="decode IF/ELSE control laws only (no WHILE)"
    )
    p.add_argument(
        "--heldout-per-corner",
        type=int_in(0, 100_000),
        default=250,
        help="unseen starts a corner the found program is judged on (default 250; 0: none)",
    )
    p.add_argument(
        "--physics",
        choices=("kinematic", "mujoco"),
        default="kinematic",
        help="how candidates run: the arena's substep rules in closed form, compiled "
        "(kinematic, the default; hundreds of times faster) or MuJoCo; the best program and "
        "the held-out judgement always run on MuJoCo",
    )
    p.add_argument(
        "--workers", type=workers_value, default=0, help="processes (default: one per core)"
    )
    p.add_argument("--no-video", action="store_true", help="skip best.mp4 and best.rrd")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_search(p: argparse.ArgumentParser) -> None:
    _add_search_args(p)
    p.add_argument(
        "--refine",
        type=int_in(0, 100),
        default=REFINE_ROUNDS,
        metavar="ROUNDS",
        help="after CEM, prune each program and add up to ROUNDS rules listed in program "
        f"space (default {REFINE_ROUNDS}; 0: CEM alone)",
    )
    p.add_argument(
        "--chains",
        type=int_in(1, 16),
        default=None,
        help=f"the first round's best structures each refined on (default {REFINE_CHAINS})",
    )
    p.add_argument(
        "--programs",
        type=int_in(1, 16),
        default=None,
        help="programs refined, two at a time on two cores: CEM's best and the best of "
        "PROGRAMS-1 more first-iteration populations; the fittest on 1,024 training starts a "
        f"corner is kept (default {REFINE_PROGRAMS}; 1 with --from)",
    )
    p.add_argument(
        "--from",
        dest="from_program",
        default=None,
        metavar="PROG",
        help="start from this program file instead of CEM (no VAE or meta-controller is "
        "loaded): pruned, refined and tuned as CEM's best would be; with --refine 0 only "
        "judged; tune a hand-written sketch first (leaps-mj tune)",
    )
    p.add_argument(
        "--tune",
        type=int_in(0, 100_000_000),
        default=None,
        metavar="EPISODES",
        help="program episodes a corner for tuning the two fittest refined programs on the "
        f"1,024 starts a corner they are chosen on (CMA-ES, success first; default "
        f"{REFINE_TUNE}; 0: no tuning, and the choice is by the search's own fitness)",
    )


def _add_baseline(p: argparse.ArgumentParser) -> None:
    p.add_argument("name", choices=BASELINES, help="the baseline")
    _add_search_args(p, baseline=True)
    p.add_argument(
        "--env-steps",
        type=positive,
        default=None,
        help="ppo-neural: primitives to train on (default 300000)",
    )
    p.add_argument(
        "--policy", default=None, metavar="ZIP", help="ppo-neural: judge this policy, no training"
    )


def _search(args: argparse.Namespace) -> int:
    if args.refine == 0:
        refuse_given(args, _REFINE_ONLY, "the refinement (--refine 0 turns it off)")
    if args.from_program is not None:
        return _find(args, method="program", use_ppo=False)
    return _find(args, method="cem", use_ppo=not args.no_ppo)


def _baseline(args: argparse.Namespace) -> int:
    if args.name == "ppo-neural":
        refuse_given(
            args, _PROGRAM_BASELINES, "the program baselines (random, hill-climb, cem-prior)"
        )
        if args.policy is not None:
            refuse_given(args, ("--env-steps",), "training (--policy judges a trained policy)")
        return _neural_baseline(args)
    refuse_given(args, _NEURAL_ONLY, "baseline ppo-neural")
    args.ppo, args.from_program = None, None
    return _find(args, method="cem" if args.name == "cem-prior" else args.name, use_ppo=False)


def _search_config(args: argparse.Namespace, method: str, from_program: str | None = None):
    from dataclasses import replace

    from leaps_mj.search.cem import CEMConfig
    from leaps_mj.search.fitness import FitnessConfig
    from leaps_mj.search.refine import RefineConfig
    from leaps_mj.search.search import SearchConfig
    from leaps_mj.search.tuning import TuneConfig

    goals = command_corners(args)
    if args.arena is not None:
        corners_only(args, "--arena")
    cem_over = {
        "iterations": args.iterations,
        "population": args.population,
        "sigma": args.sigma,
        "restarts": args.restarts,
        "no_while": args.no_while or None,
    }
    tune = getattr(args, "tune", None)  # baselines have no refinement to tune
    tune = REFINE_TUNE if tune is None else tune
    try:
        fit = FitnessConfig(
            mode=args.mode,
            seed=args.seed,
            train_on=getattr(args, "train_on", "corners"),
            physics=args.physics,
        )
        if args.train_per_corner is not None:
            fit = replace(fit, per_corner=args.train_per_corner)
        refine = RefineConfig(
            rounds=getattr(args, "refine", 0),  # baselines are compared with CEM at its budget
            chains=getattr(args, "chains", None) or REFINE_CHAINS,
            programs=_programs(args, method),
        )
        refine = replace(refine, choice_tuning=replace(refine.choice_tuning, evals=tune))
        if not tune:  # no tuning: the choice is by the search's own fitness
            refine = replace(refine, choose_success_bonus=fit.success_bonus)
        return SearchConfig(
            goals=goals,
            seed=args.seed,
            cem=CEMConfig(**{k: v for k, v in cem_over.items() if v is not None}),
            tune_first=TuneConfig(evals=args.tune_first or 0),
            refine=refine,
            fitness=fit,
            method=method,
            budget=args.budget,
            heldout_per_corner=args.heldout_per_corner,
            workers=args.workers,
            arena=args.arena,
            from_program=from_program,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj {args.command}: {e}") from e


def _programs(args: argparse.Namespace, method: str) -> int:
    """Programs the refinement refines: ``--programs``, by default REFINE_PROGRAMS, or the one
    program of ``--from`` (more is refused: there are no first-iteration bests to add)."""
    programs = getattr(args, "programs", None)
    if method != "program":
        return REFINE_PROGRAMS if programs is None else programs
    if programs not in (None, 1):
        raise UsageError(
            f"leaps-mj {args.command}: --programs {programs}: --from refines the one program "
            "it names (--programs goes with CEM)"
        )
    return 1


def _find(args: argparse.Namespace, method: str, use_ppo: bool) -> int:
    """``search`` and the program baselines: the search, its files, its summary."""
    from leaps_mj.cli.progress import SearchProgress
    from leaps_mj.errors import CheckpointError
    from leaps_mj.experiments.outputs import search_files, write_search
    from leaps_mj.search.search import run_search
    from leaps_mj.viz.text import search_lines

    out = Path(args.out)
    check_out(out, search_files(not args.no_video, args.arena is not None, method != "program"))
    from_program = None
    if method == "program":
        for name in _CEM_ONLY:
            value = getattr(args, name)
            if value is not None and value is not False:  # 0 is given (--restarts 0)
                flag = "--" + name.replace("_", "-")
                raise UsageError(
                    f"leaps-mj search: {flag} goes with CEM; --from starts from a program"
                )
        from_program = to_text(read_program(args.from_program))
    cfg = _search_config(args, method, from_program)
    vae = vae_path = mc = mc_path = None
    if method != "program":
        from leaps_mj.cli.models import load_vae_arg

        vae, vae_path = load_vae_arg(args.vae)
    if use_ppo:
        from leaps_mj.search.ppo import load_meta_controller, shipped_meta_controller_path

        mc_path = args.ppo or str(shipped_meta_controller_path())
        try:
            mc = load_meta_controller(args.ppo, vae)
        except CheckpointError as e:
            raise UsageError(f"leaps-mj search: --ppo: {e}") from e
        trained_in = mc.card["config"]["env"]["mode"]
        if trained_in != args.mode:
            print(
                f"# note: the meta-controller was trained in {trained_in} mode, the search "
                f"runs in {args.mode} mode",
                file=sys.stderr,
            )
    sources = {"vae": vae_path, "meta_controller": mc_path}
    if method == "program":
        sources["program"] = args.from_program
    with SearchProgress(cfg, enabled=not args.no_progress) as progress:
        result = run_search(
            vae, cfg, mc, progress.on_iteration, progress.on_tune, sources, progress.on_refine
        )
    doc, _ = write_search(out, result, _who(args), video=not args.no_video)
    print("\n".join(search_lines(result, doc, out)))
    return 0


def _who(args: argparse.Namespace) -> str:
    """The command as best.prog's header names it: every option given that shapes the program
    (goal, seed, arena, training and refinement are added from the config)."""
    from leaps_mj.experiments.outputs import shell_word

    who = f"baseline {args.name}" if args.command == "baseline" else args.command
    for flag, value in (
        ("--from", args.from_program),
        ("--vae", args.vae),
        ("--ppo", getattr(args, "ppo", None)),
        ("--budget", args.budget),
        ("--iterations", args.iterations),
        ("--population", args.population),
        ("--sigma", args.sigma),
        ("--restarts", args.restarts),
        ("--tune-first", args.tune_first),
        ("--train-per-corner", args.train_per_corner),
        ("--physics", args.physics if args.physics != "kinematic" else None),
    ):
        if value is not None:
            who += f" {flag} {shell_word(value)}"
    for flag, on in (("--no-ppo", getattr(args, "no_ppo", False)), ("--no-while", args.no_while)):
        if on:
            who += f" {flag}"
    return who


def _neural_baseline(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from leaps_mj.experiments.outputs import write_neural
    from leaps_mj.search.evaluate import EvalConfig
    from leaps_mj.search.neural import (
        TRAINED_FILES,
        NeuralConfig,
        evaluate_policy,
        load_policy,
        neural_result,
        train_neural,
    )
    from leaps_mj.search.search import HELDOUT_OFFSET
    from leaps_mj.viz.text import neural_lines

    out = Path(args.out)
    check_out(out, [] if args.policy else TRAINED_FILES)
    goals = command_corners(args)
    if args.arena is not None and not args.policy:
        raise UsageError(
            "leaps-mj baseline ppo-neural: --arena judges a given --policy; training runs on "
            "the packaged arena"
        )
    try:
        cfg = NeuralConfig(seed=args.seed, goals=goals if len(goals) == 1 else None)
        if args.env_steps is not None:
            cfg = replace(cfg, env_steps=args.env_steps)
        hc = EvalConfig(
            per_corner=max(1, args.heldout_per_corner),
            seed=args.seed + HELDOUT_OFFSET,
            mode="cyclic",
            goals=goals,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj baseline: {e}") from e
    if args.policy:
        model, seconds, curve = load_policy(args.policy), None, []
    else:
        model, seconds, curve = train_neural(cfg, progress=not args.no_progress)
    report = evaluate_policy(model, hc)
    policy = args.policy or str(out / "policy.zip")
    doc = neural_result(cfg, goals, report, policy, seconds, curve, trained=not args.policy)
    write_neural(out, doc, None if args.policy else model, curve)
    print("\n".join(neural_lines(doc, report)))
    return 0


# --- tune -------------------------------------------------------------------------------------


_TUNE_DEFAULTS = {"per_corner": 1024, "mode": "cyclic", "budget": TUNE_BUDGET, "sigma": 0.1}
"""Defaults of tune's options that shape the program: the header names those set otherwise."""


def _add_tune(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", help="program file: the structure to keep, its numbers a first guess")
    p.add_argument("--out", required=True, type=out_file(".prog"), help="the tuned program (.prog)")
    p.add_argument(
        "--goal",
        type=goals_text,
        default="all",
        metavar="X,Y|all",
        help="corners trained on (default all)",
    )
    p.add_argument(
        "--arena",
        default=None,
        metavar="FILE",
        help="with --train-on corners: an arena variant (.json or .toml; docs/task.md)",
    )
    p.add_argument(
        "--train-on",
        choices=TRAIN_ON,
        default="corners",
        help="training episodes, as search draws them: the arena's corners (default), every "
        "generalisation case in turn (layouts) or one of them alone",
    )
    p.add_argument(
        "--per-corner",
        type=int_in(1, 100_000),
        default=_TUNE_DEFAULTS["per_corner"],
        help="training starts a corner (x 4 episodes off the corners; default 1024)",
    )
    p.add_argument("--mode", choices=("cyclic", "once"), default="cyclic", help=MODES_HELP)
    p.add_argument(
        "--budget",
        type=positive,
        default=_TUNE_DEFAULTS["budget"],
        help=f"program episodes the tuning may spend (default {TUNE_BUDGET:,}); checked "
        "between CMA-ES rounds, so the last round may go over by one round",
    )
    p.add_argument(
        "--sigma",
        type=float_in(0.0, 1.0, lo_open=True),
        default=_TUNE_DEFAULTS["sigma"],
        help="CMA-ES's first step, as a fraction of each parameter's range (default 0.1)",
    )
    p.add_argument(
        "--seed", type=seed_value, default=0, help="seeds the training episodes and CMA-ES (0)"
    )
    p.add_argument(
        "--workers", type=workers_value, default=0, help="processes (default: one per core)"
    )
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _tune(args: argparse.Namespace) -> int:
    import json
    from dataclasses import replace

    from leaps_mj.cli.progress import bar
    from leaps_mj.experiments.outputs import tune_header, tune_judge_command, write_tuned
    from leaps_mj.search.tune import TuneProgramConfig, default_fitness, tune_program
    from leaps_mj.search.tuning import TuneConfig, parameter_units
    from leaps_mj.viz.text import tune_lines

    program = read_program(args.file)
    if parameter_units(program).size == 0:
        raise UsageError(f"{args.file}: the program has no parameter to tune")
    out = Path(args.out)
    if out.exists():
        raise UsageError(f"leaps-mj tune: --out {out}: exists; choose another file")
    arena_path, args.arena = args.arena, None
    if arena_path is not None:  # read here so that the header can name the file
        try:
            args.arena = arena_file(arena_path)
        except argparse.ArgumentTypeError as e:
            raise UsageError(f"leaps-mj tune: argument --arena: {e}") from None
    goals = command_corners(args)
    for option, given in (("--arena", args.arena is not None), ("--goal", args.goal != "all")):
        if given:
            corners_only(args, option)
    try:
        fitness = replace(
            default_fitness(),
            per_corner=args.per_corner,
            mode=args.mode,
            train_on=args.train_on,
            seed=args.seed,
        )
        cfg = TuneProgramConfig(
            goals=goals,
            fitness=fitness,
            tuning=TuneConfig(evals=args.budget, sigma=args.sigma),
            workers=args.workers,
            arena=args.arena,
        )
    except ValueError as e:
        raise UsageError(f"leaps-mj tune: {e}") from e
    with bar(cfg.tuning.evals, "tune", enabled=not args.no_progress, unit_scale=True) as b:
        try:
            result = tune_program(program, cfg, b.episodes)
        except ValueError as e:  # a program without numbers
            raise UsageError(f"{args.file}: {e}") from e
    given = {k: getattr(args, k) for k in _TUNE_DEFAULTS if getattr(args, k) != _TUNE_DEFAULTS[k]}
    judge = tune_judge_command(out, cfg, arena_path)
    write_tuned(out, tune_header(args.file, cfg, result, judge, arena_path, given), result.program)
    if args.json:
        print(json.dumps(result.to_json(cfg, args.file)))
        return 0
    print("\n".join(tune_lines(result, cfg, program, judge)))
    print(f"written: {out}", file=sys.stderr)
    return 0


COMMANDS = {
    "search": (
        "find a program: CEM in the shipped VAE's latent space from the shipped "
        "meta-controller, then refinement of six programs in program space, tuning, and the "
        "held-out judgement (--from PROG starts from your program instead of CEM)",
        _add_search,
        _search,
    ),
    "tune": (
        "find a program's numbers by CMA-ES on a search's training episodes (4,096 by "
        "default), its structure kept as written",
        _add_tune,
        _tune,
    ),
    "baseline": (
        "run a baseline (random, hill-climb, cem-prior, ppo-neural) at the search's budget, "
        "judged with the same yardstick",
        _add_baseline,
        _baseline,
    ),
}
