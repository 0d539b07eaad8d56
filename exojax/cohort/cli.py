"""`python -m exojax cohort`: tune a cohort into a directory; `python -m exojax cohort predict`:
a new patient's gains from a cohort's schedule.

    python -m exojax cohort --config experiments/cohort.toml --out runs/cohort
    python -m exojax cohort predict --schedule runs/cohort/schedule.json \\
        --height 1.68 --mass 61 --out gains.json
    python -m exojax evaluate --gains gains.json --config runs/cohort/config.json \\
        --height 1.68 --mass 61 --out eval

`--out` ending in .yaml or .yml is the robot's gains file (gains.yaml, as a tune writes it: in
the controller of the cohort's config.json beside the schedule, for the patient's height, mass
and period), which `exojax evaluate` reads; any other name a gains JSON, as before.
`--out` may replace an existing gains file but not one of a tune's or a cohort's own files.
A prediction outside the schedule's fit range is written all the same, with one warning line
on stderr naming the values and the range: the schedule predicts there at the range's edge (a
schedule.json from before clamping extrapolates its power law, as it did), which the user is
to judge. A subject outside exojax's supported range is refused (exit 2).
"""

from __future__ import annotations

import json
import pathlib
import sys

from exojax import config as cfg
from exojax.body import anthropometry
from exojax.runs.args import OneLineParser, UsageError, config_source, positive_float


def add_parser(sub) -> None:
    """`cohort` (and its `predict`) on the command line's subparsers."""
    c = sub.add_parser("cohort", help="tune a cohort: per patient, robust, a gain schedule")
    c.add_argument("--config", type=pathlib.Path, help="experiment TOML with a [cohort] table")
    c.add_argument("--out", type=pathlib.Path, help="run directory")
    c.add_argument("--backend", choices=cfg.BACKENDS)
    c.add_argument("--resume", action="store_true", help="continue the run in --out")
    c.add_argument("--force", action="store_true", help="discard the run in --out, start over")
    actions = c.add_subparsers(dest="action", parser_class=OneLineParser)
    p = actions.add_parser("predict", help="a new patient's gains from a cohort's schedule")
    p.add_argument("--schedule", type=pathlib.Path, required=True, help="a cohort's schedule.json")
    p.add_argument("--height", type=positive_float("--height"), required=True, help="m")
    p.add_argument("--mass", type=positive_float("--mass"), required=True, help="kg")
    p.add_argument("--period", type=positive_float("--period"), help="gait period, s")
    p.add_argument(
        "--out",
        type=pathlib.Path,
        required=True,
        help="gains file to write: gains.yaml (the robot's, for .yaml/.yml) or JSON",
    )


def main(args) -> int:
    return predict(args) if args.action == "predict" else tune(args)


def _config(args) -> cfg.Config:
    if args.out is None:
        raise UsageError("exojax cohort: --out is required")
    path = config_source(args.config, args.out, args.resume, "exojax cohort")
    return cfg.override(cfg.load(path), backend=args.backend)


def tune(args) -> int:
    """`exojax cohort`: the run, with progress, then the headline in a few lines."""
    from exojax.cohort import pipeline as cohort  # noqa: PLC0415
    from exojax.runs import progress  # noqa: PLC0415

    config = _config(args)
    report = progress.callback("cohort batch")
    result = cohort.run(
        config,
        args.out,
        resume=args.resume,
        force=args.force,
        progress=lambda k, total, seconds, *_: report(k, total, {"s/iteration": seconds}),
        zn_progress=progress.callback("Z-N (patients)"),
    )
    print(
        f"cohort of {len(result['patients']) - 1} patients on {result['backend']} in "
        f"{result['wall_s']:.0f} s -> {args.out}/cohort.json, {args.out}/report.md"
    )
    for method, h in result["headline"].items():
        ratio = (
            f"ITAE / own tune median {h['itae_ratio_median']:.3g} "
            f"worst {h['itae_ratio_worst']:.3g}, "
            if "itae_ratio" in h
            else ""
        )
        print(
            f"  {method}: {ratio}{h['under_limit']} of {h['patients']} held out under the "
            f"max-error limit (rate >= {h['lower_bound_95']:.2f}, 95 % one-sided)"
        )
    return 0


def predict(args) -> int:
    """`exojax cohort predict`: write the schedule's gains for one patient as a gains JSON, or as
    the robot's gains.yaml for a .yaml or .yml --out."""
    from exojax.cohort import schedule as cohort_schedule  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.runs.args import check_output_file  # noqa: PLC0415

    check_output_file(args.out)
    _check_not_a_run_file(args.out)
    why = anthropometry.unsupported(anthropometry.Subject(args.height, args.mass))
    if why is not None:
        raise UsageError(f"exojax cohort predict: {why.replace('subject.', '--')}")
    try:
        raw = json.loads(args.schedule.read_text())
    except FileNotFoundError:
        raise UsageError(f"exojax cohort predict: schedule not found: {args.schedule}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UsageError(f"exojax cohort predict: cannot read {args.schedule}: {err}") from None
    try:
        schedule = cohort_schedule.from_json(raw)
        warning = cohort_schedule.outside(schedule, args.height, args.mass, args.period)
        predicted = cohort_schedule.predict(schedule, args.height, args.mass, args.period)
    except cohort_schedule.ScheduleError as err:
        raise UsageError(f"exojax cohort predict: {args.schedule}: {err}") from None
    if warning is not None:
        print(f"exojax cohort predict: warning: {warning}", file=sys.stderr)
    gains = gainset.from_array(predicted)
    period = schedule["default_period"] if args.period is None else args.period
    content = {
        "gains": gains.to_dict(),
        "subject": {"height": args.height, "mass": args.mass},
        "period": period,
        "schedule": str(args.schedule),
    }
    if args.out.suffix in (".yaml", ".yml"):
        _write_robot_file(args, content)
    else:
        args.out.write_text(json.dumps(content, indent=2) + "\n")
    print(f"gains for {args.height} m, {args.mass} kg, {period} s -> {args.out}")
    return 0


def _write_robot_file(args, content: dict) -> None:
    """The predicted gains as the robot's gains.yaml: the controller of the cohort's config (the
    config.json beside the schedule) built for the patient, whom it names in its subject."""
    from exojax.runs import export, gains_files  # noqa: PLC0415
    from exojax.tuning import result as tuning_result  # noqa: PLC0415

    path = args.schedule.parent / "config.json"
    if not path.exists():
        raise UsageError(
            f"exojax cohort predict: --out {args.out} (a robot gains.yaml) needs the cohort's "
            f"config.json beside {args.schedule}: name a .json --out instead"
        )
    config = cfg.override(
        cfg.load(path), height=args.height, mass=args.mass, period=content["period"]
    )
    sides = "separate" if len(content["gains"]) == 6 else "shared"
    result = {
        "gains": content["gains"],
        "subject": gains_files.subject_block(config, sides),
        "controller": tuning_result.controller(cfg.build_task(config)),
        "predicted_from": content["schedule"],
    }
    origin = f"predicted by exojax's cohort schedule {args.schedule}"
    export.warn(args.out, export.write_robot_file(args.out, result, origin))


def _check_not_a_run_file(out: pathlib.Path) -> None:
    """Refuse a gains file that would replace one of a tune's or a cohort's own files (its
    result.json, say), or pose as one in a run not yet finished; any other existing file is
    overwritten, as a second predict to the same path is.

    Raises:
        UsageError: `out`'s folder holds a tune or a cohort and its name is one of that run's
            files.
    """
    from exojax.cohort import pipeline as cohort  # noqa: PLC0415
    from exojax.runs import run_dir  # noqa: PLC0415

    folder = out.parent
    for kind, directory, files in (
        ("tune", run_dir.directory, run_dir.RUN_FILES),
        ("cohort", cohort.directory, cohort.FILES),
    ):
        if out.name in files and directory(folder).holds_run():
            raise UsageError(
                f"exojax cohort predict: --out {out} is a file of the {kind} in {folder}: "
                "name another gains file"
            )


def parser_errors() -> tuple[type[Exception], ...]:
    """The cohort's bad-input exceptions, for the command line's one-line handling."""
    from exojax.cohort import patients as cohort_patients  # noqa: PLC0415
    from exojax.cohort import schedule as cohort_schedule  # noqa: PLC0415
    from exojax.engines import scenarios  # noqa: PLC0415

    return (cohort_patients.CohortError, cohort_schedule.ScheduleError, scenarios.ScenarioError)
