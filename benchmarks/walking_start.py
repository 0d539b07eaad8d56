"""The walking start against a start at rest: experiments/loaded.toml's default subject with the
gains tuned from rest on 2026-12-22 (benchmarks/cpu-2026-12-22/loaded-stance/rows.json), C engine,
evaluation stream, cycles 2-4 of 4: each joint's mean error, the steps at a torque limit, each
foot's peak vertical force.

    python benchmarks/walking_start.py > benchmarks/cpu-2026-12-25/loaded-stance/walking-start.txt
"""

import dataclasses
import json
import pathlib

import numpy as np

from exojax import config as cfg
from exojax.engines.mujoco import rollout
from exojax.runs import gains_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROWS = ROOT / "benchmarks" / "cpu-2026-12-22" / "loaded-stance" / "rows.json"
config = cfg.validate(
    cfg.override(cfg.load(ROOT / "experiments" / "loaded.toml"), backend="mujoco")
)
task = cfg.build_task(config)
gains = gains_files.coerce(json.loads(ROWS.read_text())[0]["gains"]).values
weight = 9.81 * task.mj_model.body_subtreemass[0]
print("start  mean_error_deg(hip_l knee_l ankle_l hip_r knee_r ankle_r)  at_limit  peak_BW(l r)")
for name, t in (
    ("walking", task),
    ("rest", dataclasses.replace(task, qvel0=np.zeros_like(task.qvel0))),
):
    tr = rollout.traces(t, gains)
    c = len(tr["q"]) // 4
    error = np.degrees(np.abs(tr["q"] - tr["qref"]))[c:].mean(0)
    at_limit = (np.abs(tr["ctrl"]) >= t.adr.torque_limit - 1e-6)[c:].mean(0)
    peak = (tr["foot_force"][c:] / weight).max(0)
    print(name, error.round(1), at_limit.round(3), peak.round(2))
