"""Whether computing the margin floors on a worker thread beside the C engine's rollouts (the tuning
loop's default) costs the C engine time, where both want every core: the same tune run twice, the
floors overlapped with the engine call, then computed before it (the worker replaced by one that
runs each job at once), each iteration's seconds and host seconds from history.json, and the two
runs' bests compared (they must be equal: the overlap moves no result).

    python benchmarks/floor_overlap.py --config benchmarks/gpu-robust/robust-hardware-cvar.toml \
        --iterations 3 --out runs/floor_overlap            # writes runs/floor_overlap/overlap.json
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import pathlib
import sys
import time
from unittest import mock

from exojax import config as cfg
from exojax import tuning
from exojax.tuning import loop as tuning_loop


class _AtOnce(concurrent.futures.Executor):
    """An executor that runs each job when it is submitted: the floors before the engine call."""

    def __init__(self, *args, **kwargs):
        pass

    def submit(self, fn, /, *args, **kwargs):
        future = concurrent.futures.Future()
        future.set_result(fn(*args, **kwargs))
        return future


def _tune(config, out: pathlib.Path) -> dict:
    started = time.perf_counter()
    tuning.run(config, out, force=True)
    wall = time.perf_counter() - started
    history = json.loads((out / "history.json").read_text())
    best = {k: v[-1] for k, v in history["best"].items()}
    return {
        "wall_s": wall,
        "iteration_s": history["iteration_s"],
        "host_s": history["host_s"],
        "best": best,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=pathlib.Path, required=True)
    p.add_argument("--iterations", type=int, default=3)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/floor_overlap"))
    args = p.parse_args(argv)
    config = cfg.override(cfg.load(args.config), iterations=args.iterations, backend="mujoco")
    rows = {"overlapped": _tune(config, args.out / "overlapped")}
    with mock.patch.object(tuning_loop.concurrent.futures, "ThreadPoolExecutor", _AtOnce):
        rows["before_the_engine"] = _tune(config, args.out / "before")
    # Once more as the first, so that an order effect (a warmer host) shows as a difference
    # between the two overlapped runs.
    rows["overlapped_again"] = _tune(config, args.out / "overlapped_again")
    rows["same_bests"] = all(rows[k]["best"] == rows["overlapped"]["best"] for k in list(rows))
    (args.out / "overlap.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
