"""Throughput benchmark: MJX against the C engine on the same machine, and the paper-sized tune.

    python -m exojax.experiments.bench --out DIR [--batches 30 256 1024 4096 16384]
        [--cpu-batches 30 4096] [--steps 4000] [--repeats 3] [--no-tune]

Physics steps per second count every particle. MJX figures are taken after a warm-up call, whose
time (compile included) is reported apart; each figure is the median of `--repeats` calls.
Writes DIR/results.json and DIR/throughput.png.
"""

from __future__ import annotations

import argparse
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
from exojax import engine_choice, rollout_mujoco

PAPER = pathlib.Path(__file__).resolve().parents[2] / "experiments" / "paper.toml"

# Gains that track the gait (Z-N-like magnitudes), spread so particles differ.
_BASE_GAINS = np.array([[110.0, 260.0, 11.0], [85.0, 360.0, 5.0], [30.0, 280.0, 0.8]])


def particle_gains(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return _BASE_GAINS[None] * rng.uniform(0.5, 1.5, size=(n, 3, 3))


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def bench_mjx(
    task, batches, repeats, unroll=1, precision="highest", save=lambda rows: None
) -> list[dict]:
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415

    from exojax import rollout_mjx  # noqa: PLC0415

    device = rollout_mjx.put(task)
    evaluate = rollout_mjx.make_evaluate(task, unroll=unroll, precision=precision)
    dev = jax.devices()[0]
    rows = []
    for n in batches:
        gains = jnp.asarray(particle_gains(n), jnp.float32)
        start = time.perf_counter()
        itae = evaluate(device, gains).block_until_ready()
        first = time.perf_counter() - start
        wall = _median_time(lambda g=gains: evaluate(device, g).block_until_ready(), repeats)
        rows.append(
            {
                "backend": "mjx",
                "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
                "batch": n,
                "steps": task.steps,
                "wall_s": wall,
                "first_call_s": first,
                "steps_per_s": n * task.steps / wall,
                "step_latency_us": wall / task.steps * 1e6,
                "unroll": unroll,
                "matmul_precision": precision,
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


def bench_mujoco(task, batches, repeats, save=lambda rows: None) -> list[dict]:
    rows = []
    for n in batches:
        gains = particle_gains(n)
        wall = _median_time(lambda g=gains: rollout_mujoco.evaluate(task, g), repeats)
        rows.append(
            {
                "backend": "mujoco",
                "device": f"cpu:{os.cpu_count()} threads",
                "batch": n,
                "steps": task.steps,
                "wall_s": wall,
                "steps_per_s": n * task.steps / wall,
                "step_latency_us": wall / task.steps * 1e6,
            }
        )
        save(rows)
        print(f"mujoco batch {n:6d}: {rows[-1]['steps_per_s']:12.0f} steps/s", flush=True)
    return rows


def bench_tune(backends, out: pathlib.Path, config_path, save=lambda walls: None) -> dict:
    """Wall time of the paper-sized tune (Z-N + 150 iterations x 30 particles x 3 joints)."""
    from exojax import tune  # noqa: PLC0415

    config = cfg.load(config_path)
    walls = {}
    for backend in backends:
        run_dir = out / f"tune_{backend}"
        start = time.perf_counter()
        result = tune.run(cfg.override(config, backend=backend), run_dir, force=True)
        total = time.perf_counter() - start
        history = json.loads((run_dir / "history.json").read_text())
        per = history["iteration_s"]
        walls[backend] = {
            "wall_s": total,
            # The first iteration carries the compile; the rest show the steady state.
            "first_iteration_s": per[0],
            "wall_excluding_compile_s": total - per[0] + statistics.median(per[1:] or per),
            "itae": result["itae"],
        }
        save(walls)
        print(f"tune on {backend}: {total:.1f} s", flush=True)
    return walls


def plot(rows, path: pathlib.Path, title: str) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from exojax import plots  # noqa: PLC0415, F401  (sets the headless backend)

    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for backend, marker in (("mjx", "o"), ("mujoco", "s")):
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m exojax.experiments.bench")
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--batches", type=int, nargs="*", default=[30, 256, 1024, 4096, 16384])
    p.add_argument("--cpu-batches", type=int, nargs="*", default=[30, 4096])
    p.add_argument("--steps", type=int, default=0, help="horizon; 0 = the paper's (4000)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--no-tune", action="store_true")
    p.add_argument("--unroll", type=int, default=1, help="physics steps per compiled loop trip")
    p.add_argument(
        "--precision",
        default="highest",
        choices=("highest", "high", "default", "tensorfloat32", "float32", "bfloat16"),
        help="MJX's matmul precision (default: highest, exojax's own)",
    )
    p.add_argument("--tune-backends", nargs="*", default=["mjx", "mujoco"])
    p.add_argument("--tune-config", type=pathlib.Path, default=PAPER)
    p.add_argument(
        "--option",
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="MuJoCo model options for a speed variant (e.g. iterations=2 ls_iterations=4)",
    )
    args = p.parse_args(argv)
    if any(n < 1 for n in [*args.batches, *args.cpu_batches]) or args.repeats < 1:
        print("bench: error: batch sizes and --repeats must be at least 1", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    config = cfg.default_config()
    if args.steps:
        config = cfg.override(config, steps=args.steps)
    task = cfg.build_task(config)
    for name, value in (o.split("=", 1) for o in args.option):
        setattr(task.mj_model.opt, name, type(getattr(task.mj_model.opt, name))(value))
    result = {
        "card": "none",
        "date": datetime.date.today().isoformat(),
        "command": "python -m exojax.experiments.bench " + shlex.join(argv or sys.argv[1:]),
        "host": {
            "cpu_count": os.cpu_count(),
            "machine": platform.machine(),
            "python": platform.python_version(),
            "xla_flags": os.environ.get("XLA_FLAGS", ""),
        },
        "steps": task.steps,
        "model_options": args.option,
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
        rows += bench_mjx(task, args.batches, args.repeats, args.unroll, args.precision, save)
    rows += bench_mujoco(task, args.cpu_batches, args.repeats, save)
    save()
    if not args.no_tune:

        def save_tune(walls):
            result["tune"] = walls
            result["tune_wall_s"] = {b: v["wall_s"] for b, v in walls.items()}
            save()

        bench_tune(args.tune_backends, args.out, args.tune_config, save_tune)
    if {r["backend"] for r in rows} == {"mjx", "mujoco"}:
        entry = engine_choice.condense(result)
        # Steady state (compile excluded), on this machine's cores.
        result["crossover_batch"] = engine_choice.crossover(
            entry, result["host"]["cpu_count"], limit=65536
        )
        save()
        batch = result["crossover_batch"]
        print(
            f"crossover: MJX runs more steps/s than the C engine from {batch} simulations"
            if batch < 65536
            else "crossover: the C engine runs more steps/s at every batch up to 65536"
        )
    if rows:
        plot(rows, args.out / "throughput.png", f"{result['card']}, {task.steps} steps, contact on")
    return 0


if __name__ == "__main__":
    sys.exit(main())
