"""How the law and the control rate change a tune: experiments/hardware.toml (1 ms physics step,
one control period of delay, encoder noise, torque-rate limit, the 6 dB / 30 deg floor) tuned with
`[control] law` "exojax" and "ros2" at 1 000, 500 and 250 Hz (`[loop] control_every` 1, 2, 4),
each on the C engine, then re-simulated on the evaluation stream.

Per row: total ITAE, the loop-at-a-time worst gain and phase margin (`exojax.control.margins`,
each law's own C(z), each joint alone with the others held), the disk margins of the six joints'
loop (`exojax.control.disk_margins`, as result.json's `disk_margins`: coupled, every joint
perturbed at once, and the worst loop-at-a-time one, each joint alone with the others closed),
whether the rollout diverged, and the fraction of controller updates at a torque limit
(|command| within 0.1 % of the joint's limit, over the six joints).

    python benchmarks/law_rates.py --iterations 30 --out runs/law_rates   # a table and rows.json

The derivative filter as a choice: `--taus 1,2,5,10,20` tunes the "exojax" law once per filter
time constant (ms, `[control] derivative_tau`) at each rate asked for, e.g.

    python benchmarks/law_rates.py --laws exojax --rates 1000 --taus 1,2,5,10,20 --out runs/taus

and `--tune-tau` tunes each group's filter time constant with the gains (`[control]
tune_derivative_tau`, centred on derivative_tau, within derivative_tau_bounds) instead:

    python benchmarks/law_rates.py --laws exojax --rates 1000 --tune-tau --out runs/tuned-tau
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
from exojax.control import disk_margins, margins
from exojax.core import gainset

HARDWARE = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "hardware.toml"
RATES = {1000: 1, 500: 2, 250: 4}  # Hz -> control_every on the 1 ms physics step
LAWS = ("exojax", "ros2")
DEFAULT_TAU = 0.005  # s, [control] derivative_tau's default: its rows say nothing of the filter


def row(
    law: str,
    hz: int,
    iterations: int,
    out: pathlib.Path,
    tau_ms: float | None = None,
    tune_tau: bool = False,
) -> dict:
    """One tune and its evaluation: `law` at `hz`, the "exojax" law's filter at `tau_ms` ms (None:
    the config's, 5 ms), or with `tune_tau` each group's filter tuned with the gains."""
    config = cfg.load(HARDWARE)
    config = cfg.override(config, iterations=iterations, backend="mujoco")
    control = dataclasses.replace(config.control, law=law)
    if tau_ms is not None:
        control = dataclasses.replace(control, derivative_tau=tau_ms / 1000)
    if tune_tau:
        control = dataclasses.replace(control, tune_derivative_tau=True)
    config = cfg.validate(
        dataclasses.replace(
            config, loop=dataclasses.replace(config.loop, control_every=RATES[hz]), control=control
        )
    )
    started = time.perf_counter()
    name = f"{law}-{hz}" if tau_ms is None else f"{law}-{hz}-tau{tau_ms:g}ms"
    name += "-tuned-tau" if tune_tau else ""
    result = tuning.run(config, out / name, force=True)
    # The gains with each group's tuned Tf where there are (result.json's derivative_tau_s).
    metrics, traces = evaluation.simulate(config, gainset.from_json(result), "mujoco")
    limit = np.asarray(list(result["controller"]["torque_limit_nm"].values()), float)
    every = RATES[hz]
    updates = np.abs(np.asarray(traces["ctrl"]))[::every]
    at_limit = float(np.mean(updates >= 0.999 * limit))
    gm, pm = margins.worst(metrics["margins"])
    disk = result["disk_margins"]
    alone = disk_margins.worst_loop_at_a_time(disk)
    return {
        "law": law,
        "rate_hz": hz,
        # the "exojax" law's derivative filter (s); the "ros2" law has none
        "derivative_tau_s": config.control.derivative_tau if law == "exojax" else None,
        # each group's tuned filter (s) where it was tuned with the gains, else None
        "tuned_derivative_tau_s": result.get(gainset.TAU_KEY),
        # the set itself, so that any later check of a row (its held loops' margins, say) can be
        # rerun on it
        "gains": result["gains"],
        "iterations": iterations,
        "itae_total": result["itae"]["total"],
        "evaluated_itae_total": metrics["itae"]["total"],
        "diverged": bool(metrics.get("diverged")),
        "worst_gain_margin_db": gm,
        "worst_phase_margin_deg": pm,
        "floor_met": result["margin_check"]["met"],
        "disk_stable": disk["stable"],
        "disk_margin_coupled": disk["coupled"]["disk_margin"],
        "disk_gain_margin_db_coupled": disk["coupled"]["gain_margin_db"],
        "disk_phase_margin_deg_coupled": disk["coupled"]["phase_margin_deg"],
        "disk_frequency_hz_coupled": disk["coupled"]["frequency_hz"],
        "disk_margin_loop_at_a_time": alone["disk_margin"],
        "disk_gain_margin_db_loop_at_a_time": alone["gain_margin_db"],
        "disk_phase_margin_deg_loop_at_a_time": alone["phase_margin_deg"],
        "disk_joint_loop_at_a_time": alone["joint"],
        "updates_at_torque_limit": at_limit,
        "wall_s": time.perf_counter() - started,
    }


def _number(value, digits: int) -> str:
    return "inf" if value is None else f"{value:.{digits}f}"


def table(rows: list[dict]) -> str:
    """The rows as the Markdown table of docs/hardware-loop.md."""
    lines = [
        "| law | rate | total ITAE (rad s²) | worst GM (dB) | worst PM (deg) "
        "| disk, coupled: DGM (dB) / DPM (deg) | disk, loop-at-a-time: DGM / DPM (joint) "
        "| floor met | updates at a torque limit |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    for r in rows:
        coupled = (
            f"{_number(r['disk_gain_margin_db_coupled'], 1)} / "
            f"{_number(r['disk_phase_margin_deg_coupled'], 1)}"
            if r["disk_stable"]
            else "unstable"
        )
        alone = (
            f"{_number(r['disk_gain_margin_db_loop_at_a_time'], 1)} / "
            f"{_number(r['disk_phase_margin_deg_loop_at_a_time'], 1)} "
            f"({r['disk_joint_loop_at_a_time']})"
        )
        law = r["law"]
        if r.get("tuned_derivative_tau_s"):
            # " / " between groups: the line's commas become spaces (the rate's thousands).
            law += (
                " (Tf tuned in ms: "
                + " / ".join(f"{g} {1000 * t:.3g}" for g, t in r["tuned_derivative_tau_s"].items())
                + ")"
            )
        elif r.get("derivative_tau_s") is not None and r["derivative_tau_s"] != DEFAULT_TAU:
            law += f" (Tf {1000 * r['derivative_tau_s']:g} ms)"
        lines.append(
            f"| {law} | {r['rate_hz']:,} Hz".replace(",", " ")
            + f" | {r['itae_total']:.3f} | {_number(r['worst_gain_margin_db'], 1)} "
            f"| {_number(r['worst_phase_margin_deg'], 1)} | {coupled} | {alone} "
            f"| {'yes' if r['floor_met'] else 'no'} | {100 * r['updates_at_torque_limit']:.0f} % |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/law_rates"))
    p.add_argument("--laws", default=",".join(LAWS), help="comma-separated, of " + ", ".join(LAWS))
    p.add_argument("--rates", default=",".join(map(str, RATES)), help="Hz, of 1000, 500, 250")
    p.add_argument("--taus", default="", help='ms, the "exojax" law\'s filters (default: 5 ms)')
    p.add_argument(
        "--tune-tau",
        action="store_true",
        help="tune each group's filter time constant with the gains (the exojax law's rows)",
    )
    args = p.parse_args(argv)
    laws, rates = args.laws.split(","), [int(r) for r in args.rates.split(",")]
    taus = [float(t) for t in args.taus.split(",")] if args.taus else [None]
    if not set(laws) <= set(LAWS) or not set(rates) <= set(RATES):
        p.error(f"--laws within {LAWS}, --rates within {tuple(RATES)}")
    rows = []
    for law in laws:
        for hz in rates:
            for tau_ms in taus if law == "exojax" else [None]:
                tune_tau = args.tune_tau and law == "exojax"
                rows.append(row(law, hz, args.iterations, args.out, tau_ms, tune_tau))
                print(json.dumps(rows[-1]), flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rows.json").write_text(json.dumps(rows, indent=2) + "\n")
    (args.out / "table.md").write_text(table(rows))
    print(table(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
