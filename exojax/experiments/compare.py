"""Z-N against PSO and APSO on one model, budget and set of seeds (the paper's Section 6).

    python -m exojax.experiments.compare --config FILE --out DIR [--backend auto|mjx|mujoco]
        [--iterations N] [--particles P] [--seeds K] [--render] [--resume | --force]

One Z-N stage seeds every run. PSO (the paper's baseline: w = 1.2, c1 = c2 = 2) and APSO run K seeds
each, seeds s0 .. s0 + K - 1 with s0 the config's `run.seed`; seed s starts both swarms from the
same particles, so each seed is a paired comparison. The 2K tunes are iterated together by
`exojax.tuning.loop`, one engine call per iteration scoring every run's particles (on a GPU K
seeds cost about one), each ending exactly where `exojax.tuning.run` ends it alone on the C
engine. Every final gain set (and Z-N's) is then re-simulated over the full horizon with
`exojax.evaluation.simulate` on the C engine, the function `python -m exojax evaluate` runs, and
only those numbers enter the report: the paper's Table 3 (gains) and Table 5 (max and mean error,
RMSE, R^2 per joint, plus ITAE, peak torque and the ankle point's error in m) as mean +- sd over
seeds (sd with ddof = 1; Z-N has one gain set). Beside them, each final set's stability margins in
the tuned loop (those its result.json holds; Z-N's computed the same way), mean +- sd over seeds of
each joint kind's worst, with the sets `exojax.control.margins.flags` flags and the gains at a bound
of the search box, per method.

Writes into DIR: report.md, results.json, the figures (tracking.png, errors.png, torques.png,
convergence.png, schedules.png; with --render filmstrip.png and gait.gif), zn.json, gains/ (one
`{"gains": ...}` file per method and seed, which `python -m exojax evaluate --gains` reads),
runs/<method>_seed<s>/ (the tune run directories, as `python -m exojax tune` writes them),
eval/<method>_seed<s>/ (metrics.json and traces.npz exactly as `python -m exojax evaluate`
writes them) and batch/ (the tunes' checkpoints, all runs in one, and runs.json naming them).

A killed comparison continues with --resume: finished tunes are read back, unfinished ones
resume together from the batch's last checkpoint, and the re-simulation and figures are redone.

This module is the runner and the command line; the numbers (stats, improvements, the verdict)
and report.md's text come from `exojax.experiments.report`, which does no I/O.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import shlex
import sys
import time

import numpy as np

from exojax.experiments import compare_tunes
from exojax.experiments.compare_tunes import RUN_METHODS, CompareError
from exojax.experiments.compare_tunes import say as _say
from exojax.experiments.report import (
    LABELS,
    METHODS,
    largest_relative_gap,
    median_seed,
    names_of,
    report_markdown,
    stats,
    summarize,
)
from exojax.runs import command, lifecycle
from exojax.runs.args import OneLineParser, positive_int

# What a comparison writes, and so what --force removes (the figures are rewritten every time).
OUTPUTS = (
    "report.md",
    "results.json",
    "zn.json",
    "zn_wall.json",
    "gains",
    "runs",
    "eval",
    "render",
    "batch",
)


# A finished tune's checks, as compare_tunes reads them back (or computes them).
_checks = compare_tunes.checks


def directory(out: pathlib.Path) -> lifecycle.RunDir:
    """A comparison's directory. A --resume of one that holds nothing starts it afresh."""
    return lifecycle.RunDir(out, OUTPUTS, kind="comparison", resume_from=None)


def _verify(config, content: dict, eval_dir: pathlib.Path) -> dict:
    """The C engine's metrics for a gain set (a gains file's content: its table form, and each
    group's tuned Tf where it has them), written as `python -m exojax evaluate` does."""
    from exojax import api, evaluation  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415

    metrics = api.evaluate(gainset.from_json(content), config, "mujoco")
    evaluation.write(eval_dir, metrics.data, metrics.traces, metrics.gains)
    return metrics.data


def _load_traces(path: pathlib.Path) -> dict:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def compare(
    config,
    out: pathlib.Path,
    seeds: list[int],
    render: bool = False,
    config_path: str = "",
    command: str = "",
    stop_after: int | None = None,
) -> dict:
    """Run the comparison into `out` (prepared by the caller); returns results.json's content.

    Stages: the engine, Z-N (once), the tunes (every method and seed, iterated together), the C
    engine's re-simulation of every gain set, the figures (and the rendering), then
    results.json and report.md.

    Args:
        stop_after: end the tunes (as if killed) after this many iterations: for tests; then
            nothing past the tunes is done and {} is returned.
    """
    from exojax import config as cfg  # noqa: PLC0415
    from exojax.engines import choice as engine_choice  # noqa: PLC0415

    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    # One engine for every run of the comparison, chosen for the one engine call per iteration
    # that scores every method's and seed's particles together.
    task = cfg.build_task(config)
    runs = len(RUN_METHODS) * len(seeds)
    backend = engine_choice.choose_backend(config, task.steps, runs=runs).backend
    config = cfg.override(config, backend=backend)
    zn_result, zn_s = compare_tunes.zn_stage(config, task, out)
    tuned = compare_tunes.tune_all(config, task, out, seeds, zn_result, stop_after)
    if tuned is None:
        return {}
    results_of, histories = tuned

    _say("re-simulating every gain set on the C engine")
    tick = time.perf_counter()
    results_of["zn"].append(_zn_entry(config, task, zn_result))
    gains_files, gap = _verify_all(config, out, results_of)
    median = median_seed(results_of["apso"])
    trace_name = {"zn": "zn", "pso": f"pso_seed{median}", "apso": f"apso_seed{median}"}
    _figures(out, results_of, histories, trace_name, median, len(seeds), config.gait.period)
    render_info = _render(config, out, trace_name["apso"], median) if render else None
    verify_s = time.perf_counter() - tick

    results = {
        **_provenance(command, config_path, out, backend),
        **_sizes(config, seeds, results_of["zn"][0]["metrics"]),
        "zn": zn_result,
        "methods": results_of,
        "gains_files": gains_files,
        "median_seed": median,
        "summary": summarize(results_of),
        "margin_floors": _margin_floors(),
        "tune_vs_verify_itae_rel": gap,
        "render": render_info,
        "wall_s": _wall(results_of, zn_s, verify_s, started),
    }
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    (out / "report.md").write_text(report_markdown(results))
    return results


def _zn_entry(config, task, zn_result: dict) -> dict:
    """Z-N's run entry: its one gain set (per joint kind; with the sides tuned apart, those of
    both sides) and its stability margins in the tuned loop, as a tune's result holds them."""
    from exojax import zn  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.tuning import result as tuning_result  # noqa: PLC0415

    zn_gains = gainset.GainSet(zn.zn_array(zn_result))
    zn_gains = zn_gains.as_groups(gainset.groups_of(config.run.sides))
    return {
        "seed": None,
        "gains": zn_gains.to_dict(),
        **tuning_result.stability_margins(task, config, zn_gains),
    }


def _verify_all(config, out: pathlib.Path, results_of: dict) -> tuple[dict, float]:
    """Every run's gain set written to gains/ and re-simulated on the C engine into eval/, its
    metrics added to its run entry; ({method: [gains file]}, the largest relative gap between
    the ITAE while tuning and the re-simulation's)."""
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.runs import progress  # noqa: PLC0415

    gains_dir = out / "gains"
    gains_dir.mkdir(exist_ok=True)
    gains_files = {m: [] for m in METHODS}
    tune_itae = []
    evaluations = progress.Progress(sum(map(len, results_of.values())), "evaluate")
    for method in METHODS:
        for run in results_of[method]:
            name = method if run["seed"] is None else f"{method}_seed{run['seed']}"
            path = gains_dir / f"{name}.json"
            content = {"method": method, "seed": run["seed"], "gains": run["gains"]}
            if gainset.TAU_KEY in run:  # each group's tuned filter Tf, beside the gains
                content[gainset.TAU_KEY] = run[gainset.TAU_KEY]
            path.write_text(json.dumps(content, indent=2) + "\n")
            run["metrics"] = _verify(config, content, out / "eval" / name)
            # Paths relative to the comparison directory, so it can move.
            run["gains_file"] = f"gains/{name}.json"
            run["eval_dir"] = f"eval/{name}"
            gains_files[method].append(run["gains_file"])
            if "tune_itae" in run:
                tune_itae.append((run["tune_itae"], run["metrics"]["itae"]))
            evaluations.update(sum(map(len, gains_files.values())), last=name)
    evaluations.close()
    return gains_files, largest_relative_gap(tune_itae)


def _figures(out, results_of, histories, trace_name, median, seeds: int, period: float) -> None:
    """tracking.png, errors.png, torques.png and grf.png (Z-N and the median seed's runs),
    convergence.png (the band over seeds) and schedules.png."""
    from exojax.runs import plots  # noqa: PLC0415

    traces = {LABELS[m]: _load_traces(out / "eval" / trace_name[m] / "traces.npz") for m in METHODS}
    caption = f"left leg; PSO and APSO of seed {median} (APSO's median seed)"
    plots.joint_traces(
        traces, out / "tracking.png", "tracking", f"Joint angles against the reference ({caption})"
    )
    plots.joint_traces(traces, out / "errors.png", "error", f"Tracking error ({caption})")
    plots.joint_traces(traces, out / "torques.png", "torque", f"Joint torque ({caption})")
    plots.grf(
        traces,
        period,
        out / "grf.png",
        f"Vertical force, cycles after the first (PSO and APSO of seed {median})",
    )
    plots.convergence_band(
        {LABELS[m]: histories[m] for m in RUN_METHODS},
        out / "convergence.png",
        f"Best ITAE per iteration: mean and min–max over {seeds} seeds",
    )
    plots.schedules({LABELS[m]: histories[m][0] for m in ("apso", "pso")}, out / "schedules.png")


def _render(config, out: pathlib.Path, apso_name: str, median: int) -> dict:
    """filmstrip.png and gait.gif of the median APSO run's C-engine replay, made in a child
    process (see `exojax.experiments.render`); render.json's content."""
    from exojax import config as cfg  # noqa: PLC0415
    from exojax.experiments import render as rd  # noqa: PLC0415

    _say("rendering the APSO gait (offscreen)")
    (out / "render").mkdir(exist_ok=True)
    (out / "render" / "config.json").write_text(json.dumps(cfg.to_dict(config)) + "\n")
    stdout = rd.run_child(
        [
            "--config",
            str(out / "render" / "config.json"),
            "--traces",
            str(out / "eval" / apso_name / "traces.npz"),
            "--out",
            str(out),
            "--title",
            f"APSO gains, seed {median} (median), C-engine replay",
        ]
    )
    return json.loads(stdout.strip().splitlines()[-1])


def _margin_floors() -> dict:
    """The floors below which `exojax.control.margins.flags` flags a set, for the report's text."""
    from exojax.control import margins  # noqa: PLC0415

    return {
        "gain_margin_db": margins.MIN_GAIN_MARGIN_DB,
        "phase_margin_deg": margins.MIN_PHASE_MARGIN_DEG,
    }


def _provenance(command: str, config_path: str, out: pathlib.Path, backend: str) -> dict:
    """results.json's record of how, when and where the comparison ran."""
    from exojax.engines import choice as engine_choice  # noqa: PLC0415

    return {
        "command": command,
        "config": config_path,
        "out": str(out),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.node()})",
        "backend": backend,
        "device": engine_choice.device_name(backend),
        "verify_backend": "mujoco",
    }


def _sizes(config, seeds: list[int], zn_metrics: dict) -> dict:
    """results.json's sizes: the swarms', the seeds, and the re-simulated horizon."""
    return {
        "mode": config.run.mode,
        "sides": config.run.sides,
        "iterations": config.swarm.iterations,
        "particles": config.swarm.particles,
        "seeds": seeds,
        "steps": int(zn_metrics["steps"]),
        "dt": zn_metrics["dt"],
    }


def _wall(results_of: dict, zn_s: float, verify_s: float, started: float) -> dict:
    """results.json's seconds: Z-N, each tune's (mean +- sd per method; the tunes run together,
    so each is the batch's), the batch of tunes as a whole, the re-simulation, their total, and
    this invocation's own."""
    tune_wall = {m: stats([r["wall_s"] for r in results_of[m]]) for m in RUN_METHODS}
    # The runs of one batch share its seconds: the batch took the longest of them.
    batch_s = max(r["wall_s"] for m in RUN_METHODS for r in results_of[m])
    return {
        "zn": zn_s,
        "tune": tune_wall,
        "tune_batch": batch_s,
        "verify": verify_s,
        "total": zn_s + batch_s + verify_s,
        "this_invocation": time.perf_counter() - started,
    }


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="python -m exojax.experiments.compare", description=__doc__.splitlines()[0]
    )
    p.add_argument("--config", type=pathlib.Path, required=True, help="experiment TOML")
    p.add_argument("--out", type=pathlib.Path, required=True, help="comparison directory")
    p.add_argument("--backend", choices=("auto", "mjx", "mujoco"), help="tuning backend")
    p.add_argument("--iterations", type=positive_int("--iterations"))
    p.add_argument("--particles", type=positive_int("--particles"))
    p.add_argument(
        "--seeds",
        type=positive_int("--seeds"),
        default=3,
        help="seeds per swarm method (default 3)",
    )
    p.add_argument("--render", action="store_true", help="filmstrip.png and gait.gif of APSO")
    p.add_argument("--resume", action="store_true", help="continue the comparison in --out")
    p.add_argument("--force", action="store_true", help="discard the comparison in --out")
    return p


def _main(argv: list[str] | None) -> int:
    args = parser().parse_args(argv)
    run = directory(args.out)
    run.check(args.resume, args.force)
    if args.render:
        # Before this process imports MuJoCo (a bad MUJOCO_GL fails at import) and before
        # half an hour of tuning: no GL ends here, with one line.
        from exojax.experiments import render as rd  # noqa: PLC0415

        rd.run_child(["--probe"])
    try:
        from exojax import config as cfg  # noqa: PLC0415
    except RuntimeError as err:  # MuJoCo refuses an invalid MUJOCO_GL at import
        raise CompareError(str(err)) from None

    config = cfg.load(args.config)
    config = cfg.override(
        config, backend=args.backend, iterations=args.iterations, particles=args.particles
    )
    seeds = [config.run.seed + i for i in range(args.seeds)]
    run.start(args.force)
    command = "python -m exojax.experiments.compare " + shlex.join(
        sys.argv[1:] if argv is None else argv
    )
    results = compare(config, args.out, seeds, args.render, str(args.config), command)
    impr = results["summary"]["improvement_mean_error_pct"]
    names = names_of(results["summary"])
    _say(
        "APSO mean error below PSO by "
        + ", ".join(f"{k} {impr['apso_vs_pso'][k]:.1f} %" for k in names)
        + "; below Z-N by "
        + ", ".join(f"{k} {impr['apso_vs_zn'][k]:.1f} %" for k in names)
    )
    flagged = results["summary"]["margins"]
    _say(
        "sets flagged for their stability margins: "
        + ", ".join(f"{LABELS[m]} {f['flagged']}/{f['sets']}" for m, f in flagged.items())
    )
    _say(f"wrote {args.out}/report.md and results.json")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; its exit status (2 for bad input, 130 when interrupted)."""
    return command.run_command(
        _main, argv, command="exojax compare", interrupted="continue with --resume"
    )


if __name__ == "__main__":
    sys.exit(main())
