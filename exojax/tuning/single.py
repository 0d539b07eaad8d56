"""The tuning driver: Ziegler-Nichols, then K swarm iterations, checkpointed every iteration.

A jitted iteration (evaluate every particle, then update the swarm) inside a plain Python loop
that checkpoints, records history and reports progress between iterations. On `mjx` the rollout
and the update are one jitted call; on `mujoco` the C engine scores the particles and the jitted
update runs on the host. `auto` takes the engine `exojax.engines.choice.choose_backend`
predicts to finish first; the run directory's files and refusals are `exojax.runs.run_dir`'s.
"""

from __future__ import annotations

import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from exojax import config as cfg
from exojax import zn
from exojax.body.task import Task
from exojax.control import margin_floor
from exojax.core import gainset
from exojax.engines import choice as engine_choice
from exojax.optim import swarm
from exojax.runs import checkpoint, run_dir
from exojax.tuning import result as result_json
from exojax.tuning import zn_stage
from exojax.tuning.iteration import best_gains, bests, make_iteration

# The result's parts, kept under these names for the modules that read them here.
above_zn = result_json.above_zn
at_bound = result_json.at_bound
controller = result_json.controller
finished_result = result_json.finished_result
floor_record = result_json.floor_record
make_result = result_json.make_result
search_box = result_json.search_box
stability_margins = result_json.stability_margins

# Where the engine is chosen; kept under these names for the modules that read them here.
accelerator_present = engine_choice.accelerator_present
choose_backend = engine_choice.choose_backend
device_name = engine_choice.device_name
rollouts_per_iteration = engine_choice.rollouts_per_iteration
throughput_table = engine_choice.throughput_table


def swarm_names(mode: str, groups: int = 3) -> tuple[str, ...]:
    """History's name of each swarm: one per joint kind (3) or joint (6), or "total" for one."""
    return ("total",) if mode == "joint" else gainset.group_names(groups)


def empty_history(names) -> dict:
    """history.json's lists before the first iteration, for swarms named `names`."""
    keys = ("combined", "w", "c1", "c2", "iteration_s", "elapsed_s")
    return {"best": {n: [] for n in names}, **{k: [] for k in keys}}


class _Loop:
    """What the iterations carry and every checkpoint holds: the swarms, the key, the best set
    rolled out together, and the history (saved beside the checkpoint)."""

    def __init__(
        self,
        config: cfg.Config,
        zn_gains: np.ndarray,
        floor: margin_floor.MarginFloor | None = None,
    ):
        mode, groups = config.run.mode, len(zn_gains)
        self.floor = floor  # sets are compared by ITAE times its factor, where there is one
        key = jax.random.key(config.run.seed)
        key, key_init = jax.random.split(key)
        center = jnp.asarray(swarm.swarm_center(jnp.asarray(zn_gains, jnp.float32), mode))
        self.state = swarm.init(key_init, center, config.swarm)
        self.key = key
        # The lowest-total gain set yet rolled out as one set (the first is Z-N itself). Its ITAE
        # is float64 whatever the engine, so that a restored record compares as the live one did.
        self.combined = {"gains": np.asarray(zn_gains, np.float32), "itae": np.full(groups, np.inf)}
        self.names = swarm_names(mode, groups)
        self.history = empty_history(self.names)

    def snapshot(self) -> dict:
        return {
            "swarm": self.state,
            "key": checkpoint.key_data(self.key),
            "combined": self.combined,
        }

    def restore(self, checkpoints: checkpoint.Checkpoints) -> int:
        """Take the last checkpoint's state, if there is one; the first iteration left to run."""
        last = checkpoints.latest()
        if last is None:
            return 0
        restored, self.history = checkpoints.restore(last, self.snapshot())
        # The restored leaves in the live state's structure: a SwarmState, or a CMAState with
        # evosax's state inside, whichever the run's method started.
        self.state = jax.tree.unflatten(
            jax.tree.structure(self.state), jax.tree.leaves(restored["swarm"])
        )
        self.key = jax.random.wrap_key_data(jnp.asarray(restored["key"]))
        self.combined = {k: np.asarray(v) for k, v in restored["combined"].items()}
        return last + 1

    def weighted_total(self, gains, itae) -> float:
        """A set's total ITAE, each group's times the floor's factor where there is a floor."""
        if self.floor is None:
            return itae.sum()
        return self.floor.weighted_total(gains, itae)

    def record(self, k: int, config: cfg.Config, bests_before, together, seconds, elapsed):
        """Iteration k's history: the swarms' bests (their fitness: the ITAE times the margin
        floor's factor, where there is a floor), the best set rolled out together (its own ITAE,
        chosen by the weighted total), w c1 c2
        (None for CMA-ES, which has no such coefficients). `bests_before` is the gain set the
        iteration rolled out together (`bests` of the state it started from)."""
        if self.weighted_total(bests_before, together) < self.weighted_total(
            self.combined["gains"], self.combined["itae"]
        ):
            self.combined = {"gains": np.asarray(bests_before, np.float32), "itae": together}
        history = self.history
        history["combined"].append(float(self.combined["itae"].sum()))
        fitness = swarm.best_fitness_per_group(self.state.global_fitness, config.swarm.restarts)
        best = dict(zip(self.names, map(float, np.asarray(fitness)), strict=True))
        for n in self.names:
            history["best"][n].append(best[n])
        if config.swarm.method in swarm.SWARM_METHODS:
            coefficients = [float(s(k)) for s in swarm.schedules(config.swarm)]
        else:
            coefficients = [None] * 3
        for name, value in zip(("w", "c1", "c2"), coefficients, strict=True):
            history[name].append(value)
        history["iteration_s"].append(seconds)
        history["elapsed_s"].append(elapsed)
        return best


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
    `force` replaces included: `lifecycle.RunDir.starting`), seed (the swarms), iterate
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
    """`run` past its first stage: seed the swarms from Z-N, iterate, finish."""
    # Z-N is per joint kind: with the sides apart, its gains seed both sides.
    zn_gains = gainset.GainSet(zn.zn_array(zn_result))
    zn_gains = zn_gains.as_groups(gainset.groups_of(config.run.sides)).values
    floor = margin_floor.MarginFloor.of_task(task, config.gait.period, config.zn)
    loop = _Loop(config, zn_gains, floor)
    iteration, score = make_iteration(task, config, choice.backend, floor)
    with run_dir.directory(out).checkpoints() as checkpoints:
        start = loop.restore(checkpoints)
        # Time spent by earlier invocations of a resumed run (the pause between is not counted).
        elapsed = loop.history["elapsed_s"]
        earlier = elapsed[-1] if elapsed else 0.0
        origin = started - earlier
        finished = _iterate(
            loop,
            iteration,
            checkpoints,
            config,
            choice.backend,
            start,
            stop_after,
            progress,
            origin,
        )
    if not finished:  # stop_after: end as if killed here
        return {}
    wall_s = time.perf_counter() - origin
    return _finish(out, loop, score, config, task, choice, zn_gains, zn_result, wall_s)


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
    choice = engine_choice.choose_backend(config, task.steps, started_on)
    if choice.backend == "mjx":
        cfg.require_mjx_impl(config.run.mjx_impl)
    cfg.require_method(config.swarm.method)
    if resume:
        run_dir.check_resume(out, config, choice)
    return task, choice


def _zn_stage(out: pathlib.Path, task: Task, config: cfg.Config, zn_result, progress) -> dict:
    """The run's Z-N result: its zn.json where it has one, else the one given, else computed."""
    return zn_stage.cached(
        out, lambda: zn_result or zn.run_zn(task.mj_model, config.zn, progress=progress)
    )


def _iterate(
    loop, iteration, checkpoints, config, backend, start, stop_after, progress, origin
) -> bool:
    """Iterations `start` .. K - 1, checkpointed; False where `stop_after` ended them first.

    `origin` is the perf_counter at which the run's first invocation would have started, so
    that history's elapsed time adds up across a resume.
    """
    total = config.swarm.iterations
    last = total if stop_after is None else min(total, start + stop_after)

    def launch(k, state, key):
        # The bests fed to iteration k (on the device, not waited for) and its outputs.
        return (bests(state, config), iteration(state, key, k)) if k < last else None

    # On MJX iteration k+1 is queued on the device before iteration k's results are read back
    # and checkpointed: JAX dispatches asynchronously, so this host work overlaps the device's
    # next rollout instead of stalling it. The C engine's iteration runs where it is called, so
    # there it comes after the checkpoint (a kill loses no finished iteration).
    ahead = backend == "mjx"
    tick = time.perf_counter()
    pending = launch(start, loop.state, loop.key)
    for k in range(start, total):
        if pending is None:
            return False
        positions_before, (loop.state, loop.key, itae) = pending
        if ahead:
            pending = launch(k + 1, loop.state, loop.key)
        together = np.asarray(itae[-1], np.float64)  # waits for iteration k
        # Wall time between iterations' completions: what an iteration costs the run.
        now = time.perf_counter()
        seconds, tick = now - tick, now
        best = loop.record(k, config, positions_before, together, seconds, now - origin)
        checkpoints.save(k, loop.snapshot(), loop.history)
        if progress is not None:  # (k, K, best per swarm, seconds this iteration)
            progress(k + 1, total, best, seconds)
        if not ahead:
            pending = launch(k + 1, loop.state, loop.key)
    return True


def _finish(out, loop, score, config, task, choice, zn_gains, zn_result, wall_s) -> dict:
    """The result: the better (in total ITAE) of the swarms' final bests, whose last update no
    rollout has seen together, and the best set that was rolled out together; both, and Z-N,
    are re-scored here so that result.json holds the chosen set's own figures."""
    final = best_gains(loop.state, config)
    candidates = [final, np.asarray(loop.combined["gains"], float), zn_gains]
    itae = score(loop.state, candidates)
    weighted = itae if loop.floor is None else itae * loop.floor.factor(np.stack(candidates))
    chosen = int(np.argmin(weighted[:2].sum(axis=1)))
    result = finished_result(
        config,
        task,
        choice,
        candidates[chosen],
        itae[chosen],
        itae[2],
        zn_result,
        wall_s,
        ("swarm bests", "best rolled out together")[chosen],
    )
    run_dir.write(out, result, loop.history)
    return result
