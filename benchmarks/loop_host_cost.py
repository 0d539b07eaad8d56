"""What the batched tuning loop costs on the host, with an engine that costs nothing.

    python benchmarks/loop_host_cost.py [--iterations N] [--case cohort|robust] [--floor]
        [--no-checkpoints] [--engine-s S] [--out FILE]

`exojax.tuning.loop.run` is run with its evaluator replaced by a stub of zero engine time (a
cheap deterministic function of the gains, of the engine's shape), so every second an iteration
takes is the loop's own: the rows, the fitness, the swarm updates, the record, the history and
the checkpoint. Two batches of 7 680 simulations an iteration (issue 27's target: the host's
share under 10 % of the device's, some 0.3 s against a 256 x 30 cohort's 2.9 s on a GPU):
- cohort: 256 runs x 30 particles x 1 scenario each, per-joint mode, APSO;
- robust: 1 run x 30 particles x 256 scenarios, CVaR over them;
each without checkpoints and with them (orbax, every iteration). Per case it prints the median
of iterations 2..N of the wall between successive progress calls (a whole iteration, the
checkpoint's save included), the stub's share of it, and the run's total, as one JSON object.
With --floor every scenario also holds experiments/hardware.toml's margin floor (6 dB, 30 deg),
whose factors are host work: on MJX they are computed while the device runs (`score.launch`),
here (an engine of no time) they are all there is.
--engine-s makes the stub sleep S s a call (the GIL released, as while a device runs), so that a
checkpoint's background write finishes within it as it would beside a real engine; the host's
time is then each iteration's less the stub's. benchmarks/loop_cost.py measures the physics
inside the loop; this measures everything else.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import tempfile
import time

import numpy as np

from exojax import config as cfg
from exojax.engines import scenarios
from exojax.runs import checkpoint
from exojax.tuning import loop as tuning_loop

# Z-N's gains on the paper's subject (benchmarks/floor_cost.py's), the swarms' centre.
ZN = np.array([[110.5, 278.0, 11.0], [83.1, 350.5, 4.93], [30.2, 285.3, 0.80]])
WIDTH = 256  # runs of the cohort, scenarios of the robust run


def stub_evaluator(calls: list, engine_s: float = 0.0):
    """A `scenarios.make_evaluator` of `engine_s` engine time (a sleep): ITAE (S, P, K) a smooth
    bowl around Z-N, shifted per scenario row, +inf for a set outside it (so the swarms see
    failures too). Each call's seconds go to `calls`."""

    def make(call, backend, impl="jax", batch=None, one_call=True, devices=None):
        shift = 1.0 + 0.01 * np.arange(len(call))[:, None, None]

        def score(gains, stream=None):
            start = time.perf_counter()
            gains = np.asarray(gains, float)
            log = np.log(np.abs(gains[..., :3]) + 1e-9) - np.log(ZN)
            itae = shift * (0.1 + (log**2).sum(axis=-1))
            itae = np.where(itae < 5.0, itae, np.inf)
            time.sleep(engine_s)
            calls.append(time.perf_counter() - start)
            return itae

        return score

    return make


def cases(iterations: int) -> dict:
    """(tasks, runs) of each case, on one tiny task (the stub never reads it)."""
    config = cfg.override(
        cfg.default_config(), steps=50, particles=30, iterations=iterations, method="apso"
    )
    task = cfg.build_task(config)
    swarm_config = config.swarm
    cohort = [tuning_loop.Run((0,), swarm_config, seed, ZN, "per_joint") for seed in range(WIDTH)]
    robust = [tuning_loop.Run(tuple(range(WIDTH)), swarm_config, 0, ZN, aggregate="cvar")]
    return {"cohort": ([task], cohort), "robust": ([task] * WIDTH, robust)}


def hardware_floor():
    """experiments/hardware.toml's margin floor, on its own task."""
    from exojax.control import margin_floor  # noqa: PLC0415

    config = cfg.load("experiments/hardware.toml")
    return margin_floor.MarginFloor.of_task(cfg.build_task(config), config.gait.period, config.zn)


def measure(tasks, runs, with_checkpoints: bool, floor=None, engine_s: float = 0.0) -> dict:
    calls: list = []
    stamps: list = []
    original = scenarios.make_evaluator
    scenarios.make_evaluator = stub_evaluator(calls, engine_s)
    try:
        with tempfile.TemporaryDirectory() as directory:
            saved = checkpoint.Checkpoints(pathlib.Path(directory)) if with_checkpoints else None
            start = time.perf_counter()
            try:
                outcomes = tuning_loop.run(
                    tasks,
                    runs,
                    saved,
                    progress=lambda *_: stamps.append(time.perf_counter()),
                    floors=None if floor is None else [floor] * len(tasks),
                )
            finally:
                if saved is not None:
                    saved.close()
            total = time.perf_counter() - start
    finally:
        scenarios.make_evaluator = original
    walls = np.diff([start, *stamps])
    engine = np.asarray(calls[: len(walls)])
    history = outcomes[0].history
    out = {
        "iteration_s_median": statistics.median(walls[1:]),
        "stub_s_median": statistics.median(engine[1:]),
        "host_s_median": statistics.median(walls[1:] - engine[1:]),
        "host_s_last": float(walls[-1] - engine[-1]),
        "first_iteration_s": float(walls[0]),
        "total_s": total,
    }
    if "host_s" in history:  # the loop's own count, where it keeps one
        out["history_host_s_median"] = statistics.median(history["host_s"][1:])
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--case", choices=("cohort", "robust"), action="append")
    parser.add_argument("--no-checkpoints", action="store_true", help="skip the checkpointed rows")
    parser.add_argument("--floor", action="store_true", help="hardware.toml's margin floor on")
    parser.add_argument("--engine-s", type=float, default=0.0, help="the stub's seconds a call")
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args(argv)
    built = cases(args.iterations)
    floor = hardware_floor() if args.floor else None
    result = {"iterations": args.iterations, "floor": args.floor, "engine_s": args.engine_s}
    for name in args.case or sorted(built):
        tasks, runs = built[name]
        for with_checkpoints in (False,) if args.no_checkpoints else (False, True):
            row = f"{name}{'_floor' if args.floor else ''}"
            row += "_checkpoints" if with_checkpoints else ""
            result[row] = measure(tasks, runs, with_checkpoints, floor, args.engine_s)
            print(row, json.dumps(result[row]), flush=True)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
