"""The tuning driver: Ziegler-Nichols, then K swarm iterations, checkpointed every iteration.

A jitted iteration (evaluate every particle, then update the swarm) inside a plain Python loop
that checkpoints, records history and reports progress between iterations. On `mjx` the rollout
and the update are one jitted call; on `mujoco` the C engine scores the particles and the jitted
update runs on the host. `auto` takes the engine `exojax.engine_choice` predicts to finish first;
the run directory's files and refusals are `exojax.run_dir`'s.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from exojax import JOINT_KINDS, checkpoint, engine_choice, rollout_mujoco, run_dir, swarm, zn
from exojax import config as cfg
from exojax.task import Task

# Measured throughput per accelerator, condensed from benchmarks/results.json.
THROUGHPUT = pathlib.Path(__file__).with_name("throughput.json")


def accelerator_present() -> bool:
    return jax.default_backend() != "cpu"


def rollouts_per_iteration(mode: str, particles: int) -> int:
    """The batch of one iteration: every particle's rollout and the swarms' bests together."""
    return (3 if mode == "cooperative" else 1) * particles + 1


def throughput_table() -> dict:
    """Measured throughput per accelerator (see `exojax.engine_choice`); {} if none is kept."""
    return json.loads(THROUGHPUT.read_text()) if THROUGHPUT.exists() else {}


def choose_backend(
    config: cfg.Config, steps: int, started_on: str | None = None
) -> engine_choice.Choice:
    """The engine to tune on: the one asked for, the one a resumed run started on, or for `auto`
    the one predicted to finish the run's iterations (of `steps` each) first on this machine."""
    asked = config.run.backend
    if asked != "auto":
        return engine_choice.Choice(asked, "asked for", {})
    if started_on is not None:
        # A resumed run stays on its engine: float32 MJX and the float64 C engine take
        # different paths, and only the same engine ends where the run would have.
        return engine_choice.Choice(started_on, "the run was started on it", {})
    impl = config.run.mjx_impl
    accelerator = device_name("mjx") if accelerator_present() else None
    return engine_choice.choose(
        engine_choice.figures_of(throughput_table(), impl),
        None if accelerator is None else engine_choice.table_key(accelerator, impl),
        rollouts_per_iteration(config.run.mode, config.swarm.particles),
        steps,
        config.swarm.iterations,
        os.cpu_count() or 1,
    )


def device_name(backend: str) -> str:
    if backend == "mjx":
        d = jax.devices()[0]
        return f"{d.platform}:{getattr(d, 'device_kind', d.platform)}"
    return f"cpu:{os.cpu_count()} cores (MuJoCo C engine)"


def make_iteration(task: Task, config: cfg.Config, backend: str) -> tuple[Callable, Callable]:
    """`(iteration(state, key) -> (state, key, itae), score(state, gain sets) -> (n, 3))`.

    Every iteration also rolls out the swarms' current bests together (the last row of its
    ITAE): in per-joint mode those bests were each scored beside other swarms' particles, never
    beside each other, and this is the only score of the set that will be used.
    """
    mode, swarm_config = config.run.mode, config.swarm
    key_score = jax.random.key(0)  # unused by the scores: the update's draws are discarded
    if backend == "mjx":
        from exojax import rollout_mjx  # noqa: PLC0415  (MJX loads only where it runs)

        batch = rollouts_per_iteration(mode, swarm_config.particles)
        device = rollout_mjx.put(task, config.run.mjx_impl, batch)
        rollout = jax.vmap(rollout_mjx.make_rollout(task), in_axes=(None, 0))

        @jax.jit
        def fused(device, state, key):
            key, key_update = jax.random.split(key)
            gains = swarm.to_gains(state.position, mode, state.global_position)
            combined = swarm.best_set(state.global_position, mode)
            itae = rollout(device, jnp.concatenate([gains, combined[None]]))
            fitness = swarm.to_fitness(itae[:-1], mode)
            return swarm.update(key_update, state, fitness, swarm_config), key, itae

        # Arrays made on the host are uncommitted, the iteration's outputs committed to the
        # device, and jit compiles once for each: committing every input up front keeps the
        # whole run to one compiled program.
        target = jax.devices()[0]

        def iteration(state, key):
            return fused(device, *jax.device_put((state, key), target))

        def score(state, gain_sets):
            # Each set runs through the compiled iteration as a swarm whose every rollout is that
            # set (same shapes, so no second program is built); the update's draws are unused.
            out = []
            for gains in gain_sets:
                position, center = swarm.uniform_position(
                    jnp.asarray(gains, jnp.float32), mode, swarm_config.particles
                )
                state = state._replace(position=position, global_position=center)
                out.append(np.asarray(iteration(state, key_score)[2][0]))
            return np.stack(out)

        return iteration, score

    update = jax.jit(functools.partial(swarm.update, config=swarm_config))

    def host(state, key):
        key, key_update = jax.random.split(key)
        gains = swarm.to_gains(state.position, mode, state.global_position)
        combined = swarm.best_set(state.global_position, mode)
        gains = np.asarray(jnp.concatenate([gains, combined[None]]), float)
        itae = rollout_mujoco.evaluate(task, gains)
        fitness = swarm.to_fitness(jnp.asarray(itae[:-1], jnp.float32), mode)
        return update(key_update, state, fitness), key, itae

    return host, lambda state, gains: rollout_mujoco.evaluate(task, np.asarray(gains, float))


def best_gains(state: swarm.SwarmState, mode: str) -> np.ndarray:
    """The global best of every swarm as one gain set (3, 3)."""
    return np.asarray(swarm.best_set(state.global_position, mode), dtype=float)


def swarm_names(mode: str) -> tuple[str, ...]:
    return ("total",) if mode == "joint" else JOINT_KINDS


def run(
    config: cfg.Config,
    out: pathlib.Path,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int, int, dict, float], None] | None = None,
    stop_after: int | None = None,
    zn_result: dict | None = None,
) -> dict:
    """Tune, writing the run directory; returns result.json's content.

    Args:
        stop_after: end (as if killed) after this many iterations of this invocation: for tests.
        zn_result: a Z-N result to seed from (as `zn.run_zn` returns it), so that several runs
            share one Z-N stage; None runs the stage (or reads the run's zn.json on resume).
    """
    out = pathlib.Path(out)
    run_dir.check(out, resume, force)
    task = cfg.build_task(config)
    zn.plans(task.mj_model, config.zn)  # Z-N's settings checked on the model before any write
    choice = choose_backend(config, task.steps, run_dir.started_backend(out) if resume else None)
    backend = choice.backend
    if backend == "mjx":
        cfg.require_mjx_impl(config.run.mjx_impl)
    run_dir.prepare(out, config, choice, resume, force)
    started = time.perf_counter()
    mode, swarm_config = config.run.mode, config.swarm

    if (out / "zn.json").exists():
        zn_result = json.loads((out / "zn.json").read_text())
    else:
        zn_result = zn_result or zn.run_zn(task.mj_model, config.zn)
        (out / "zn.json").write_text(json.dumps(zn_result, indent=2) + "\n")
    zn_gains = zn.zn_array(zn_result)

    key = jax.random.key(config.run.seed)
    key, key_init = jax.random.split(key)
    center = jnp.asarray(swarm.swarm_center(jnp.asarray(zn_gains, jnp.float32), mode))
    state = swarm.init(key_init, center, swarm_config)
    w_of, c1_of, c2_of = swarm.schedules(swarm_config)
    names = swarm_names(mode)
    history = {
        "best": {n: [] for n in names},
        "combined": [],
        "w": [],
        "c1": [],
        "c2": [],
        "iteration_s": [],
        "elapsed_s": [],
    }
    # The lowest-total gain set yet rolled out as one set (the first is Z-N itself).
    # float64 whatever the engine, so that a restored record compares as the live one did.
    combined = {"gains": np.asarray(zn_gains, np.float32), "itae": np.full(3, np.inf)}

    def snapshot():
        return {"swarm": state, "key": checkpoint.key_data(key), "combined": combined}

    checkpoints = checkpoint.Checkpoints(out / "checkpoints")
    try:
        start = 0
        if (last := checkpoints.latest()) is not None:
            restored, history = checkpoints.restore(last, snapshot())
            state = swarm.SwarmState(*restored["swarm"])
            key = jax.random.wrap_key_data(jnp.asarray(restored["key"]))
            combined = {k: np.asarray(v) for k, v in restored["combined"].items()}
            start = last + 1
        # Time spent by earlier invocations of a resumed run (the pause between is not counted).
        earlier = history["elapsed_s"][-1] if history.get("elapsed_s") else 0.0
        iteration, score = make_iteration(task, config, backend)
        total = swarm_config.iterations
        last = total if stop_after is None else min(total, start + stop_after)

        def launch(k, state, key):
            # The bests fed to iteration k (on the device, not waited for) and its outputs.
            return (state.global_position, iteration(state, key)) if k < last else None

        # On MJX iteration k+1 is queued on the device before iteration k's results are read
        # back and checkpointed: JAX dispatches asynchronously, so this host work overlaps the
        # device's next rollout instead of stalling it. The C engine's iteration runs where it
        # is called, so there it comes after the checkpoint (a kill loses no finished iteration).
        ahead = backend == "mjx"
        tick = time.perf_counter()
        pending = launch(start, state, key)
        for k in range(start, total):
            if pending is None:  # stop_after: end as if killed here
                return {}
            positions_before, (state, key, itae) = pending
            if ahead:
                pending = launch(k + 1, state, key)
            together = np.asarray(itae[-1], np.float64)  # waits for iteration k
            if together.sum() < combined["itae"].sum():
                bests_before = np.asarray(swarm.best_set(positions_before, mode), np.float32)
                combined = {"gains": bests_before, "itae": together}
            history["combined"].append(float(combined["itae"].sum()))
            best = dict(zip(names, map(float, np.asarray(state.global_fitness)), strict=True))
            for n in names:
                history["best"][n].append(best[n])
            w, c1, c2 = (float(f(k)) for f in (w_of, c1_of, c2_of))
            history["w"].append(w)
            history["c1"].append(c1)
            history["c2"].append(c2)
            # Wall time between iterations' completions: what an iteration costs the run.
            now = time.perf_counter()
            seconds, tick = now - tick, now
            history["iteration_s"].append(seconds)
            history["elapsed_s"].append(earlier + now - started)
            checkpoints.save(k, snapshot(), history)
            if progress is not None:  # (k, K, best per swarm, seconds this iteration)
                progress(k + 1, total, best, seconds)
            if not ahead:
                pending = launch(k + 1, state, key)
    finally:
        checkpoints.close()

    # The result is the better (in total ITAE) of the swarms' final bests, whose last update
    # no rollout has seen together, and the best set that was rolled out together; both, and
    # Z-N, are re-scored here so that result.json holds the chosen set's own figures.
    final = best_gains(state, mode)
    candidates = [final, np.asarray(combined["gains"], float), zn_gains]
    itae = score(state, candidates)
    chosen = int(np.argmin(itae[:2].sum(axis=1)))
    result = make_result(
        config,
        backend,
        candidates[chosen],
        itae[chosen],
        itae[2],
        zn_result,
        earlier + time.perf_counter() - started,
    )
    result["final_set"] = ("swarm bests", "best rolled out together")[chosen]
    result["backend_why"] = choice.reason
    run_dir.write(out, result, history)
    return result


def _itae_dict(itae) -> dict:
    values = dict(zip(JOINT_KINDS, map(float, itae), strict=True))
    values["total"] = float(np.sum(itae))
    return values


def gains_dict(gains: np.ndarray) -> dict:
    return {
        kind: {"kp": float(g[0]), "ki": float(g[1]), "kd": float(g[2])}
        for kind, g in zip(JOINT_KINDS, gains, strict=True)
    }


def make_result(config, backend, tuned, itae, zn_itae, zn_result, wall_s) -> dict:
    zn_with_itae = {
        k: dict(v, itae=float(zn_itae[i]))
        for i, (k, v) in enumerate((k, zn_result[k]) for k in JOINT_KINDS)
    }
    return {
        "method": config.swarm.method,
        "mode": config.run.mode,
        "backend": backend,
        "device": device_name(backend),
        "gains": gains_dict(tuned),
        "itae": _itae_dict(itae),
        "zn": zn_with_itae,
        "zn_itae": _itae_dict(zn_itae),
        "iterations": config.swarm.iterations,
        "particles": config.swarm.particles,
        "seed": config.run.seed,
        "wall_s": wall_s,
    }
