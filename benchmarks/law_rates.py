"""How the law and the control rate change a tune: experiments/hardware.toml (1 ms physics step,
one control period of delay, encoder noise, torque-rate limit, the 6 dB / 30 deg floor) tuned with
`[control] law` "exojax" and "ros2" at 1 000, 500 and 250 Hz (`[loop] control_every` 1, 2, 4),
each on the C engine, then re-simulated on the evaluation stream.

Per row: total ITAE, the loop-at-a-time worst gain and phase margin (`exojax.control.margins`,
each law's own C(z)), whether the rollout diverged, and the fraction of controller updates at a
torque limit (|command| within 0.1 % of the joint's limit, over the six joints).

    python benchmarks/law_rates.py --iterations 30 --out runs/law_rates   # a table and rows.json

The coupled six-joint disk margin is not computed here (exojax has no multivariable margin yet).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import numpy as np

from exojax import config as cfg
from exojax import evaluation, tuning
from exojax.control import margins

HARDWARE = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "hardware.toml"
RATES = {1000: 1, 500: 2, 250: 4}  # Hz -> control_every on the 1 ms physics step
LAWS = ("exojax", "ros2")


def row(law: str, hz: int, iterations: int, out: pathlib.Path) -> dict:
    config = cfg.load(HARDWARE)
    config = cfg.override(config, iterations=iterations, backend="mujoco")
    config = cfg.validate(
        dataclasses.replace(
            config,
            loop=dataclasses.replace(config.loop, control_every=RATES[hz]),
            control=dataclasses.replace(config.control, law=law),
        )
    )
    started = time.perf_counter()
    result = tuning.run(config, out / f"{law}-{hz}", force=True)
    metrics, traces = evaluation.simulate(config, result["gains"], "mujoco")
    limit = np.asarray(list(result["controller"]["torque_limit_nm"].values()), float)
    every = RATES[hz]
    updates = np.abs(np.asarray(traces["ctrl"]))[::every]
    at_limit = float(np.mean(updates >= 0.999 * limit))
    gm, pm = margins.worst(metrics["margins"])
    return {
        "law": law,
        "rate_hz": hz,
        "iterations": iterations,
        "itae_total": result["itae"]["total"],
        "evaluated_itae_total": metrics["itae"]["total"],
        "diverged": bool(metrics.get("diverged")),
        "worst_gain_margin_db": gm,
        "worst_phase_margin_deg": pm,
        "floor_met": result["margin_check"]["met"],
        "updates_at_torque_limit": at_limit,
        "wall_s": time.perf_counter() - started,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/law_rates"))
    args = p.parse_args(argv)
    rows = []
    for law in LAWS:
        for hz in RATES:
            rows.append(row(law, hz, args.iterations, args.out))
            print(json.dumps(rows[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rows.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
