"""What the harness's spring (`[exo] harness_stiffness`, with `support_damping`) changes in the
loaded walk, with the gains held fixed: experiments/loaded.toml (constant-force harness, 30 %)
against the same with a spring about the closed gait's mean waist height, C engine, evaluation
stream, cycles 2-4 of 4. Two gain sets: issue 25's fixed set, hip (600, 300, 30), knee (400, 200,
20), ankle (150, 60, 5), and the default subject's set tuned on the constant-force harness
(`benchmarks/cpu-2026-12-25/loaded-stance/rows.json`). Per row, issue 25's loading and tracking
figures (`loaded_stance.row`'s keys).

    python benchmarks/harness_spring.py > benchmarks/cpu-2026-12-25/harness-spring/rows.txt
"""

import dataclasses
import json
import pathlib

from exojax import config as cfg
from exojax import evaluation
from exojax.runs import gains_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
TUNED = ROOT / "benchmarks" / "cpu-2026-12-25" / "loaded-stance" / "rows.json"
FIXED = {
    "hip": {"kp": 600.0, "ki": 300.0, "kd": 30.0},
    "knee": {"kp": 400.0, "ki": 200.0, "kd": 20.0},
    "ankle": {"kp": 150.0, "ki": 60.0, "kd": 5.0},
}
SUPPORTS = [(0.0, 100.0), (0.0, 2000.0), (5000.0, 2000.0), (1.0e4, 1000.0), (1.0e4, 2000.0)]


def _rounded(value: float | None) -> float | None:
    """A figure to two decimals; None (not measured: no heel strike in the window) as it is."""
    return None if value is None else round(value, 2)


def figures(metrics: dict) -> dict:
    loading = metrics["loading"]
    feet = loading["feet"]
    return {
        "mean_error_deg": [round(v, 2) for v in metrics["mean_error_deg"].values()],
        "legs_bw_mean_min": [round(loading["legs_share_bw"][k], 3) for k in ("mean", "min")],
        "duty_factor": [round(feet[s]["duty_factor"], 3) for s in "lr"],
        "double_support": round(loading["double_support"], 3),
        "peak_bw": [round(feet[s]["peak_bw"], 2) for s in "lr"],
        "heel_strike_bw": [_rounded(feet[s]["heel_strike_transient_bw"]) for s in "lr"],
        "clearance_mm_contacts": [round(loading["min_clearance_mm"], 1), loading["swing_contacts"]],
        "penetration_mm": round(loading["penetration_mm"], 1),
        "stance_slip_mm": round(loading["stance_slip_mm"], 1),
        "at_limit_max": round(max(loading["torque_limit_fraction"].values()), 4),
        "diverged": bool(metrics.get("diverged")),
    }


def main() -> None:
    base = cfg.validate(
        cfg.override(cfg.load(ROOT / "experiments" / "loaded.toml"), backend="mujoco")
    )
    tuned = json.loads(TUNED.read_text())[0]["gains"]
    for name, gains in (("issue 25's fixed set", FIXED), ("tuned on the constant force", tuned)):
        for stiffness, damping in SUPPORTS:
            exo = dataclasses.replace(
                base.exo, harness_stiffness=stiffness, support_damping=damping
            )
            config = cfg.validate(dataclasses.replace(base, exo=exo))
            metrics, _ = evaluation.simulate(config, gains_files.coerce(gains), "mujoco")
            row = {"gains": name, "harness_stiffness": stiffness, "support_damping": damping}
            print(json.dumps({**row, **figures(metrics)}), flush=True)


if __name__ == "__main__":
    main()
