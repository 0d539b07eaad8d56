"""Command line: `python -m exojax {tune,evaluate,cohort,certify}` (cohort: `exojax.cohort.cli`).

Bad input ends with one line on stderr and exit status 2, before any run directory is touched;
an evaluation whose rollout diverged says so and exits 1. tune and evaluate call `exojax.api`.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

from exojax import config as cfg
from exojax.cohort import cli as cohort_cli
from exojax.config.schema import MAX_COUNT
from exojax.optim import swarm
from exojax.runs import command, export
from exojax.runs.args import (
    OneLineParser,
    UsageError,
    config_source,
    int_at_least,
    int_within,
    make_output_folder,
    positive_float,
    positive_int,
)

EXIT_DIVERGED = 1


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="exojax", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    t = sub.add_parser("tune", help="Z-N then APSO/PSO/SPSO/CMA-ES on the multibody model")
    t.add_argument("--config", type=pathlib.Path, help="experiment TOML (experiments/*.toml)")
    t.add_argument("--out", type=pathlib.Path, required=True, help="run directory")
    t.add_argument("--backend", choices=cfg.BACKENDS)
    t.add_argument("--method", choices=swarm.METHODS)
    t.add_argument("--iterations", type=positive_int("--iterations"))
    t.add_argument("--particles", type=positive_int("--particles"))
    t.add_argument(
        "--restarts",
        type=positive_int("--restarts"),
        help="independent starts in one batch, the best kept per group (default 1)",
    )
    t.add_argument("--seed", type=int_at_least("--seed", 0))
    _subject_arguments(t)
    t.add_argument("--resume", action="store_true", help="continue the run in --out")
    t.add_argument("--force", action="store_true", help="discard the run in --out, start over")

    e = sub.add_parser("evaluate", help="re-simulate a gain set, write metrics and traces")
    e.add_argument(
        "--gains",
        type=pathlib.Path,
        required=True,
        help='result.json, JSON {"gains": {...}} (per joint kind or per joint), or gains.yaml',
    )
    e.add_argument("--out", type=pathlib.Path, required=True)
    e.add_argument(
        "--config",
        type=pathlib.Path,
        help="experiment TOML or a run's config.json; default: the config.json beside the gains "
        "file (required where there is none)",
    )
    e.add_argument("--backend", choices=("mujoco", "mjx"), default="mujoco")
    _gains_subject_arguments(e)
    cohort_cli.add_parser(sub)
    _certify_parser(sub)
    return p


def _subject_sources() -> tuple[str, ...]:
    from exojax.runs import gains_files  # noqa: PLC0415

    return gains_files.SUBJECT_FROM


def _certify_subjects(config: cfg.Config, steps: int) -> list[tuple[dict, cfg.Config]]:
    """`[certify] subjects = N`: N subjects drawn by the cohort's sampler (`[cohort]`'s ranges)
    with the worlds' seed, each as (who, its config: its height, mass and gait period, the
    nominal task's horizon); [] where N is 0."""
    from exojax import certify as certification  # noqa: PLC0415
    from exojax.cohort import patients  # noqa: PLC0415

    n = config.certify.subjects
    if not n:
        return []
    seed = certification.certify_seed(config)
    drawn = patients.sample(dataclasses.replace(config.cohort, n=n, seed=seed))
    out = []
    for p in drawn:
        period = config.gait.period if p.period is None else p.period
        who = {"id": p.id, "height_m": p.height, "mass_kg": p.mass, "period_s": period}
        subject = cfg.override(config, height=p.height, mass=p.mass, period=period, steps=steps)
        out.append((who, subject))
    return out


def _gains_subject_arguments(p: argparse.ArgumentParser) -> None:
    """--height, --mass, --period and --subject-from of a command that simulates a gains file
    (evaluate, certify): for the subject the gains were made for unless told otherwise."""
    _subject_arguments(p)
    p.add_argument(
        "--period",
        type=positive_float("--period"),
        help="gait period, s; default: the one the gains file names (its subject's), else the "
        "config's",
    )
    p.add_argument(
        "--subject-from",
        choices=_subject_sources(),
        help="whose subject and period to simulate: 'gains' (the default where the gains file "
        "records whom it was tuned for; a --config, --height, --mass or --period that "
        "contradicts it is refused) or 'config' (the config's and the flags', deliberately)",
    )


def _subject_arguments(p: argparse.ArgumentParser) -> None:
    """--height and --mass: the config's subject, replaced (checked against the supported range
    with the rest of the config)."""
    p.add_argument("--height", type=positive_float("--height"), help="subject height, m")
    p.add_argument("--mass", type=positive_float("--mass"), help="subject mass, kg")


def _tune_config(args) -> cfg.Config:
    path = config_source(args.config, args.out, args.resume, "exojax tune")
    return cfg.override(
        cfg.load(path),
        backend=args.backend,
        method=args.method,
        iterations=args.iterations,
        particles=args.particles,
        restarts=args.restarts,
        seed=args.seed,
        height=args.height,
        mass=args.mass,
    )


def _itae_text(itae: dict) -> str:
    """`hip 1.2 knee 3.4 ...` over the groups of an ITAE dict (kinds or joints), total aside."""
    return " ".join(f"{name} {value:.4g}" for name, value in itae.items() if name != "total")


def _itae_with_total(itae: dict) -> str:
    """`hip 1.2 ... total 4.6`: the final set is chosen by its total, so a joint may end above
    Z-N's while the total is below it; the line shows both."""
    return f"{_itae_text(itae)} total {itae['total']:.4g}"


def _margins_text(data: dict) -> str:
    """`margins GM 9.1 dB PM 41 deg`, or `margins: unstable (...)` (`margins.summary`); empty
    for a result without margins (one written before they were kept)."""
    from exojax.control import margins  # noqa: PLC0415

    return margins.summary(data["margins"]) if "margins" in data else ""


def _print_margin_flags(data: dict) -> None:
    for line in data.get("margin_flags", []):
        print(f"low margin: {line}")


def _print_chatter(data: dict) -> None:
    """One line where the command chatters (`exojax.core.loading`'s flag); none otherwise."""
    found = data.get("loading", {}).get("chatter", {})
    if found.get("flagged"):
        print(f"chatter: {'; '.join(found['why'])} (the loading block in the result)")


def tune(args) -> int:
    """`exojax tune`: tune into --out with progress bars, then print the result in one line."""
    from exojax import api  # noqa: PLC0415
    from exojax.control import margin_floor  # noqa: PLC0415
    from exojax.core import loop as control_loop  # noqa: PLC0415
    from exojax.runs import progress  # noqa: PLC0415

    config = _tune_config(args)
    # With a floor the swarms' bests are their fitness, ITAE times the floor's factor: the
    # margin floor's, and the torque-limit floor's (in the engine's score) where it is on.
    factors = [" x limit factor"] if config.control.max_limit_fraction > 0 else []
    factors += [" x margin factor"] if margin_floor.floor_of(config.control).on else []
    label = f"tune (best ITAE{''.join(factors)})"
    result = api.tune(
        config,
        args.out,
        resume=args.resume,
        force=args.force,
        progress=progress.iterations(label),
        zn_progress=progress.callback("Z-N"),
    )
    data = result.data
    print(
        f"{data['method']} on {data['backend']}: ITAE {_itae_with_total(data['itae'])} "
        f"(Z-N {_itae_with_total(data['zn_itae'])}), {_margins_text(data)}, in "
        f"{data['wall_s']:.1f} s -> {args.out}/result.json"
    )
    _print_margin_flags(data)
    _print_chatter(data)
    print(f"engine: {data['backend']} ({data['backend_why']})")
    if config.loop == control_loop.default_loop_config():
        print(
            "loop: ideal (the PID at the physics rate on the exact angle, no delay): these gains "
            "are for the ideal loop, not a robot's; add a [loop] as experiments/hardware.toml's"
        )
    diverged = export.divergence_warning(data)
    for miss in (
        f"warning: {diverged}" if diverged else "",
        _margin_miss_text(data),
        _limit_miss_text(data),
    ):
        if miss:
            print(miss)
    warning = _flags_text(data)
    if warning:
        print(warning)
    return 0


def _margin_miss_text(data: dict) -> str:
    """One warning line where the chosen set misses result.json's `margin_check` floor, naming
    each group's margin below it; '' where it meets it (or the result has no check)."""
    check = data.get("margin_check")
    if not check or check["met"]:
        return ""
    gm_floor, pm_floor = check["min_gain_margin_db"], check["min_phase_margin_deg"]
    missed = []
    for name, m in data.get("margins", {}).items():
        if not m["stable"]:
            missed.append(f"{name} unstable")
        if m["phase_margin_deg"] is not None and m["phase_margin_deg"] < pm_floor:
            missed.append(f"{name} PM {m['phase_margin_deg']:.1f} deg")
        if m["gain_margin_db"] is not None and m["gain_margin_db"] < gm_floor:
            missed.append(f"{name} GM {m['gain_margin_db']:.1f} dB")
    if check["held_to_floor"]:
        way = "the floor is a penalty, not a limit: tune longer or with more particles"
    else:
        way = "tune with experiments/hardware.toml's [control] floor"
    return (
        f"warning: the gains miss the {gm_floor:g} dB / {pm_floor:g} deg stability-margin floor "
        f"({', '.join(missed)}); {way}, or see docs/margins.md"
    )


def _limit_miss_text(data: dict) -> str:
    """One warning line where the chosen set misses result.json's `limit_check` floor, naming
    each joint above it; '' where it meets it (or the run had no such floor)."""
    check = data.get("limit_check")
    if not check or check["met"]:
        return ""
    floor = check["max_limit_fraction"]
    above = [f"{n} {100 * f:.1f} %" for n, f in check["fraction"].items() if f > floor]
    return (
        f"warning: the gains spend more than {100 * floor:g} % of the steps at a torque limit "
        f"({', '.join(above)}); the floor is a penalty, not a limit: tune longer or with more "
        "particles, or see docs/margins.md"
    )


def _flags_text(data: dict) -> str:
    """What a user must know of the gains: those that ended at the search box's edge (the
    optimum may lie past it) and the groups left above their Z-N ITAE; '' when neither."""
    parts = []
    if data.get("at_bound"):
        gains = ", ".join(f"{group} {gain}" for group, gain in data["at_bound"])
        box = data["search_box"]
        parts.append(
            f"at a bound of the search box ({box['space']} [{box['low']:.4g}, "
            f"{box['high']:.4g}] x Z-N): {gains}"
        )
    if data.get("above_zn"):
        parts.append(f"ITAE above Z-N's: {', '.join(data['above_zn'])}")
    return "; ".join(f"warning: {p}" for p in parts)


def _evaluate_config(args, command: str = "exojax evaluate"):
    """--config, else the config.json beside the gains file (a run's own model and horizon);
    its subject and period replaced by the flags' and by those the gains were made for, as
    `gains_files.subject_for` decides (`exojax.api.evaluate` decides the same way; `exojax
    certify` takes it from here too).

    Returns:
        The config as read, and `gains_files.Subjected`: the config to simulate, what of the
        gains' subject it took, the notice.
    """
    from exojax import api  # noqa: PLC0415

    path = args.config if args.config is not None else args.gains.parent / "config.json"
    if args.config is None and not path.exists():
        raise UsageError(
            f"{command}: no config.json beside {args.gains}: pass --config with the "
            "experiment the gains were tuned for"
        )
    config = cfg.load(path)
    return config, api.subject_of(args.gains, config, **_subject_choice(args))


def _subject_choice(args) -> dict:
    return {
        "subject_from": args.subject_from,
        "height": args.height,
        "mass": args.mass,
        "period": args.period,
    }


def _taken_text(taken: dict, gains: pathlib.Path) -> str:
    """`height 1.68 m, mass 61 kg, period 2.2 s from gains.json`; '' where nothing was taken."""
    units = {"height": "m", "mass": "kg", "period": "s"}
    parts = [f"{key} {value:g} {units[key]}" for key, value in taken.items()]
    return f"{', '.join(parts)} from {gains}" if parts else ""


def evaluate(args) -> int:
    """`exojax evaluate`: re-simulate the gains, write metrics.json and traces.npz; 0, or 1 if it
    diverged."""
    from exojax import api, evaluation  # noqa: PLC0415
    from exojax.runs import gains_files  # noqa: PLC0415

    gain_set = gains_files.load(args.gains)
    config, chosen = _evaluate_config(args)
    make_output_folder(args.out)
    if chosen.taken:
        print(_taken_text(chosen.taken, args.gains))
    if chosen.notice:
        print(f"exojax evaluate: {chosen.notice}", file=sys.stderr)
    # The same decision again, where the Python API takes it: one place decides.
    metrics = api.evaluate(args.gains, config, args.backend, **_subject_choice(args))
    evaluation.write(args.out, metrics.data, metrics.traces, gain_set)
    evaluation.write_grf(args.out, metrics.traces, metrics.data["loading"]["period_s"])
    itae = metrics.itae
    if metrics.diverged:
        print(
            f"diverged: the rollout left the reference or failed (ITAE {_itae_text(itae)}) -> "
            f"{args.out}/metrics.json"
        )
        return EXIT_DIVERGED
    print(
        f"ITAE {_itae_text(itae)} total {itae['total']:.4g}, {_margins_text(metrics.data)} -> "
        f"{args.out}/metrics.json"
    )
    _print_margin_flags(metrics.data)
    _print_chatter(metrics.data)
    return 0


def _certify_parser(sub) -> None:
    c = sub.add_parser("certify", help="score a gain set on N fresh uncertain worlds")
    c.add_argument("--gains", type=pathlib.Path, required=True, help="as evaluate reads it")
    c.add_argument(
        "--config",
        type=pathlib.Path,
        help="experiment TOML with [uncertainty] ranges and [certify] criteria; default: the "
        "config.json beside the gains file",
    )
    c.add_argument(
        "--draws",
        type=int_within("--draws", 1, MAX_COUNT),
        help="worlds (default [certify])",
    )
    c.add_argument("--out", type=pathlib.Path, required=True)
    c.add_argument(
        "--margins", action="store_true", help="linearise every world (slow) for the floors"
    )
    c.add_argument(
        "--backend",
        choices=cfg.BACKENDS,
        default="mujoco",
        help="the worlds' engine: mujoco (the C engine on every core, the default), mjx (the "
        "worlds as one batch over every local device) or auto (the one predicted to finish "
        "first); the worst worlds' traces are the C engine's either way. The config's "
        "run.backend is the tune's, not read here",
    )
    c.add_argument(
        "--precision",
        choices=("float32", "float64"),  # certify.MJX_PRECISIONS, not imported to parse
        default="float32",
        help="MJX's arithmetic (--backend mjx or auto, JAX's kernels): float32, the default, or "
        "float64, as the C engine computes, for worlds at a torque limit or in dry friction, "
        "which amplify float32's last digits",
    )
    _gains_subject_arguments(c)


def certify(args) -> int:
    """`exojax certify`: certificate.json, report.md, certify.png and worst-traces.npz into
    --out; 0."""
    from exojax import certify as certification  # noqa: PLC0415
    from exojax import evaluation  # noqa: PLC0415
    from exojax.certify import report  # noqa: PLC0415
    from exojax.runs import gains_files  # noqa: PLC0415

    gain_set = gains_files.load(args.gains)
    # The subject the gains were made for, as evaluate takes it (the same refusals).
    _, chosen = _evaluate_config(args, "exojax certify")
    config = chosen.config
    floors = config.certify.min_gain_margin_db > 0 or config.certify.min_phase_margin_deg > 0
    if floors and not args.margins:
        # A floor the config sets but no world is checked against would leave the pass rate
        # reading as if it held: refused rather than left out.
        raise UsageError(
            "exojax certify: [certify] min_gain_margin_db / min_phase_margin_deg set a margin "
            "floor: pass --margins to check every world against it, or set them to 0"
        )

    def controlled(task):  # a gains.yaml: its controller, as evaluate
        if getattr(gain_set, "robot", None) is None:
            return task
        return evaluation.robot_task(task, gain_set.robot, str(args.gains))[0]

    task = controlled(cfg.build_task(config))
    draws = config.certify.draws if args.draws is None else args.draws
    if not 0 <= config.certify.subjects <= draws:
        raise UsageError(f"exojax certify: certify.subjects must be within [0, {draws}] (--draws)")
    subjects = [
        (who, controlled(cfg.build_task(subject_config)))
        for who, subject_config in _certify_subjects(config, task.steps)
    ]
    engine = certification.choose_engine(config, args.backend, draws, task.steps)
    if engine.backend == "mjx" and args.precision == "float64" and config.run.mjx_impl != "jax":
        raise UsageError(f"exojax certify: --precision {certification.MJX_FLOAT64_ONLY_JAX}")
    certification.check(config, task, engine.backend)  # before --out is made
    for _, subject_task in subjects:
        certification.check(config, subject_task, engine.backend)
    make_output_folder(args.out)
    if chosen.taken:
        print(_taken_text(chosen.taken, args.gains))
    if chosen.notice:
        print(f"exojax certify: {chosen.notice}", file=sys.stderr)
    # Asked again inside, where the certificate records the answer: the same answer.
    c = certification.certify(
        config,
        gain_set,
        draws,
        args.margins,
        task=task,
        backend=args.backend,
        subjects=subjects,
        precision=args.precision,
    )
    c.update(chosen.record())
    command_line = " ".join(["python -m exojax certify", *sys.argv[2:]])
    traces = certification.worst_traces(config, gain_set, c, task, subjects=subjects)
    report.write(args.out, c, command_line, traces)
    print(
        f"{c['passed']}/{c['draws']} worlds pass ({c['pass_rate']:.1%}), 95 % lower bound "
        f"{c['lower_bound_95']:.3f} -> {args.out}/certificate.json"
    )
    if args.backend != "mujoco":
        print(f"engine: {c['engine']} ({c['engine_why']})")
    return 0


def _main(argv: list[str] | None) -> int:
    args = parser().parse_args(argv)
    commands = {"tune": tune, "evaluate": evaluate, "cohort": cohort_cli.main, "certify": certify}
    return commands[args.command](args)


def main(argv: list[str] | None = None) -> int:
    """Run one command; its exit status (2 for bad input, 130 when interrupted)."""
    return command.run_command(
        _main,
        argv,
        command="exojax",
        interrupted="a tune or cohort resumes with --resume",
        errors=cohort_cli.parser_errors(),
    )
