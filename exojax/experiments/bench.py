"""Throughput benchmark: MJX against the C engine on the same machine, and the paper-sized tune.

    python -m exojax.experiments.bench --out DIR [--batches 30 256 1024 4096 16384]
        [--cpu-batches 30 4096] [--no-floor] [--steps 4000] [--repeats 3] [--no-tune] [--unroll U]
        [--precision highest|default|...] [--option NAME=VALUE ...] [--tune-backends mjx mujoco]
        [--impl jax|warp]

Physics steps per second count every particle. Beside each C-engine row, timed in turn with it,
the open-loop physics floor: MuJoCo's own threaded `mujoco.rollout` of the same model, batch and
horizon with fixed controls (`open_loop_ratio` is exojax's rollout's speed over it). MJX
figures are taken after a warm-up call, whose time (compile included) is reported apart; each
figure is the median of `--repeats` calls.
Writes DIR/results.json and DIR/throughput.png.

`--cohort [--cohort-patients 100 256] [--cohort-particles 30] [--cohort-backends mjx mujoco]`
adds results.json's "cohort" rows: sampled patients (their own models and gait periods, one
horizon of `--steps`) x particles scored in one engine call, `s_per_iteration` per engine (MJX
on JAX's kernels, on Warp's where installed beside an accelerator, the C engine on every core),
each for the patients' own models and, timed in turn with it, the same batch on one shared model;
`throughput_vs_shared` is their ratio (`--option` applies to the throughput rows only).
`--cohort-devices 1 2 4` times MJX's rows on the first 1, 2 and 4 devices in turn (default: all).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import pathlib
import platform
import shlex
import statistics
import sys
import time

import numpy as np

from exojax import config as cfg
from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs import lifecycle
from exojax.runs.args import OneLineParser, UsageError, int_at_least, positive_int

PAPER = pathlib.Path(__file__).resolve().parents[2] / "experiments" / "paper.toml"

# Gains that track the gait (Z-N-like magnitudes), spread so particles differ.
_BASE_GAINS = np.array([[110.0, 260.0, 11.0], [85.0, 360.0, 5.0], [30.0, 280.0, 0.8]])


def particle_gains(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return _BASE_GAINS[None] * rng.uniform(0.5, 1.5, size=(n, 3, 3))


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_mjx(
    task, batches, repeats, unroll=1, precision="highest", impl="jax", save=lambda rows: None
) -> list[dict]:
    import jax.numpy as jnp  # noqa: PLC0415

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415
    from exojax.tuning import single as tuning  # noqa: PLC0415

    device = rollout_mjx.put(task) if impl == "jax" else None
    evaluate = rollout_mjx.make_evaluate(task, unroll=unroll, precision=precision)
    device_label = tuning.device_name("mjx")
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
    ctrl[:, task.adr.actuator] = rollout_mujoco.traces(task, _BASE_GAINS)["ctrl"]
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


def interleaved_medians(calls, repeats: int) -> list[float]:
    """Median wall time of each call, timed in turn (a, b, a, b, ...): on a machine whose speed
    wanders (other work on its cores) both see the same spells, so their ratio holds."""
    times = [[] for _ in calls]
    for _ in range(repeats):
        for call, record in zip(calls, times, strict=True):
            start = time.perf_counter()
            call()
            record.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]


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


def bench_tune(backends, out: pathlib.Path, config, save=lambda walls: None) -> dict:
    """Wall time of the paper-sized tune (Z-N + 150 iterations x 30 particles x 3 joints)."""
    from exojax.tuning import single as tuning  # noqa: PLC0415

    walls = {}
    for backend in backends:
        run_dir = out / f"tune_{backend}"

        # Every iteration's time in the log, so that a tune cut off by a time limit still tells.
        def progress(k, total, best, seconds, backend=backend):
            print(f"tune on {backend}: iteration {k}/{total} took {seconds:.2f} s", flush=True)

        start = time.perf_counter()
        result = tuning.run(
            cfg.override(config, backend=backend), run_dir, force=True, progress=progress
        )
        total = time.perf_counter() - start
        history = json.loads((run_dir / "history.json").read_text())
        per = history["iteration_s"]
        steady = statistics.median(per[1:] or per)
        walls[backend] = {
            "wall_s": total,
            "iterations": len(per),
            # Z-N and the set-up, before the first iteration starts.
            "before_first_iteration_s": history["elapsed_s"][0] - per[0],
            # The first iteration carries the compile; the rest show the steady state.
            "first_iteration_s": per[0],
            "iteration_median_s": steady,
            "wall_excluding_compile_s": total - per[0] + steady,
            "itae": result["itae"],
        }
        save(walls)
        print(f"tune on {backend}: {total:.1f} s", flush=True)
    return walls


def plot(rows, path: pathlib.Path, title: str) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from exojax.runs import plots  # noqa: PLC0415, F401  (sets the headless backend)

    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for backend, marker in (("mjx", "o"), ("mujoco", "s"), ("mujoco_open_loop", "^")):
        sel = sorted((r for r in rows if r["backend"] == backend), key=lambda r: r["batch"])
        if sel:
            ax.plot(
                [r["batch"] for r in sel],
                [r["steps_per_s"] for r in sel],
                marker=marker,
                label=f"{backend} ({sel[0]['device']})",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("simulations in the batch")
    ax.set_ylabel("physics steps per second (all simulations)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)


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
                devices = _first_devices(count) if backend == "mjx" else None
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


def _first_devices(count: int | None) -> list:
    """The first `count` JAX devices (None: all of them)."""
    import jax  # noqa: PLC0415

    devices = jax.devices()
    if count is not None and count > len(devices):
        raise lifecycle.RunError(f"--cohort-devices {count}: JAX sees {len(devices)} device(s)")
    return devices if count is None else devices[:count]


def _engine_label(backend: str, devices=None) -> str:
    if backend == "mujoco":
        return f"cpu:{os.cpu_count()} threads"
    from exojax.tuning import single as tuning  # noqa: PLC0415

    name = tuning.device_name("mjx")
    return name if not devices or len(devices) < 2 else f"{len(devices)} x {name}"


GPU_BATCHES = [30, 256, 1024, 4096, 16384]
CPU_ONLY_BATCHES = [30, 256]  # MJX on a CPU: 16384 simulations would take hours


def parser() -> OneLineParser:
    p = OneLineParser(prog="python -m exojax.experiments.bench", description=__doc__.split("\n")[0])
    p.add_argument("--out", type=pathlib.Path, required=True)
    size = positive_int("a batch size")
    p.add_argument(
        "--batches",
        type=size,
        nargs="*",
        help=f"MJX batch sizes (default {GPU_BATCHES}; {CPU_ONLY_BATCHES} without an accelerator)",
    )
    p.add_argument(
        "--cpu-batches",
        type=size,
        nargs="*",
        default=[30, 4096],
        help="C-engine batch sizes, each timed with the open-loop floor beside it",
    )
    p.add_argument(
        "--no-floor",
        action="store_true",
        help="leave out the open-loop physics floor (mujoco.rollout) beside the C-engine rows",
    )
    p.add_argument(
        "--steps", type=int_at_least("--steps", 0), default=0, help="0 = the paper's (4000)"
    )
    p.add_argument("--repeats", type=positive_int("--repeats"), default=3)
    p.add_argument("--no-tune", action="store_true")
    p.add_argument(
        "--unroll",
        type=positive_int("--unroll"),
        default=1,
        help="physics steps per compiled loop trip",
    )
    p.add_argument(
        "--precision",
        default="highest",
        choices=("highest", "high", "default", "tensorfloat32", "float32", "bfloat16"),
        help="MJX's matmul precision (default: highest, exojax's own)",
    )
    impl_argument(
        p,
        "MJX's implementation for the throughput rows and the MJX tune (warp: MuJoCo Warp's"
        " kernels, needs warp-lang)",
    )
    p.add_argument(
        "--tune-backends",
        nargs="*",
        choices=("mjx", "mujoco"),
        help="default: both where JAX sees an accelerator, else mujoco",
    )
    p.add_argument("--tune-config", type=pathlib.Path, default=PAPER)
    p.add_argument(
        "--tune-iterations",
        type=positive_int("--tune-iterations"),
        help="fewer iterations than the config's, to time a tune too long to run whole",
    )
    option_argument(p)  # applied to the throughput rows; the tune runs its config's model
    p.add_argument(
        "--cohort",
        action="store_true",
        help="add the cohort rows: patients x particles in one call, own models and one shared"
        " (to DIR/results.json's 'cohort')",
    )
    p.add_argument(
        "--cohort-patients",
        type=size,
        nargs="+",
        default=COHORT_PATIENTS,
        help=f"patients per cohort row (default {COHORT_PATIENTS})",
    )
    p.add_argument(
        "--cohort-particles",
        type=positive_int("--cohort-particles"),
        default=COHORT_PARTICLES,
        help=f"particles per patient (default {COHORT_PARTICLES})",
    )
    p.add_argument(
        "--cohort-backends",
        nargs="+",
        choices=("mjx", "mujoco"),
        default=["mjx", "mujoco"],
        help="engines of the cohort rows (MJX: JAX's kernels, and Warp's where installed)",
    )
    p.add_argument(
        "--cohort-devices",
        type=positive_int("--cohort-devices"),
        nargs="+",
        help="MJX's cohort rows split over the first N devices, a row set per N (default: all"
        " of them)",
    )
    p.add_argument(
        "--cohort-impl",
        choices=cfg.MJX_IMPLS,
        help="the MJX rows on this implementation alone (default: JAX's, and Warp's where"
        " installed); a call per implementation keeps each within a time limit",
    )
    return p


# The solver's options, the ones a speed variant changes, with their type and the least each
# may be: others (the timestep, say) would change the task the rows are compared on.
SOLVER_OPTIONS = {
    "iterations": (int, 1),
    "ls_iterations": (int, 1),
    "tolerance": (float, 0.0),
    "ls_tolerance": (float, 0.0),
    "noslip_iterations": (int, 0),
    "noslip_tolerance": (float, 0.0),
}


def solver_option(text: str) -> tuple[str, int | float]:
    """An argparse type: `NAME=VALUE`, a solver option checked while the arguments are read."""
    name, sep, value_text = text.partition("=")
    if not sep or name not in SOLVER_OPTIONS:
        raise argparse.ArgumentTypeError(
            f"--option {text!r}: NAME=VALUE with NAME one of {', '.join(SOLVER_OPTIONS)}"
        )
    kind, least = SOLVER_OPTIONS[name]
    try:
        value = kind(value_text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--option {name} must be {kind.__name__}, got {value_text!r}"
        ) from None
    if not value >= least:
        raise argparse.ArgumentTypeError(f"--option {name} must be at least {least}, got {text!r}")
    return name, value


def set_options(opt, options: list[tuple[str, int | float]]) -> list[str]:
    """Checked solver options onto `mj_model.opt`; returns them as `NAME=VALUE` for the record."""
    for name, value in options:
        setattr(opt, name, value)
    return [f"{name}={value}" for name, value in options]


def mjx_impl(text: str) -> str:
    """An argparse type: one of MJX's implementations, refused while the arguments are read where
    its optional package is missing, so nothing is built first."""
    if text not in cfg.MJX_IMPLS:
        raise argparse.ArgumentTypeError(
            f"--impl must be one of {', '.join(cfg.MJX_IMPLS)}, got {text!r}"
        )
    try:
        cfg.require_mjx_impl(text)
    except cfg.ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def impl_argument(p, help_text: str = "MJX's implementation") -> None:
    p.add_argument("--impl", type=mjx_impl, default="jax", metavar="jax|warp", help=help_text)


def option_argument(p) -> None:
    p.add_argument(
        "--option",
        type=solver_option,
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="solver options for a speed variant (e.g. iterations=4 ls_iterations=8)",
    )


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


def main(argv=None) -> int:
    return lifecycle.run_command(_main, argv, command="exojax bench")


def _main(argv) -> int:
    args = parser().parse_args(argv)
    for count in args.cohort_devices or ():
        _first_devices(count)  # more devices than there are: refused before any row is timed
    if args.batches is None or args.tune_backends is None:
        import jax  # noqa: PLC0415

        accelerator = jax.default_backend() != "cpu"
        if args.batches is None:
            args.batches = GPU_BATCHES if accelerator else CPU_ONLY_BATCHES
        if args.tune_backends is None:
            args.tune_backends = ["mjx", "mujoco"] if accelerator else ["mujoco"]
    tune_config = None if args.no_tune else cfg.load(args.tune_config)  # a bad file fails first
    if tune_config is not None:
        tune_config = cfg.override(tune_config, iterations=args.tune_iterations, mjx_impl=args.impl)
    config = cfg.default_config()
    if args.steps:
        config = cfg.override(config, steps=args.steps)
    task = cfg.build_task(config)
    options = set_options(task.mj_model.opt, args.option)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        probe = args.out / ".bench-probe"
        probe.write_text("")  # before any figure is taken, not after the first
        probe.unlink()
    except OSError as err:
        raise UsageError(f"cannot write to --out {args.out}: {err.strerror}") from None
    result = {
        "card": "none",
        "date": datetime.date.today().isoformat(),
        "command": "python -m exojax.experiments.bench "
        + shlex.join(sys.argv[1:] if argv is None else argv),
        "host": {
            "cpu_count": os.cpu_count(),
            "machine": platform.machine(),
            "python": platform.python_version(),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        },
        "steps": task.steps,
        "mjx_impl": args.impl,  # its table entry is engine_choice.table_key(card, mjx_impl)
        "throughput_model_options": options,
        "rows": [],
    }
    rows: list[dict] = []

    def save(new_rows=()):
        # Written after every figure, so a run cut short still leaves what it measured.
        result["rows"] = [*rows, *new_rows]
        mjx_rows = [r for r in result["rows"] if r["backend"] == "mjx"]
        result["card"] = mjx_rows[0]["device"] if mjx_rows else "none"
        (args.out / "results.json").write_text(json.dumps(result, indent=2) + "\n")

    if args.batches:
        rows += bench_mjx(
            task, args.batches, args.repeats, args.unroll, args.precision, args.impl, save
        )
    rows += bench_mujoco(task, args.cpu_batches, args.repeats, save, floor=not args.no_floor)
    save()
    if args.cohort:
        run_cohort(args, result, save)
    if not args.no_tune:

        def save_tune(walls):
            result["tune"] = walls
            result["tune_wall_s"] = {b: v["wall_s"] for b, v in walls.items()}
            save()

        bench_tune(args.tune_backends, args.out, tune_config, save_tune)
    if {"mjx", "mujoco"} <= {r["backend"] for r in rows}:
        try:
            entry = engine_choice.condense(result)
        except ValueError as err:  # rows too noisy to fit (tiny horizons, say): no crossover
            print(f"crossover: not computed ({err})")
        else:
            # Steady state (compile excluded), on this machine's cores.
            batch = engine_choice.crossover(entry, result["host"]["cpu_count"], limit=65536)
            result["crossover_batch"] = batch
            save()
            print(
                f"crossover: MJX runs more steps/s than the C engine from {batch} simulations"
                if batch < 65536
                else "crossover: the C engine runs more steps/s at every batch up to 65536"
            )
    if rows:
        name = engine_choice.table_key(result["card"], args.impl)  # the warp rows say so
        plot(rows, args.out / "throughput.png", f"{name}, {task.steps} steps, contact on")
    return 0


if __name__ == "__main__":
    sys.exit(main())
