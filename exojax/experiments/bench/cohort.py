"""The cohort rows: sampled patients (their own models and gait periods) x particles scored in
one engine call, against the same batch on one shared model."""

from __future__ import annotations

import os
import time

import numpy as np

from exojax import config as cfg
from exojax.engines import choice as engine_choice
from exojax.experiments.bench.measure import interleaved_medians, particle_gains
from exojax.runs import lifecycle

# The cohort rows: a clinic's patients x the paper's particles in one engine call each.
COHORT_PATIENTS = [100, 256]
COHORT_PARTICLES = 30
# Patients sampled over a typical exoskeleton fit range (heights 1.50-1.90 m and 40-100 kg in
# one device's labelling), height and BMI drawn jointly, masses held to the model's supported
# 45 kg and up (`anthropometry.MASS_RANGE`), and gait periods of slow assisted walking.
COHORT_HEIGHTS = (1.50, 1.90)  # m
COHORT_BMI = (19.0, 28.0)  # kg/m^2
COHORT_MASSES = (45.0, 100.0)  # kg
COHORT_PERIODS = (1.6, 2.6)  # s


def cohort_tasks(n: int, steps: int, seed: int = 0) -> list:
    """n patients' tasks (their own subject and gait period) over one horizon of `steps`."""
    import dataclasses  # noqa: PLC0415

    rng = np.random.default_rng(seed)
    heights = rng.uniform(*COHORT_HEIGHTS, n)
    masses = np.clip(rng.uniform(*COHORT_BMI, n) * heights**2, *COHORT_MASSES)
    periods = rng.uniform(*COHORT_PERIODS, n)
    base = cfg.default_config()
    tasks = []
    for height, mass, period in zip(heights, masses, periods, strict=True):
        config = cfg.override(base, height=float(height), mass=float(mass), steps=steps)
        gait = dataclasses.replace(config.gait, period=float(period))
        tasks.append(cfg.build_task(dataclasses.replace(config, gait=gait)))
    return tasks


def cohort_engines(backends, accelerator: bool, impl: str | None = None) -> list[tuple[str, str]]:
    """(backend, MJX implementation) pairs to time: MJX on `impl`'s kernels, or with None on
    JAX's and on Warp's where warp-lang is installed and there is an accelerator (on a CPU it
    crawls); the C engine."""
    import importlib.util  # noqa: PLC0415

    engines = []
    if "mjx" in backends and impl is not None:
        engines.append(("mjx", impl))
    elif "mjx" in backends:
        engines.append(("mjx", "jax"))
        if accelerator and importlib.util.find_spec("warp") is not None:
            engines.append(("mjx", "warp"))
    if "mujoco" in backends:
        engines.append(("mujoco", "-"))
    return engines


def bench_cohort(
    patients,
    particles: int,
    steps: int,
    repeats: int,
    engines,
    save=lambda rows: None,
    device_counts=(None,),
) -> list[dict]:
    """Seconds per iteration (one call scoring patients x particles) on each engine, for the
    patients' own models and, timed in turn with it, the same batch on ONE shared model (the
    first patient's, repeated): their ratio is what per-scenario model fields cost.

    MJX's rows run once per entry of `device_counts`: the batch split over the first that many
    JAX devices (None: all of them); a split row records the cross-device operations compiled
    into its call (`exojax.engines.mjx.sharding.collectives`).
    """
    from exojax.engines import scenarios  # noqa: PLC0415

    rows = []
    for n in patients:
        start = time.perf_counter()
        tasks = cohort_tasks(n, steps)
        own, shared = scenarios.stack(tasks), scenarios.stack([tasks[0]] * n)
        build = time.perf_counter() - start
        gains = particle_gains(n * particles).reshape(n, particles, 3, 3)
        for backend, impl in engines:
            for count in device_counts if backend == "mjx" else (None,):
                devices = first_devices(count) if backend == "mjx" else None
                label = _engine_label(backend, devices)
                pair = []
                for models, batch_of in (("per_scenario", own), ("shared", shared)):
                    start = time.perf_counter()
                    score = scenarios.make_evaluator(
                        batch_of,
                        backend,
                        impl if backend == "mjx" else "jax",
                        batch=particles,
                        devices=devices,
                    )
                    setup = time.perf_counter() - start
                    start = time.perf_counter()
                    itae = score(gains)  # compiles on MJX; starts the C engine's threads
                    first = time.perf_counter() - start
                    pair.append((models, score, setup, first, itae))
                walls = interleaved_medians([lambda f=p[1], g=gains: f(g) for p in pair], repeats)
                for (models, score, setup, first, itae), wall in zip(pair, walls, strict=True):
                    row = {
                        "backend": backend,
                        "mjx_impl": impl,
                        "device": label,
                        "devices": len(devices) if devices else 1,
                        "models": models,
                        "patients": n,
                        "particles": particles,
                        "batch": n * particles,
                        "steps": steps,
                        "s_per_iteration": wall,
                        "steps_per_s": n * particles * steps / wall,
                        "first_call_s": first,
                        "setup_s": setup + build,
                        "finite_fraction": float(np.isfinite(itae).all(axis=-1).mean()),
                    }
                    if devices and len(devices) > 1:
                        row["collectives"] = score.collectives(gains)
                    rows.append(row)
                own_row, shared_row = rows[-2], rows[-1]
                ratio = shared_row["s_per_iteration"] / own_row["s_per_iteration"]
                own_row["throughput_vs_shared"] = ratio
                save(rows)
                print(
                    f"cohort {backend}/{impl} {n} x {particles} on {own_row['devices']}"
                    f" device(s): {own_row['s_per_iteration']:.3f} s an iteration,"
                    f" {own_row['throughput_vs_shared']:.2f}x the shared model's throughput",
                    flush=True,
                )
    return rows


def first_devices(count: int | None) -> list:
    """The first `count` JAX devices (None: all of them)."""
    import jax  # noqa: PLC0415

    devices = jax.devices()
    if count is not None and count > len(devices):
        raise lifecycle.RunError(f"--cohort-devices {count}: JAX sees {len(devices)} device(s)")
    return devices if count is None else devices[:count]


def _engine_label(backend: str, devices=None) -> str:
    if backend == "mujoco":
        return f"cpu:{os.cpu_count()} threads"

    name = engine_choice.device_name("mjx")
    return name if not devices or len(devices) < 2 else f"{len(devices)} x {name}"


def run_cohort(args, result: dict, save) -> None:
    """The cohort rows into result["cohort"], saved after each engine's pair."""
    import jax  # noqa: PLC0415

    engines = cohort_engines(args.cohort_backends, jax.default_backend() != "cpu", args.cohort_impl)
    steps = result["steps"]  # --steps, or the paper's horizon

    def save_cohort(cohort_rows):
        result["cohort"] = list(cohort_rows)
        save()

    bench_cohort(
        args.cohort_patients,
        args.cohort_particles,
        steps,
        args.repeats,
        engines,
        save_cohort,
        args.cohort_devices or (None,),
    )
