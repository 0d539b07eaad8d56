"""The paper-sized tune's wall time on each engine, its iterations apart (the first carries the
compile)."""

from __future__ import annotations

import json
import pathlib
import statistics
import time

from exojax import config as cfg

PAPER = pathlib.Path(__file__).resolve().parents[3] / "experiments" / "paper.toml"


def bench_tune(backends, out: pathlib.Path, config, save=lambda walls: None) -> dict:
    """Wall time of the paper-sized tune (Z-N + 150 iterations x 30 particles x 3 joints)."""
    from exojax import tuning  # noqa: PLC0415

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
