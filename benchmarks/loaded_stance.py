"""The loaded stance against normal walking: experiments/loaded.toml tuned on the C engine for the
default, the smallest and the largest supported subject, each re-simulated on the evaluation
stream, and judged against issue 25's criteria (cycles 2-4 of 4).

Per subject: the legs' mean and least share of the weight against 1 - the harness's fraction, each
foot's duty factor, double support, peak and heel-strike transient, the push-off to loading peak
ratio, the least swing clearance, penetration and stance slip, the mean error per joint kind, the
steps at a torque limit, and the worst margins with the stance loaded.

    python benchmarks/loaded_stance.py --iterations 30 --out runs/loaded_stance  # rows, table
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

from exojax import config as cfg
from exojax import evaluation, tuning
from exojax.body import anthropometry
from exojax.control import margins
from exojax.runs.jsonio import json_safe

LOADED = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "loaded.toml"
SUBJECTS = {
    "default": anthropometry.default_subject(),
    "smallest": anthropometry.Subject(anthropometry.HEIGHT_RANGE[0], anthropometry.MASS_RANGE[0]),
    "largest": anthropometry.Subject(anthropometry.HEIGHT_RANGE[1], anthropometry.MASS_RANGE[1]),
}


def criteria(fraction: float) -> dict:
    """Each criterion as (what it reads, its test), issue 25's "Done when"."""
    return {
        "legs' mean share within 0.05 BW of 1 - fraction": (
            "legs_mean_bw",
            lambda v: abs(v - (1 - fraction)) <= 0.05,
        ),
        "legs' least share >= 0.3 BW": ("legs_min_bw", lambda v: v >= 0.3),
        "duty factor 0.58-0.68 per foot": (
            "duty_factor",
            lambda v: all(0.58 <= x <= 0.68 for x in v),
        ),
        "double support 0.15-0.30": ("double_support", lambda v: 0.15 <= v <= 0.30),
        "peak <= 1.3 BW per foot": ("peak_bw", lambda v: max(v) <= 1.3),
        "heel-strike transient <= 1.5 BW": ("heel_strike_bw", lambda v: max(v) <= 1.5),
        "least swing clearance >= 10 mm, no swing contact": (
            "clearance",
            lambda v: v[0] is not None and v[0] >= 10.0 and v[1] == 0,
        ),
        "penetration <= 3 mm": ("penetration_mm", lambda v: v <= 3.0),
        "stance slip <= 10 mm": ("stance_slip_mm", lambda v: v <= 10.0),
        "mean error <= 2 / 2 / 3 deg": (
            "mean_error_deg",
            lambda v: v["hip"] <= 2 and v["knee"] <= 2 and v["ankle"] <= 3,
        ),
        "< 1 % of steps at a torque limit": ("limit_fraction_max", lambda v: v < 0.01),
        "GM >= 6 dB, PM >= 30 deg loaded": (
            "worst_margins",
            lambda v: v[0] is not None and v[0] >= 6 and v[1] is not None and v[1] >= 30,
        ),
    }


def _met(test, value) -> bool:
    """A criterion's test; a figure the loading block could not measure (null: a diverged run's,
    or no stance) meets none."""
    try:
        return bool(test(value))
    except TypeError:
        return False


def row(name: str, iterations: int, out: pathlib.Path, path: pathlib.Path = LOADED) -> dict:
    config = cfg.override(cfg.load(path), iterations=iterations, backend="mujoco")
    config = cfg.validate(dataclasses.replace(config, subject=SUBJECTS[name]))
    started = time.perf_counter()
    result = tuning.run(config, out / name, force=True)
    metrics, _ = evaluation.simulate(config, result["gains"], "mujoco")
    measured = {
        "subject": name,
        "height_m": config.subject.height,
        "mass_kg": config.subject.mass,
        "iterations": iterations,
        "gains": result["gains"],
        **figures(metrics),
        "wall_s": time.perf_counter() - started,
    }
    fraction = config.exo.support_fraction
    measured["met"] = {
        label: _met(test, measured[key]) for label, (key, test) in criteria(fraction).items()
    }
    return measured


def figures(metrics: dict) -> dict:
    """Issue 25's figures of one evaluation's metrics.json content (what `criteria` reads)."""
    loading = metrics["loading"]
    feet = loading["feet"]
    return {
        "itae_total": metrics["itae"]["total"],
        "diverged": bool(metrics.get("diverged")),
        "legs_mean_bw": loading["legs_share_bw"]["mean"],
        "legs_min_bw": loading["legs_share_bw"]["min"],
        "duty_factor": [feet[s]["duty_factor"] for s in ("l", "r")],
        "double_support": loading["double_support"],
        "peak_bw": [feet[s]["peak_bw"] for s in ("l", "r")],
        "heel_strike_bw": [feet[s]["heel_strike_transient_bw"] for s in ("l", "r")],
        "push_off_to_loading": [feet[s]["push_off_to_loading"] for s in ("l", "r")],
        "clearance": [loading["min_clearance_mm"], loading["swing_contacts"]],
        "penetration_mm": loading["penetration_mm"],
        "stance_slip_mm": loading["stance_slip_mm"],
        "mean_error_deg": metrics["mean_error_deg"],
        "limit_fraction_max": max(
            (v for v in loading["torque_limit_fraction"].values() if v is not None), default=None
        ),
        "worst_margins": list(margins.worst(metrics["margins"])),
    }


def table(rows: list[dict]) -> str:
    labels = list(rows[0]["met"])
    keys = {label: key for label, (key, _) in criteria(0.3).items()}
    head = "| criterion | " + " | ".join(r["subject"] for r in rows) + " |"
    lines = [head, "|---" * (len(rows) + 1) + "|"]
    for label in labels:
        cells = []
        for r in rows:
            value = r[keys[label]]
            cells.append(f"{_fmt(value)} {'met' if r['met'][label] else '**not met**'}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    ratio = " | ".join(_fmt(r["push_off_to_loading"]) for r in rows)
    lines.append(f"| push-off / loading peak (reported) | {ratio} |")
    return "\n".join(lines) + "\n"


def _fmt(value) -> str:
    if isinstance(value, dict):
        return " / ".join(_fmt(v) for v in value.values())
    if isinstance(value, list | tuple):
        return " / ".join(_fmt(v) for v in value)
    if value is None:
        return "none"
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=30)
    p.add_argument("--subjects", nargs="+", default=list(SUBJECTS), choices=list(SUBJECTS))
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/loaded_stance"))
    p.add_argument("--config", type=pathlib.Path, default=LOADED, help="default: %(default)s")
    args = p.parse_args(argv)
    rows = []
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.subjects:
        rows.append(row(name, args.iterations, args.out, args.config))
        print(json.dumps(json_safe(rows[-1])), flush=True)
        (args.out / "rows.json").write_text(json.dumps(json_safe(rows), indent=2) + "\n")
    (args.out / "table.md").write_text(table(rows))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
