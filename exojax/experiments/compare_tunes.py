"""A comparison's tunes (`exojax.experiments.compare`): its Z-N stage, kept in zn.json beside
zn_wall.json, and every method's tune for every seed, iterated together (the unfinished ones) in
one engine call per iteration and written as `python -m exojax tune` writes a run directory."""

from __future__ import annotations

import json
import pathlib

from exojax.experiments.report import METHODS
from exojax.runs import lifecycle

# The swarm methods, tuned for every seed (Z-N, in report.METHODS too, is one gain set).
RUN_METHODS = ("pso", "apso")


class CompareError(lifecycle.RunError):
    """A comparison that cannot be run as asked; one line for the user."""


def say(message: str) -> None:
    print(f"[compare] {message}", flush=True)


def check_finished(config, path: pathlib.Path, name: str) -> None:
    """A tune finished earlier, to be read back: refused where it ran with another
    configuration."""
    from exojax.runs import run_dir  # noqa: PLC0415

    stored = json.loads((path / "config.json").read_text())
    # The engine aside: an `auto` comparison pins the engine it chose into each run.
    if not run_dir.matches(stored, config):
        raise CompareError(f"{path} was run with another configuration: use --force")
    say(f"{name}: finished earlier, read back")


def zn_stage(config, task, out: pathlib.Path) -> tuple[dict, float]:
    """The Z-N result every run starts from and its seconds: zn.json's where the comparison has
    one (for the same model and [zn] settings, else refused), else computed and written."""
    from exojax import config as cfg  # noqa: PLC0415
    from exojax import zn  # noqa: PLC0415
    from exojax.runs import progress  # noqa: PLC0415
    from exojax.tuning import zn_stage as zn_record  # noqa: PLC0415

    # What the Z-N stage depends on: the model (the subject, the built-in frame's masses or the
    # user's own file) and its own settings.
    zn_inputs = {k: cfg.to_dict(config)[k] for k in ("subject", "exo", "model", "zn")}

    def compute() -> dict:
        say("Z-N stage")
        return zn.run_zn(task.mj_model, config.zn, progress=progress.callback("Z-N"))

    return zn_record.cached_for(out, zn_inputs, compute, CompareError)


def tune_all(config, task, out: pathlib.Path, seeds: list[int], zn_result: dict, stop_after):
    """Every method's tune for every seed, from one Z-N: ({method: [run]}, {method: [history]})
    with a run entry per tune (its gains, ITAE while tuning, wall time, directory); Z-N's list
    is left for its one gain set. Tunes finished earlier are read back, the others run together
    (`tune_batch`); None where `stop_after` ended them."""
    from exojax import config as cfg  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415

    configs = {
        f"{method}_seed{seed}": cfg.override(config, method=method, seed=seed)
        for method in RUN_METHODS
        for seed in seeds
    }
    pending = {}
    for name, run_config in configs.items():
        if (out / "runs" / name / "result.json").exists():
            check_finished(run_config, out / "runs" / name, name)
        else:
            pending[name] = run_config
    if pending and not tune_batch(task, out, pending, zn_result, stop_after):
        return None
    results_of = {m: [] for m in METHODS}
    histories = {m: [] for m in RUN_METHODS}
    for name, run_config in configs.items():
        method = run_config.swarm.method
        result = json.loads((out / "runs" / name / "result.json").read_text())
        history = json.loads((out / "runs" / name / "history.json").read_text())
        histories[method].append(history)
        results_of[method].append(
            {
                "seed": run_config.run.seed,
                "gains": result["gains"],
                # Each group's tuned filter Tf where it was tuned ([control] tune_derivative_tau).
                **({gainset.TAU_KEY: result[gainset.TAU_KEY]} if gainset.TAU_KEY in result else {}),
                "tune_itae": result["itae"],
                # Each swarm's best as scored while tuning, beside the other swarms' particles.
                "swarm_best_itae": {n: v[-1] for n, v in history["best"].items()},
                "wall_s": result["wall_s"],
                "run_dir": f"runs/{name}",
                **checks(run_config, task, result, zn_result),
            }
        )
    return results_of, histories


def checks(config, task, result: dict, zn_result: dict) -> dict:
    """A tuned set's stability margins, their flags, its disk margins and its gains at the box's
    bounds: as result.json holds them (`exojax.tuning.result.finished_result` writes them), else,
    for a run finished before they were kept, computed as it would have (the disk margins alone
    where only they are missing: a run kept before them)."""
    from exojax.control import disk_margins  # noqa: PLC0415
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.tuning import result as tuning_result  # noqa: PLC0415

    gains = gainset.from_json(result)
    if "margins" not in result:
        found = tuning_result.stability_margins(task, config, gains)
    else:
        found = {k: result[k] for k in ("margins", "margin_flags")}
        found["disk_margins"] = (
            result["disk_margins"]
            if "disk_margins" in result
            else disk_margins.of_task(task, gains, config.gait.period, config.zn)
        )
    at_bound = result.get("at_bound")
    if at_bound is None:
        at_bound = tuning_result.at_bound(config, gains.values, zn_result)
    return {**found, "at_bound": at_bound}


def tune_batch(task, out: pathlib.Path, configs: dict, zn_result: dict, stop_after) -> bool:
    """The tunes `configs` ({name: config}) iterated together by `exojax.tuning.loop`, one
    engine call per iteration, each ending where `exojax.tuning.run` ends it alone; their run
    directories runs/<name>/ written as `exojax.tuning.run` writes them. Checkpointed every
    iteration in batch/; False where `stop_after` ended them."""
    from exojax.core import gainset  # noqa: PLC0415
    from exojax.tuning import loop as tuning_loop  # noqa: PLC0415
    from exojax.tuning import on_task, tune, zn_stage  # noqa: PLC0415

    choices = prepare_runs(out, configs, zn_result)
    # What the runs share but method and seed: the engine, the sides.
    first = next(iter(configs.values()))
    centre = zn_stage.with_tau(
        zn_stage.zn_centre(zn_result, gainset.groups_of(first.run.sides)), first.control
    )
    # Every run is scored on the one task (scenario 0): runs as scenarios of one model.
    runs = [
        tuning_loop.Run(
            (0,), c.swarm, c.run.seed, centre, c.run.mode, tau_bounds=c.control.tau_bounds
        )
        for c in configs.values()
    ]
    batch = batch_directory(out, list(configs))
    say(f"{len(runs)} tunes ({', '.join(configs)}) in one engine call per iteration")
    label = f"tune ({len(runs)} runs together)"
    with batch.checkpoints() as checkpoints:
        outcomes = on_task.run(task, first, runs, checkpoints, first.run.backend, label, stop_after)
    if outcomes is None:
        return False
    for (name, run_config), outcome in zip(configs.items(), outcomes, strict=True):
        wall_s = outcome.history["elapsed_s"][-1]  # the batch's, shared by its runs
        folder = out / "runs" / name
        tune.write_outcome(folder, run_config, task, choices[name], outcome, zn_result, wall_s)
    return True


def prepare_runs(out: pathlib.Path, configs: dict, zn_result: dict) -> dict:
    """Each run directory as `exojax.tuning.run` prepares it (config.json, run.json, zn.json), or
    on a resume checked with its refusals (another configuration, a changed input file, another
    engine); {name: the engine's Choice}."""
    from exojax import tuning  # noqa: PLC0415
    from exojax.tuning import zn_stage as zn_record  # noqa: PLC0415

    choices = {}
    for name, run_config in configs.items():
        path = out / "runs" / name
        choices[name] = tuning.prepare(run_config, path, (path / "config.json").exists(), False)[1]
        if not zn_record.kept(path):
            zn_record.write(path, zn_result)
    return choices


def batch_directory(out: pathlib.Path, names: list[str]) -> lifecycle.RunDir:
    """batch/: the checkpoints of the tunes `names` iterated together, and runs.json naming them.
    A batch started for other runs (a resume with other --seeds) starts again: its runs end
    where they would have, only later."""
    batch = lifecycle.RunDir(out / "batch", ("runs.json", "checkpoints"), kind="batch")
    if batch.holds_run():
        stored = (batch.path / "runs.json").exists() and batch.read_json("runs.json")
        if not stored or stored.get("runs") != names:
            say("batch/ holds the tunes of other runs: starting the batch again")
            batch.clear()
    batch.start(force=False)
    batch.write_json("runs.json", {"runs": names})
    return batch
