"""The tuning driver: Ziegler-Nichols, then K swarm iterations, checkpointed every iteration.

A tune is the one run of `exojax.tuning.loop` in a run directory: each iteration the engine scores
every rollout, then one jitted update per group of swarms runs, and the loop checkpoints, records
history and reports progress between iterations. `auto` takes the engine
`exojax.engines.choice.choose_backend` predicts to finish first; the run directory's files and
refusals are `exojax.runs.run_dir`'s.
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable

import jax
import numpy as np

from exojax import config as cfg
from exojax import zn
from exojax.body import uncertainty
from exojax.body.task import Task
from exojax.control import margin_floor
from exojax.core import gainset
from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs import lock, run_dir
from exojax.tuning import loop, zn_stage
from exojax.tuning import result as result_json
from exojax.tuning.state import Run, swarm_names


@lock.owning
def run(
    config: cfg.Config,
    out: pathlib.Path,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int, int, dict, float], None] | None = None,
    stop_after: int | None = None,
    zn_result: dict | None = None,
    zn_progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Tune, writing the run directory; returns result.json's content.

    Stages: check (refusals, the task, the engine; nothing written), start (config.json,
    run.json and Z-N up to zn.json; a user error there puts the directory back as it was, the run
    `force` replaces included: `exojax.runs.lifecycle.RunDir.starting`), seed (the swarms), iterate
    (checkpointed every iteration) and finish (re-score the candidates, write the outputs).

    Args:
        stop_after: end (as if killed) after this many iterations of this invocation: for tests.
        zn_result: a Z-N result to seed from (as `zn.run_zn` returns it), so that several runs
            share one Z-N stage; None runs the stage (or reads the run's zn.json on resume).
        progress: called after every iteration with (k, K, best ITAE per swarm, seconds).
        zn_progress: called by the Z-N stage after each joint kind (see `zn.run_zn`).
    """
    out = pathlib.Path(out)
    task, choice = _checked(config, out, resume, force)
    # On the C engine the swarm's small updates run on the host's CPU even where JAX sees an
    # accelerator: there each would be a kernel launch and a copy back, every iteration.
    where = jax.devices("cpu")[0] if choice.backend == "mujoco" else None
    with jax.default_device(where):
        started = time.perf_counter()
        # Z-N can still refuse the run once its record is written (no sustained oscillation):
        # a run it replaces is put back then, and deleted only once zn.json is written.
        with run_dir.directory(out).starting(resume):
            if not resume:
                run_dir.record(out, config, choice)
            zn_result = _zn_stage(out, task, config, zn_result, zn_progress)
        return _run(config, out, task, choice, zn_result, started, stop_after, progress)


def _run(config, out, task, choice, zn_result, started, stop_after, progress) -> dict:
    """`run` past its first stage: the one run of `exojax.tuning.loop` seeded from Z-N, then
    its outputs."""
    # Z-N is per joint kind: with the sides apart, its gains seed both sides; a tuned filter's
    # Tf is centred on derivative_tau.
    zn_gains = zn_stage.with_tau(
        zn_stage.zn_centre(zn_result, gainset.groups_of(config.run.sides)), config.control
    )
    tasks, one, floors = _scenarios(config, task, zn_gains)
    names = swarm_names(config.run.mode, len(zn_gains))

    def report(k, total, seconds, bests):
        if progress is not None:  # (k, K, best per swarm, seconds this iteration)
            progress(k, total, dict(zip(names, map(float, bests[0]), strict=True)), seconds)

    with run_dir.directory(out).checkpoints() as checkpoints:
        outcomes = loop.run(
            tasks,
            [one],
            checkpoints,
            choice.backend,
            config.run.mjx_impl,
            report,
            stop_after,
            floors=floors,
            origin=started,
        )
    if outcomes is None:  # stop_after: end as if killed here
        return {}
    (outcome,) = outcomes
    # Time spent by earlier invocations of a resumed run (the pause between is not counted).
    first = outcome.first_iteration
    earlier = outcome.history["elapsed_s"][first - 1] if first else 0.0
    wall_s = time.perf_counter() - started + earlier
    return write_outcome(out, config, task, choice, outcome, zn_result, wall_s)


def _scenarios(config: cfg.Config, task: Task, zn_gains):
    """The tune's scenarios, its one run and their margin floors: the exact model alone, or with
    `[uncertainty] draws = E` the E worlds drawn once from the run's seed (the same for every
    particle and iteration, and for a resumed run; `exojax.body.uncertainty`), the run's fitness
    their aggregate (`[uncertainty] aggregate`), as the cohort's robust set over its patients,
    and with a margin floor each world's loops linearised, the set held by the worst of them."""
    u = config.uncertainty
    if not u.on:
        floor = margin_floor.MarginFloor.of_task(task, config.gait.period, config.zn)
        one = Run(
            (0,),
            config.swarm,
            config.run.seed,
            zn_gains,
            config.run.mode,
            tau_bounds=config.control.tau_bounds,
        )
        return [task], one, [floor]
    seed = uncertainty.world_seed(u, config.run.seed)
    _, tasks = uncertainty.worlds_of(task, u, seed, uncertainty.TUNING, u.draws)
    one = Run(
        tuple(range(u.draws)),
        config.swarm,
        config.run.seed,
        zn_gains,
        config.run.mode,
        u.aggregate,
        u.alpha,
        config.control.tau_bounds,
        u.floor_over,
    )
    floors = [
        margin_floor.MarginFloor.of_task(
            uncertainty.without_weak_side(t, task.mj_model), config.gait.period, config.zn
        )
        for t in tasks
    ]
    return tasks, one, floors


def write_outcome(out: pathlib.Path, config, task, choice, outcome, zn_result, wall_s) -> dict:
    """A finished run's outputs in its directory `out` (result.json, history.json, gains.yaml,
    the figure) from its `exojax.tuning.loop.Outcome`; result.json's content."""
    result = result_json.finished_result(
        config,
        task,
        choice,
        outcome.gains,
        outcome.itae,
        outcome.zn_itae,
        zn_result,
        wall_s,
        outcome.final_set,
    )
    if config.uncertainty.on:  # each group's ITAE above is its aggregate over the worlds
        u = config.uncertainty
        per_world = np.asarray(outcome.per_scenario_itae, float)  # (worlds, K)
        result["uncertainty"] = {
            "draws": u.draws,
            "aggregate": u.aggregate,
            "alpha": u.alpha,
            "seed": uncertainty.world_seed(u, config.run.seed),
            "itae_per_world": [[float(x) for x in row] for row in per_world],
            "itae_total_per_world": [float(x) for x in per_world.sum(axis=-1)],
        }
    run_dir.write(out, result, outcome.history)
    return result


def prepare(config: cfg.Config, out: pathlib.Path, resume: bool, force: bool):
    """Refuse what cannot run before a file is written; the task, the engine (a Choice), and
    the run directory (config.json and run.json written, or a resume's checked), as `run`
    prepares it: for runs tuned elsewhere (`exojax.experiments.compare`)."""
    task, choice = _checked(config, out, resume, force)
    if not resume:
        run_dir.directory(out).start(force)
        run_dir.record(out, config, choice)
    return task, choice


def _checked(config: cfg.Config, out: pathlib.Path, resume: bool, force: bool):
    """Refuse what cannot run, writing nothing; the task and the engine (a Choice)."""
    run_dir.check(out, resume, force)
    task = cfg.build_task(config)
    zn.plans(task.mj_model, config.zn)  # Z-N's settings checked on the model before any write
    started_on = run_dir.started_backend(out) if resume else None
    # E worlds: E rollouts of every particle in one call.
    worlds = max(1, config.uncertainty.draws)
    choice = engine_choice.choose_backend(config, task.steps, started_on, runs=worlds)
    if choice.backend == "mjx":
        cfg.require_mjx_impl(config.run.mjx_impl)
        if config.uncertainty.on and config.uncertainty.varies_loop:
            raise cfg.ConfigError(
                "uncertainty.delay_periods and uncertainty.noise_std give each world its own "
                'loop, which MJX cannot batch: set run.backend = "mujoco", or keep them nominal'
            )
    elif config.uncertainty.on:  # the C engine: worlds of their own loop need the native one
        rollout_mujoco.require_world_loops(config.uncertainty.varies_loop)
    if config.uncertainty.on:  # every range has something to act on in the model
        uncertainty.check_model(task.mj_model, config.uncertainty)
    cfg.require_method(config.swarm.method)
    if resume:
        run_dir.check_resume(out, config, choice)
    return task, choice


def _zn_stage(out: pathlib.Path, task: Task, config: cfg.Config, zn_result, progress) -> dict:
    """The run's Z-N result: its zn.json where it has one, else the one given, else computed."""
    return zn_stage.cached(
        out, lambda: zn_result or zn.run_zn(task.mj_model, config.zn, progress=progress)
    )
