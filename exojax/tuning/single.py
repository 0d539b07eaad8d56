"""The tuning driver: Ziegler-Nichols, then K swarm iterations, checkpointed every iteration.

A jitted iteration (evaluate every particle, then update the swarm) inside a plain Python loop
that checkpoints, records history and reports progress between iterations. On `mjx` the rollout
and the update are one jitted call; on `mujoco` the C engine scores the particles and the jitted
update runs on the host. `auto` takes the engine `exojax.engines.choice.choose_backend`
predicts to finish first; the run directory's files and refusals are `exojax.runs.run_dir`'s.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from exojax import config as cfg
from exojax import zn
from exojax.body.task import Task
from exojax.control import margin_floor, margins
from exojax.core import gainset, metrics
from exojax.core import loop as control_loop
from exojax.core.joints import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES
from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.optim import search_space, swarm
from exojax.runs import checkpoint, run_dir
from exojax.tuning import zn_stage

# Where the engine is chosen; kept under these names for the modules that read them here.
accelerator_present = engine_choice.accelerator_present
choose_backend = engine_choice.choose_backend
device_name = engine_choice.device_name
rollouts_per_iteration = engine_choice.rollouts_per_iteration
throughput_table = engine_choice.throughput_table


def make_iteration(
    task: Task, config: cfg.Config, backend: str, floor: margin_floor.MarginFloor | None = None
) -> tuple[Callable, Callable]:
    """`(iteration(state, key, k) -> (state, key, itae), score(state, gain sets (n, K, 3)))`.

    `score` returns (n, K).
    With a margin `floor` each rollout's fitness is its ITAE times the floor's factor of its
    gains (`exojax.control.margin_floor`), computed on the host from the state before the rollout (it
    depends on the gains alone); the ITAE returned stays the rollouts' own.
    Every iteration also rolls out the swarms' current bests together (the last row of its
    ITAE): in per-joint mode those bests were each scored beside other swarms' particles, never
    beside each other, and this is the only score of the set that will be used. Iteration k
    (0-based) reads the loop's measurement noise of stream `control_loop.tuning_stream(k)`, so a
    resumed run sees the noise an uninterrupted one did; `score` reads the evaluation stream.
    """
    mode, swarm_config = config.run.mode, config.swarm
    restarts = swarm_config.restarts

    def noise_of(k):
        return task.noise(control_loop.tuning_stream(k))

    def penalty_of(state):
        # The floor's factor of every rollout's gains, the bests rolled out together last
        # (their factor unused by the update); None without a floor, which leaves the fitness
        # the ITAE itself.
        if floor is None:
            return None
        gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
        rows = np.concatenate([np.asarray(gains, float), best_gains(state, config)[None]])
        return floor.factor(rows)

    key_score = jax.random.key(0)  # unused by the scores: the update's draws are discarded
    if backend == "mjx":
        from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415  (MJX loads only where it runs)

        groups = gainset.groups_of(config.run.sides)
        batch = rollouts_per_iteration(mode, swarm_config.particles, groups, restarts)
        device = rollout_mjx.put(task, config.run.mjx_impl, batch)
        rollout = jax.vmap(rollout_mjx.make_rollout(task), in_axes=(None, 0))

        @jax.jit
        def fused(device, state, key, penalty):
            key, key_update = jax.random.split(key)
            gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
            combined = bests(state, config)
            itae = rollout(device, jnp.concatenate([gains, combined[None]]))
            weighted = itae if penalty is None else itae * penalty
            fitness = swarm.to_fitness(weighted[:-1], mode, restarts)
            return swarm.update(key_update, state, fitness, swarm_config), key, itae

        # Arrays made on the host are uncommitted, the iteration's outputs committed to the
        # device, and jit compiles once for each: committing every input up front keeps the
        # whole run to one compiled program.
        target = jax.devices()[0]

        device = jax.device_put(device, target)

        def iteration(state, key, k=None):
            # k None: the evaluation stream, the device's own table.
            noisy = device
            if k is not None:
                noisy = rollout_mjx.with_noise(device, jax.device_put(noise_of(k), target))
            penalty = penalty_of(state)
            if penalty is not None:
                penalty = jnp.asarray(penalty, jnp.float32)
            return fused(noisy, *jax.device_put((state, key, penalty), target))

        def score(state, gain_sets):
            # Each set runs through the compiled iteration as a swarm whose every rollout is that
            # set (same shapes, so no second program is built); the update's draws are unused.
            out = []
            for gains in gain_sets:
                position, center = swarm.uniform_position(
                    jnp.asarray(gains, jnp.float32), mode, swarm_config.particles, restarts
                )
                state = state._replace(position=position, global_position=center)
                out.append(np.asarray(iteration(state, key_score)[2][0]))
            return np.stack(out)

        return iteration, score

    update = jax.jit(functools.partial(swarm.update, config=swarm_config))

    def host(state, key, k):
        key, key_update = jax.random.split(key)
        gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
        combined = bests(state, config)
        gains = np.asarray(jnp.concatenate([gains, combined[None]]), float)
        itae = rollout_mujoco.evaluate(task, gains, noise=noise_of(k))
        penalty = penalty_of(state)
        weighted = itae if penalty is None else itae * penalty
        fitness = swarm.to_fitness(jnp.asarray(weighted[:-1], jnp.float32), mode, restarts)
        return update(key_update, state, fitness), key, itae

    return host, lambda state, gains: rollout_mujoco.evaluate(task, np.asarray(gains, float))


def bests(state, config: cfg.Config) -> jax.Array:
    """The global best of every swarm as one gain set (K, 3); with restarts, every group's from
    the start that scored it lowest."""
    return swarm.best_set(
        state.global_position, config.run.mode, state.global_fitness, config.swarm.restarts
    )


def best_gains(state, config: cfg.Config) -> np.ndarray:
    """`bests` on the host, as float64."""
    return np.asarray(bests(state, config), dtype=float)


def swarm_names(mode: str, groups: int = 3) -> tuple[str, ...]:
    """History's name of each swarm: one per joint kind (3) or joint (6), or "total" for one."""
    return ("total",) if mode == "joint" else gainset.group_names(groups)


def controller(task: Task) -> dict:
    """The controller the gains were tuned in, beyond the gains: what a robot must reproduce."""
    joint = mujoco.mjtObj.mjOBJ_JOINT
    return {
        "control_period_s": task.control_dt,
        "physics_step_s": task.dt,
        "derivative_tau_s": task.control.derivative_tau,
        "objective": task.control.objective,
        "effort_weight": task.control.weight_of_effort,
        # The loop the gains were tuned in (exojax.control_loop): rate, delay, encoder, noise.
        "loop": dataclasses.asdict(task.loop),
        "antiwindup": "conditional_integration",
        "torque_limit_nm": dict(zip(JOINT_NAMES, map(float, task.adr.torque_limit), strict=True)),
        # The robot's own joint names (a user's MJCF names them), role by role.
        "joint_names": {
            role: mujoco.mj_id2name(task.mj_model, joint, int(j))
            for role, j in zip(JOINT_NAMES, task.adr.joint, strict=True)
        },
    }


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


def finished_result(
    config, task, choice, gains, itae, zn_itae, zn_result, wall_s, final_set: str
) -> dict:
    """result.json's content for the chosen set: `make_result`'s, then which candidate it was,
    why the engine, the controller it was tuned in and its stability margins."""
    result = make_result(config, choice.backend, gains, itae, zn_itae, zn_result, wall_s)
    result["final_set"] = final_set
    result["backend_why"] = choice.reason
    result["controller"] = controller(task)
    result.update(stability_margins(task, config, gains))
    floor = margin_floor.floor_of(task.control)
    if floor.on:
        result["margin_floor"] = floor_record(floor, result["margins"])
    return result


def floor_record(floor: margin_floor.Floor, by_group: dict) -> dict:
    """result.json's `margin_floor`: the floor the run was held to and whether the chosen set
    meets it, judged by its own margins (`margins`: refined crossings, every loop stable)."""
    return {
        "min_gain_margin_db": floor.min_gain_margin_db,
        "min_phase_margin_deg": floor.min_phase_margin_deg,
        "met": not margins.flags(by_group, floor.min_gain_margin_db, floor.min_phase_margin_deg),
    }


def stability_margins(task: Task, config: cfg.Config, gains) -> dict:
    """{"margins": per gain group, "margin_flags": lines}: the set's stability margins (see
    `exojax.control.margins`), each joint's loop linearised at poses of the configured gait."""
    found = margins.of_task(task, gains, config.gait.period, config.zn)
    return {"margins": found, "margin_flags": margins.flags(found)}


def make_result(config, backend, tuned, itae, zn_itae, zn_result, wall_s) -> dict:
    """result.json's content. Shared sides: gains and ITAE by joint kind (the contract's keys);
    separate sides: by joint, with `"sides": "separate"`. Z-N is by kind either way, its ITAE
    there summed over the legs."""
    zn_itae = np.asarray(zn_itae, float)
    zn_by_kind = metrics.per_kind(zn_itae) if len(zn_itae) == 6 else zn_itae
    result = {
        "method": config.swarm.method,
        "mode": config.run.mode,
        "backend": backend,
        "device": device_name(backend),
        "gains": gainset.from_array(tuned).to_dict(),
        "itae": gainset.named(itae, total=True),
        "zn": {
            kind: dict(zn_result[kind], itae=float(zn_by_kind[i]))
            for i, kind in enumerate(JOINT_KINDS)
        },
        "zn_itae": gainset.named(zn_itae, total=True),
        "iterations": config.swarm.iterations,
        "particles": config.swarm.particles,
        "restarts": config.swarm.restarts,
        "seed": config.run.seed,
        "wall_s": wall_s,
        "search_box": search_box(config.swarm),
        "at_bound": at_bound(config, tuned, zn_result),
        "above_zn": above_zn(itae, zn_itae),
    }
    if config.run.sides == "separate":
        result["sides"] = "separate"
    return result


def search_box(swarm_config) -> dict:
    """The box the gains were searched in, as factors of the Z-N gains."""
    if swarm_config.space == "linear":
        return {"space": "linear", "low": 0.0, "high": swarm_config.bound_scale}
    return {"space": "log", "low": swarm_config.bound_low, "high": swarm_config.bound_high}


def at_bound(config: cfg.Config, tuned, zn_result: dict) -> list[list[str]]:
    """`[group, gain]` for every tuned gain within 2 % of its box's bound (see
    `search_space.at_bound`): the optimum may lie outside the box."""
    groups = len(tuned)
    center = gainset.GainSet(zn.zn_array(zn_result)).as_groups(groups).values
    lower, upper = search_space.bounds(np.asarray(center, float), config.swarm)
    near = np.logical_or(*search_space.at_bound(np.asarray(tuned, float), lower, upper))
    return [
        [group, gain]
        for group, row in zip(gainset.group_names(groups), near, strict=True)
        for gain, flag in zip(GAIN_NAMES, row, strict=True)
        if flag
    ]


def above_zn(itae, zn_itae) -> list[str]:
    """The groups (joint kinds, or joints) whose tuned ITAE ends above their Z-N ITAE: the final
    set is chosen by its total, so one group may pay for another."""
    names = gainset.group_names(len(itae))
    return [n for n, t, z in zip(names, itae, zn_itae, strict=True) if float(t) > float(z)]
