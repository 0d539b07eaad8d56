"""The first N of certify's worlds on the C engine with the solver run to convergence.

The model caps Newton at 8 iterations and its line search at 4 (`models/exo_human.xml`), a cap
checked on the exact model, which has no dry friction. With `[uncertainty] frictionloss` a world
has it on every joint, and there the C engine's capped line search ends its solve early (on the
CPU, a robust.toml world 200 steps long moved 5.7 mrad from the converged solve, its ITAE by
1.9e-3; 16 line-search trips or more gave the converged one exactly), while MJX's stayed within
3e-7 rad of it. So MJX is compared here with this converged C engine as well as with certify's
own (the model's caps): which engine departs from the converged physics, and by how much.

Writes a certificate-shaped JSON (draws, seed, steps, dt, engine, device, solver, per_world,
per_world_passed) that `compare.py` reads:

    python benchmarks/gpu-certify/c_solved.py --gains G --config C --draws 20 --out OUT.json
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

from exojax import api
from exojax import config as cfg
from exojax.body import task as body_task
from exojax.body import uncertainty
from exojax.certify import score
from exojax.engines import choice
from exojax.runs import gains_files


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--gains", type=pathlib.Path, required=True)
    ap.add_argument("--config", type=pathlib.Path, required=True)
    ap.add_argument("--draws", type=int, required=True)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args()
    config = api.subject_of(args.gains, cfg.load(args.config)).config
    gain_set = gains_files.load(args.gains)
    task = cfg.build_task(config)
    seed = score.certify_seed(config)
    began = time.perf_counter()
    _, tasks = uncertainty.worlds_of(
        task, config.uncertainty, seed, uncertainty.CERTIFY, args.draws
    )
    solved = [body_task.converged(t) for t in tasks]
    metrics = score.world_metrics(solved, gain_set.values)
    passed, _ = score.judge(metrics, config.certify)
    found = {
        "draws": args.draws,
        "seed": seed,
        "steps": int(task.steps),
        "dt": task.dt,
        "engine": "mujoco",
        "device": choice.device_name("mujoco"),
        "solver": body_task.CONVERGED_SOLVER,
        "seconds": time.perf_counter() - began,
        "per_world": {k: values.tolist() for k, values in metrics.items()},
        "per_world_passed": [bool(p) for p in passed],
    }
    args.out.write_text(json.dumps(found, indent=2) + "\n")
    print(f"{int(passed.sum())}/{args.draws} pass on the converged C engine -> {args.out}")


if __name__ == "__main__":
    main()
