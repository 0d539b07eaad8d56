"""The throughput rows: MJX and the C engine at each batch, physics steps per second counting
every particle; beside each C-engine row, timed in turn with it, the open-loop physics floor
(MuJoCo's own threaded `mujoco.rollout` of the same model, batch and horizon)."""

from __future__ import annotations

import contextlib
import os
import time

import numpy as np

from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench.measure import (
    BASE_GAINS,
    interleaved_medians,
    median_time,
    particle_gains,
)

GPU_BATCHES = [30, 256, 1024, 4096, 16384]
CPU_ONLY_BATCHES = [30, 256]  # MJX on a CPU: 16384 simulations would take hours


def bench_mjx(
    task, batches, repeats, unroll=1, precision="highest", impl="jax", save=lambda rows: None
) -> list[dict]:
    import jax.numpy as jnp  # noqa: PLC0415

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    device = rollout_mjx.put(task) if impl == "jax" else None
    evaluate = rollout_mjx.make_evaluate(task, unroll=unroll, precision=precision)
    device_label = engine_choice.device_name("mjx")
    rows = []
    for n in batches:
        if impl != "jax":  # buffers sized for the batch
            device = rollout_mjx.put(task, impl, batch=n)
        gains = jnp.asarray(particle_gains(n), jnp.float32)
        start = time.perf_counter()
        itae = evaluate(device, gains).block_until_ready()
        first = time.perf_counter() - start
        wall = median_time(lambda d=device, g=gains: evaluate(d, g).block_until_ready(), repeats)
        rows.append(
            {
                "backend": "mjx",
                "device": device_label,
                "batch": n,
                "steps": task.steps,
                "wall_s": wall,
                "first_call_s": first,
                "steps_per_s": n * task.steps / wall,
                "step_latency_us": wall / task.steps * 1e6,
                "unroll": unroll,
                "matmul_precision": precision,
                "mjx_impl": impl,
                "finite_fraction": float(np.isfinite(np.asarray(itae)).all(axis=1).mean()),
                # To see that a speed variant (solver options, say) kept the answers.
                "itae_median": np.median(np.asarray(itae), axis=0).tolist(),
            }
        )
        save(rows)
        print(
            f"mjx    batch {n:6d}: {rows[-1]['steps_per_s']:12.0f} steps/s "
            f"(first call {first:.1f} s)",
            flush=True,
        )
    return rows


def open_loop_controls(task) -> np.ndarray:
    """(T, nu) controls for the physics floor: exojax's own commands for the base gains, so the
    open-loop rollout walks the same gait with the same contacts."""
    ctrl = np.zeros((task.steps, task.mj_model.nu))
    ctrl[:, task.adr.actuator] = rollout_mujoco.traces(task, BASE_GAINS)["ctrl"]
    return ctrl


@contextlib.contextmanager
def open_loop_rollout(task, n: int, controls: np.ndarray):
    """A call running MuJoCo's own threaded open-loop rollout (`mujoco.rollout`) of n simulations
    over the task's horizon, one thread a core: the physics alone, no controller."""
    import mujoco  # noqa: PLC0415
    from mujoco import rollout  # noqa: PLC0415

    m = task.mj_model
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = task.qpos0, task.qvel0
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    initial = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, data, initial, spec)
    initial = np.tile(initial, (n, 1))
    control = np.ascontiguousarray(np.broadcast_to(controls, (n, *controls.shape)))
    datas = [mujoco.MjData(m) for _ in range(os.cpu_count() or 1)]
    state = np.zeros((n, task.steps, initial.shape[1]))  # outputs reused by every call
    sensordata = np.zeros((n, task.steps, m.nsensordata))
    with rollout.Rollout(nthread=len(datas)) as pool:
        yield lambda: pool.rollout(m, datas, initial, control, state=state, sensordata=sensordata)


def _c_row(backend, device, n, steps, wall) -> dict:
    return {
        "backend": backend,
        "device": device,
        "batch": n,
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": n * steps / wall,
        "step_latency_us": wall / steps * 1e6,
    }


def bench_mujoco(task, batches, repeats, save=lambda rows: None, floor=True) -> list[dict]:
    """exojax's C rollout at each batch and, timed in turn with it, the open-loop floor."""
    rows = []
    device = f"cpu:{os.cpu_count()} threads"
    controls = open_loop_controls(task) if floor and batches else None
    loaded = native.supports(task.mj_model) and native.available()  # compiled before any timing
    for n in batches:
        gains = particle_gains(n)

        def evaluate(g=gains):
            rollout_mujoco.evaluate(task, g)

        if floor:
            with open_loop_rollout(task, n, controls) as open_loop:
                wall, floor_wall = interleaved_medians([evaluate, open_loop], repeats)
        else:
            wall = median_time(evaluate, repeats)
        rows.append(_c_row("mujoco", device, n, task.steps, wall))
        rows[-1]["native_loop"] = loaded
        print(f"mujoco batch {n:6d}: {rows[-1]['steps_per_s']:12.0f} steps/s", flush=True)
        if floor:
            rows[-1]["open_loop_ratio"] = floor_wall / wall
            rows.append(_c_row("mujoco_open_loop", device, n, task.steps, floor_wall))
            print(
                f"open-loop floor {n:6d}: {rows[-1]['steps_per_s']:12.0f} steps/s; exojax's"
                f" rollout at {rows[-2]['open_loop_ratio']:.2f}x of it",
                flush=True,
            )
        save(rows)
    return rows
