"""Whether the loaded ankle's error is its torque limit: the default subject's set of
benchmarks/cpu-2026-12-25/loaded-stance/ (experiments/loaded.toml) re-simulated with the
ankles' limit at 60 (the built-in motor's), 100 and 150 N m, C engine, evaluation stream, cycles
2-4 of 4: mean error per joint, the steps at a limit, the ankles' largest command.

    python benchmarks/ankle_limit.py > benchmarks/cpu-2026-12-25/loaded-stance/ankle-limit.txt
"""

import copy
import dataclasses
import json
import pathlib

import numpy as np

from exojax import config as cfg
from exojax.engines.mujoco import rollout
from exojax.runs import gains_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROWS = ROOT / "benchmarks" / "cpu-2026-12-25" / "loaded-stance" / "rows.json"
config = cfg.validate(
    cfg.override(cfg.load(ROOT / "experiments" / "loaded.toml"), backend="mujoco")
)
task = cfg.build_task(config)
gains = gains_files.coerce(json.loads(ROWS.read_text())[0]["gains"]).values
ankles = np.arange(6) % 3 == 2
print(
    "limit_Nm  mean_error_deg(hip_l knee_l ankle_l hip_r knee_r ankle_r)  at_limit  max|u|_ankles"
)
for limit in (60.0, 100.0, 150.0):
    m = copy.copy(task.mj_model)
    m.actuator_ctrlrange[task.adr.actuator[ankles]] = [-limit, limit]
    torque_limit = np.where(ankles, limit, task.adr.torque_limit)
    t = dataclasses.replace(
        task, mj_model=m, adr=dataclasses.replace(task.adr, torque_limit=torque_limit)
    )
    tr = rollout.traces(t, gains)
    c = len(tr["q"]) // 4
    error = np.degrees(np.abs(tr["q"] - tr["qref"]))[c:].mean(0)
    at_limit = (np.abs(tr["ctrl"]) >= torque_limit - 1e-6)[c:].mean(0)
    print(limit, error.round(2), at_limit.round(3), np.abs(tr["ctrl"][c:, ankles]).max(0).round(1))
