"""The C engine and MJX on worlds with dry friction, against the converged solve.

certify's first N worlds of a config's `[uncertainty]` (the `CERTIFY` stream, seed as certify
draws it), one gain set, each world's ITAE on:
- `c_model_cap`: the C engine at the model's line-search cap (4 trips, what a world ran before
  `uncertainty.DRY_FRICTION_LS_ITERATIONS`);
- `c_world`: the C engine on the world as `uncertainty.apply` builds it (its cap raised where it
  draws dry friction): what certify and a robust tune run;
- `c_converged`: Newton 100 iterations, line search 50, tolerance 1e-12;
- `mjx_world`: MJX (JAX's kernels, float32 or `--precision float64`, this machine's JAX device)
  on the worlds as built.
Writes OUT/dry-friction-PRECISION.json ("relative_difference": per world, each run's ITAE against
`c_converged`, and "mjx_world vs c_world"; the largest of each) and prints a table.

    python benchmarks/dry_friction.py --gains benchmarks/cpu-2026-12-22/paper-result.json \
        --config benchmarks/gpu-robust/robust.toml --draws 20 \
        --out benchmarks/cpu-2026-12-25/dry-friction
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import pathlib
import time

import numpy as np

from exojax import api
from exojax import config as cfg
from exojax.body import task as body_task
from exojax.body import uncertainty
from exojax.certify import score
from exojax.runs import gains_files


def _with_solver(tasks, **opt):
    """The tasks on copies of their models with these solver options (`opt.ls_iterations`, ...)."""
    out = []
    for t in tasks:
        m = copy.copy(t.mj_model)
        for key, value in opt.items():
            setattr(m.opt, key, value)
        out.append(dataclasses.replace(t, mj_model=m))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gains", type=pathlib.Path, required=True)
    ap.add_argument("--config", type=pathlib.Path, required=True)
    ap.add_argument("--draws", type=int, default=20)
    ap.add_argument("--no-mjx", action="store_true")
    ap.add_argument("--precision", choices=score.MJX_PRECISIONS, default="float32", help="MJX's")
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args()
    config = api.subject_of(args.gains, cfg.load(args.config)).config
    gains = gains_files.load(args.gains).values
    task = cfg.build_task(config)
    _, worlds = uncertainty.worlds_of(
        task, config.uncertainty, score.certify_seed(config), uncertainty.CERTIFY, args.draws
    )
    model_cap = task.mj_model.opt.ls_iterations
    runs = {
        "c_model_cap": lambda: score.world_metrics(
            _with_solver(worlds, ls_iterations=model_cap), gains
        ),
        "c_world": lambda: score.world_metrics(worlds, gains),
        "c_converged": lambda: score.world_metrics([body_task.converged(w) for w in worlds], gains),
    }
    if not args.no_mjx:
        runs["mjx_world"] = lambda: score.world_metrics_mjx(
            worlds, gains, precision=args.precision
        )[0]
    itae, seconds = {}, {}
    for name, run in runs.items():
        began = time.perf_counter()
        itae[name] = np.asarray(run()["itae"], float)
        seconds[name] = round(time.perf_counter() - began, 2)
    ref = itae["c_converged"]

    def rel(a, b):
        return np.abs(a / b - 1.0)

    against = {k: rel(v, ref) for k, v in itae.items() if k != "c_converged"}
    if "mjx_world" in itae:
        against["mjx_world vs c_world"] = rel(itae["mjx_world"], itae["c_world"])
    out = {
        "gains": str(args.gains),
        "config": str(args.config),
        "draws": args.draws,
        "mjx_precision": args.precision,
        "model_ls_iterations": model_cap,
        "world_ls_iterations": [w.mj_model.opt.ls_iterations for w in worlds],
        "converged_solver": body_task.CONVERGED_SOLVER,
        "itae": {k: v.tolist() for k, v in itae.items()},
        "relative_difference": {k: v.tolist() for k, v in against.items()},
        "max_relative_difference": {k: float(v.max()) for k, v in against.items()},
        "worlds_within_1e-3": {k: int((v <= 1e-3).sum()) for k, v in against.items()},
        "seconds": seconds,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"dry-friction-{args.precision}.json").write_text(json.dumps(out, indent=2) + "\n")
    print("| ITAE against | largest relative difference | worlds within 1e-3 |")
    print("|---|---:|---:|")
    for k, v in against.items():
        print(f"| {k} | {v.max():.2e} | {(v <= 1e-3).sum()} of {len(v)} |")


if __name__ == "__main__":
    main()
