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

import datetime
import json
import os
import pathlib
import platform
import shlex
import sys

from exojax import config as cfg
from exojax.engines import choice as engine_choice
from exojax.experiments.bench.cohort import (
    COHORT_PARTICLES,
    COHORT_PATIENTS,
    first_devices,
    run_cohort,
)
from exojax.experiments.bench.figure import plot
from exojax.experiments.bench.options import impl_argument, option_argument, set_options
from exojax.experiments.bench.throughput import (
    CPU_ONLY_BATCHES,
    GPU_BATCHES,
    bench_mjx,
    bench_mujoco,
)
from exojax.experiments.bench.tune import PAPER, bench_tune
from exojax.runs import command
from exojax.runs.args import OneLineParser, UsageError, int_at_least, positive_int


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


def main(argv=None) -> int:
    return command.run_command(_main, argv, command="exojax bench")


def _main(argv) -> int:
    args = parser().parse_args(argv)
    for count in args.cohort_devices or ():
        first_devices(count)  # more devices than there are: refused before any row is timed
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
