"""results.json of this folder's runs: per form, the tune's and evaluate's ITAE, the worst
margins, the steps at the torque limit (from evaluate's traces.npz, `metrics.at_limit`), and the
gains. Usage: python summary.py RUNS_DIR > results.json (RUNS_DIR/<form>, RUNS_DIR/<form>-eval)."""

import json
import pathlib
import sys

import numpy as np

from exojax.core import metrics
from exojax.core.joints import JOINT_NAMES

runs = pathlib.Path(sys.argv[1])
out = {}
for form in ("difference", "velocity", "velocity-noisy"):
    result = json.loads((runs / form / "result.json").read_text())
    evaluated = json.loads((runs / f"{form}-eval" / "metrics.json").read_text())
    traces = np.load(runs / f"{form}-eval" / "traces.npz")
    limit = np.array([result["controller"]["torque_limit_nm"][j] for j in JOINT_NAMES])
    steps = metrics.at_limit(traces["ctrl"], limit).sum(axis=0)
    gms = [m["gain_margin_db"] for m in result["margins"].values()]
    pms = [m["phase_margin_deg"] for m in result["margins"].values()]
    out[form] = {
        "interfaces": result["controller"]["ros2"]["reference_and_state_interfaces"],
        "gains": result["gains"],
        "tune_itae": result["itae"],
        "evaluate_itae": evaluated["itae"],
        "diverged": bool(evaluated.get("diverged", False)),
        "max_error_deg": evaluated["max_error_deg"],
        "worst_gain_margin_db": min(g for g in gms if g is not None),
        "worst_phase_margin_deg": min(p for p in pms if p is not None),
        "margins": result["margins"],
        "disk_margin_coupled": result["disk_margins"]["coupled"],
        "margin_check": result.get("margin_check"),
        "steps_at_limit": dict(zip(JOINT_NAMES, map(int, steps), strict=True)),
        "steps": int(len(traces["ctrl"])),
        "wall_s": result["wall_s"],
    }
print(json.dumps(out, indent=2))
