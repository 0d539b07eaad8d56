"""MJX against the C engine on the loaded stance: ITAE per joint kind over the whole horizon and
the largest joint-angle difference along it, for two gain sets on the default subject under the
harness with the closed gait (experiments/paper.toml's ideal loop, 4 000 steps of 2 ms); beside
them the C engine with its solver converged (Newton 100 iterations, line search 50, tolerance
1e-12): whether the model's solver cap holds under load. `--precision float64` runs MJX in double
precision, the C engine's arithmetic.

    python benchmarks/loaded_parity.py --out benchmarks/cpu-2026-12-22/loaded-parity
    python benchmarks/loaded_parity.py --precision float64 --out DIR   # parity-float64.json
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from exojax import config as cfg
from exojax.body import task as body_task
from exojax.body.model import ExoFrame
from exojax.certify import score
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs.jsonio import write_json

PAPER = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "paper.toml"
GAINS = np.array(
    [
        [[1200, 600, 60], [800, 400, 40], [300, 120, 10]],
        [[600, 300, 30], [400, 200, 20], [150, 60, 5]],
    ],
    float,
)
STEPS_SHOWN = (10, 100, 500, 1000, 2000, 3000, 3999)


def _relative(a, b):
    finite = np.isfinite(a) & np.isfinite(b)
    return np.where(finite, np.abs(a - b) / np.where(finite, b, 1.0), np.nan)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=pathlib.Path, required=True)
    p.add_argument("--precision", choices=score.MJX_PRECISIONS, default="float32")
    args = p.parse_args(argv)
    with jax.enable_x64(args.precision == "float64"):
        return _measure(args)


def _measure(args) -> int:
    config = cfg.load(PAPER)
    config = cfg.validate(
        dataclasses.replace(
            config,
            exo=ExoFrame(support="harness"),
            gait=dataclasses.replace(config.gait, close=True),
        )
    )
    task = cfg.build_task(config)
    c_itae = rollout_mujoco.evaluate(task, GAINS)
    iterations = int(rollout_mujoco.solver_iterations(task, GAINS[0]).max())
    solved_itae = rollout_mujoco.evaluate(body_task.converged(task), GAINS)
    evaluate = rollout_mjx.make_evaluate(task)
    device = rollout_mjx.put(task)
    started = time.perf_counter()
    dtype = jnp.float64 if args.precision == "float64" else jnp.float32
    mjx_itae = np.asarray(evaluate(device, jnp.asarray(GAINS, dtype)), float)
    mjx_s = time.perf_counter() - started
    c_traces = rollout_mujoco.traces(task, GAINS[0])
    mjx_traces = rollout_mjx.traces(task, GAINS[0], device)
    gap = np.abs(c_traces["q"] - mjx_traces["q"]).max(axis=1)
    out = {
        "gains": GAINS.tolist(),
        "mjx_precision": args.precision,
        "c_itae": c_itae.tolist(),
        "mjx_itae": mjx_itae.tolist(),
        "c_converged_itae": solved_itae.tolist(),
        "converged_solver": body_task.CONVERGED_SOLVER,
        "relative_difference": _relative(mjx_itae, c_itae).tolist(),
        "c_against_converged": _relative(c_itae, solved_itae).tolist(),
        "mjx_against_converged": _relative(mjx_itae, solved_itae).tolist(),
        "diverged_on_both": (~np.isfinite(c_itae) & ~np.isfinite(mjx_itae)).tolist(),
        "c_solver_iterations_max": iterations,
        "solver_iteration_cap": int(task.mj_model.opt.iterations),
        "q_gap_rad_at_step": {str(k): float(gap[k]) for k in STEPS_SHOWN},
        "mjx_wall_s_with_compile": mjx_s,
    }
    name = "parity.json" if args.precision == "float32" else f"parity-{args.precision}.json"
    write_json(args.out / name, out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
