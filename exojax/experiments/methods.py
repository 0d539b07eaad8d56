"""Which optimizer: Z-N, PSO, APSO, SPSO and CMA-ES on the paper's and the hardware problem.

    python -m exojax.experiments.methods --out DIR [--problems paper hardware] [--seeds N]
        [--particles P] [--iterations K] [--steps T] [--backend auto|mjx|mujoco]
        [--resume | --force]

A problem is an experiment file: "paper" is experiments/paper.toml (the ideal loop), "hardware"
experiments/hardware.toml (a loop like a robot's: 1 kHz, a period's delay, encoder, seeded
noise, torque-rate limit). On each, one Z-N stage seeds every run, and every swarm method runs
N seeds (seeds 0 .. N - 1; seed s starts every method from the same key, so each seed is a
paired comparison) at one budget: P particles x K iterations (CMA-ES: a population of P, one
generation an iteration), every run also rolling its swarms' bests out together once an
iteration. All runs of a problem are iterated together by `exojax.tuning.loop`, one engine
call per iteration, each ending where `exojax.tuning.run` would end it alone (on the C
engine, to the bit), and checkpointed every iteration. --steps T sets the horizon in physics steps
(2 ms on the paper's problem, 1 ms on the hardware one); 0 keeps the file's (the full 8 s).

Each final set (and Z-N's) is then re-simulated on the C engine (`exojax.evaluation.simulate`:
errors, ITAE, stability margins), and the numbers of `exojax.experiments.methods_report` go
into DIR/methods.json and DIR/report.md. DIR/<problem>/ keeps zn.json, settings.json, the
batch's checkpoints and, once its runs end, study.json (read back by --resume).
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

from exojax.experiments import methods_report as mr
from exojax.runs import command, jsonio, lifecycle
from exojax.runs.args import OneLineParser, int_at_least, positive_int

EXPERIMENTS = pathlib.Path(__file__).resolve().parents[2] / "experiments"
PROBLEMS = {"paper": "paper.toml", "hardware": "hardware.toml"}
# What a study writes, and so what --force removes.
OUTPUTS = ("methods.json", "report.md", *PROBLEMS)
# The budget below which report.md says the study is a reduced one: the paper's run.
PAPER_PARTICLES, PAPER_ITERATIONS = 30, 150


class MethodsError(lifecycle.RunError):
    """A study that cannot be run as asked; one line for the user."""


def _say(message: str) -> None:
    print(f"[methods] {message}", flush=True)


def directory(out: pathlib.Path) -> lifecycle.RunDir:
    """A study's directory. A --resume of one that holds nothing starts it afresh."""
    return lifecycle.RunDir(out, OUTPUTS, kind="methods study", resume_from=None)


def problem_config(name: str, particles=None, iterations=None, steps=None, backend=None):
    """The problem's configuration at the study's sizes.

    Raises:
        MethodsError: the experiment file is not where the repository keeps it.
    """
    from exojax import config as cfg  # noqa: PLC0415

    path = EXPERIMENTS / PROBLEMS[name]
    if not path.exists():
        raise MethodsError(f"the {name} problem's file {path} is missing")
    config = cfg.load(path)
    cfg.require_gains_alone(config, f"the methods study ({name})")
    return cfg.override(
        config, particles=particles, iterations=iterations, steps=steps, backend=backend
    )


def settings_of(config, seeds: list[int]) -> dict:
    """What a problem's runs depend on (settings.json): the config, the seeds and methods."""
    from exojax import config as cfg  # noqa: PLC0415

    current = json.loads(json.dumps(cfg.to_dict(config)))
    current["run"].pop("backend", None)  # an `auto` study pins its engine (settings.json)
    return {"config": current, "seeds": seeds, "methods": list(mr.RUN_METHODS)}


def check_resumable(out: pathlib.Path, configs: dict, seeds: list[int]) -> None:
    """Refuse, before anything is written, to resume a problem begun with other settings.

    Raises:
        MethodsError: a problem's settings.json records other settings.
    """
    for name, config in configs.items():
        path = out / name / "settings.json"
        if not path.exists():
            continue
        try:
            stored = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise MethodsError(f"cannot resume {out}: {path} is unreadable ({err})") from None
        stored = {k: v for k, v in stored.items() if k != "backend"}
        if stored != settings_of(config, seeds):
            raise MethodsError(
                f"{out / name} was run with other settings (sizes, seeds or its file): "
                "use --force, or the same flags"
            )


def _zn(task, config, folder: pathlib.Path) -> dict:
    """The problem's Z-N result: its zn.json's, else computed and written."""
    from exojax import zn  # noqa: PLC0415
    from exojax.runs import progress  # noqa: PLC0415
    from exojax.tuning import zn_stage  # noqa: PLC0415

    return zn_stage.cached(
        folder, lambda: zn.run_zn(task.mj_model, config.zn, progress=progress.callback("Z-N"))
    )


def _backend(config, task, folder: pathlib.Path, runs: int) -> str:
    """The engine of a problem's batch: settings.json's where it was begun, else chosen for one
    engine call of all its runs (`exojax.engines.choice.choose_backend`)."""
    from exojax.engines import choice as engine_choice  # noqa: PLC0415

    path = folder / "settings.json"
    if path.exists():
        return json.loads(path.read_text())["backend"]
    return engine_choice.choose_backend(config, task.steps, runs=runs).backend


def run_problem(name: str, config, seeds: list[int], out: pathlib.Path, stop_after=None):
    """One problem's runs (every method and seed, one batch) and their re-simulation; its
    study.json content, read back where it was finished earlier; None where `stop_after` ended
    the batch."""
    from exojax import config as cfg  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.tuning import loop as tuning_loop  # noqa: PLC0415
    from exojax.tuning import on_task, zn_stage  # noqa: PLC0415

    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    if (folder / "study.json").exists():
        _say(f"{name}: finished earlier, read back")
        return json.loads((folder / "study.json").read_text())
    task = cfg.build_task(config)
    zn_result = _zn(task, config, folder)
    centre = zn_stage.zn_centre(zn_result, gainset.groups_of(config.run.sides))
    labels = [(m, s) for m in mr.RUN_METHODS for s in seeds]
    runs = [
        tuning_loop.Run(
            (0,),
            cfg.override(config, method=m).swarm,
            s,
            centre,
            config.run.mode,
        )
        for m, s in labels
    ]
    backend = _backend(config, task, folder, len(runs))
    settings = dict(settings_of(config, seeds), backend=backend)
    (folder / "settings.json").write_text(json.dumps(settings, indent=2) + "\n")
    _say(
        f"{name}: {len(runs)} runs ({len(seeds)} seeds x {len(mr.RUN_METHODS)} methods) "
        f"in one {backend} call per iteration"
    )
    label = f"{name} ({len(runs)} runs together)"
    tick = time.perf_counter()
    with lifecycle.RunDir(folder, ("checkpoints",)).checkpoints() as checkpoints:
        outcomes = on_task.run(task, config, runs, checkpoints, backend, label, stop_after)
    if outcomes is None:
        return None
    tune_s = time.perf_counter() - tick
    _say(f"{name}: re-simulating every final set on the C engine")
    tick = time.perf_counter()
    runs_of = {m: [] for m in mr.METHODS}
    for (method, seed), run, outcome in zip(labels, runs, outcomes, strict=True):
        entry = _entry(config, zn_result, outcome.gains, float(outcome.itae.sum()))
        entry.update(
            seed=seed,
            final_set=outcome.final_set,
            curve=outcome.history["combined"],
            rollouts=run.rollouts,
        )
        runs_of[method].append(entry)
    zn_total = float(outcomes[0].zn_itae.sum())
    zn_entry = _entry(config, zn_result, centre, zn_total)
    runs_of["zn"].append(dict(zn_entry, seed=None, curve=[zn_total], rollouts=0))
    study = {
        "config": f"experiments/{PROBLEMS[name]}",
        "steps": int(task.steps),
        "dt": task.dt,
        "backend": backend,
        "zn": zn_result,
        "runs": runs_of,
        "summary": mr.problem_summary(runs_of),
        "wall_s": {
            "tune": outcomes[0].history["elapsed_s"][-1],
            "this_invocation_tune": tune_s,
            "verify": time.perf_counter() - tick,
        },
    }
    lifecycle.RunDir(folder, ("study.json",)).write_json("study.json", study)
    return json.loads(json.dumps(jsonio.json_safe(study)))


def _entry(config, zn_result: dict, gains, total: float) -> dict:
    """A final set's record: its gains and total, the C engine's errors and margins, and the
    gains at a bound of the box."""
    from exojax import evaluation  # noqa: PLC0415
    from exojax.control import margins  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.tuning import result as tuning_result  # noqa: PLC0415

    metrics, _ = evaluation.simulate(config, gains, "mujoco")
    return {
        "gains": gainset.coerce(gains).to_dict(),
        "total": total,
        "itae": metrics["itae"],
        "mean_error_deg": metrics["mean_error_deg"],
        "max_error_deg": metrics["max_error_deg"],
        "margins": metrics["margins"],
        "worst_margins": list(margins.worst(metrics["margins"])),
        "margin_flags": metrics["margin_flags"],
        "at_bound": tuning_result.at_bound(config, gains, zn_result),
        "diverged": bool(metrics.get("diverged", False)),
    }


def study(configs: dict, seeds: list[int], out: pathlib.Path, command: str, stop_after=None):
    """Every problem in turn; methods.json's content, or {} where `stop_after` ended a batch."""
    from exojax.engines import choice as engine_choice  # noqa: PLC0415

    started = time.perf_counter()
    problems = {}
    for name, config in configs.items():
        problem = run_problem(name, config, seeds, out, stop_after)
        if problem is None:
            return {}
        problems[name] = problem
    first = next(iter(configs.values()))
    backend = next(iter(problems.values()))["backend"]
    reduced = (
        first.swarm.particles < PAPER_PARTICLES
        or first.swarm.iterations < PAPER_ITERATIONS
        or bool(first.run.steps)
    )
    results = {
        "command": command,
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores ({platform.node()})",
        "backend": backend,
        "device": engine_choice.device_name(backend),
        "sizes": {
            "seeds": len(seeds),
            "seed_list": seeds,
            "particles": first.swarm.particles,
            "iterations": first.swarm.iterations,
            "steps": first.run.steps,
        },
        "caveat": (
            f"A reduced budget (the paper's: {PAPER_PARTICLES} particles x {PAPER_ITERATIONS} "
            "iterations over the full 8 s horizon): not conclusive about the full-size problem."
            if reduced
            else None
        ),
        "problems": problems,
        "wall_s": time.perf_counter() - started,
    }
    directory(out).write_json("methods.json", results)
    (out / "report.md").write_text(
        mr.report_markdown(json.loads(json.dumps(jsonio.json_safe(results))))
    )
    return results


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="python -m exojax.experiments.methods", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", type=pathlib.Path, required=True, help="study directory")
    p.add_argument(
        "--problems",
        nargs="+",
        choices=tuple(PROBLEMS),
        default=list(PROBLEMS),
        help="the problems to study (default both)",
    )
    p.add_argument(
        "--seeds", type=positive_int("--seeds"), default=10, help="paired seeds (default 10)"
    )
    p.add_argument("--particles", type=positive_int("--particles"), help="default: the file's")
    p.add_argument("--iterations", type=positive_int("--iterations"), help="default: the file's")
    p.add_argument(
        "--steps", type=int_at_least("--steps", 0), help="horizon in physics steps; 0: the file's"
    )
    p.add_argument("--backend", choices=("auto", "mjx", "mujoco"), help="default: the file's")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    p.add_argument("--force", action="store_true", help="discard the study in --out")
    return p


def _main(argv: list[str] | None, stop_after: int | None = None) -> int:
    args = parser().parse_args(argv)
    run = directory(args.out)
    run.check(args.resume, args.force)
    configs = {
        name: problem_config(name, args.particles, args.iterations, args.steps, args.backend)
        for name in dict.fromkeys(args.problems)
    }
    if "cmaes" in mr.RUN_METHODS:
        from exojax.optim import cmaes  # noqa: PLC0415

        try:
            cmaes.require_evosax()
        except ImportError as err:
            raise MethodsError(str(err)) from None
    seeds = list(range(args.seeds))
    if args.resume:
        check_resumable(args.out, configs, seeds)
    run.start(args.force)
    command = "python -m exojax.experiments.methods " + shlex.join(
        sys.argv[1:] if argv is None else argv
    )
    results = study(configs, seeds, args.out, command, stop_after)
    if not results:
        return 0
    for name, problem in results["problems"].items():
        summary = problem["summary"]["methods"]
        _say(
            f"{name}: total ITAE "
            + ", ".join(
                f"{mr.LABELS[m]} {summary[m]['total_itae']['mean']:.4g}" for m in mr.METHODS
            )
        )
    _say(f"wrote {args.out}/report.md and methods.json")
    return 0


def main(argv: list[str] | None = None, stop_after: int | None = None) -> int:
    """Run the study; its exit status (2 for bad input, 130 when interrupted). `stop_after`
    ends a problem's batch (as if killed) after that many iterations: for tests."""
    return command.run_command(
        lambda a: _main(a, stop_after),
        argv,
        command="exojax methods",
        interrupted="continue with --resume",
    )


if __name__ == "__main__":
    sys.exit(main())
