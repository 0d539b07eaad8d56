"""What the harness's spring (`[exo] harness_stiffness`, with `support_damping`) changes in the
loaded walk, with the gains held fixed: experiments/loaded.toml (constant-force harness, 30 %)
against the same with a spring about the closed gait's mean waist height, C engine, evaluation
stream, cycles 2-4 of 4. Two gain sets: issue 25's fixed set, hip (600, 300, 30), knee (400, 200,
20), ankle (150, 60, 5), and the default subject's set tuned on the constant-force harness
(`benchmarks/cpu-2026-12-25/loaded-stance/rows.json`). Per row, issue 25's figures
(`loaded_stance.figures`) and, per foot, what its contacts do:
- `touches`, `short_touches`: its runs of some sphere on or in the floor, and how many of them
  last less than `loading.MIN_PHASE_S` (a foot that flickers on and off the floor);
- `swing_lowest`: for each swing the loading block delimits (by load), the foot's own gait phase
  at its lowest point in the swing's middle half and its vertical force there (BW): a touch near
  toe-off carrying load is the stance foot reloading, one in mid-swing a strike.

    python benchmarks/harness_spring.py > benchmarks/cpu-2026-12-25/harness-spring/rows.txt
"""

import dataclasses
import json
import pathlib

import numpy as np
from loaded_stance import figures  # this folder's script: the figures, one definition

from exojax import config as cfg
from exojax import evaluation
from exojax.core import loading
from exojax.runs import gains_files

ROOT = pathlib.Path(__file__).resolve().parents[1]
TUNED = ROOT / "benchmarks" / "cpu-2026-12-25" / "loaded-stance" / "rows.json"
FIXED = {
    "hip": {"kp": 600.0, "ki": 300.0, "kd": 30.0},
    "knee": {"kp": 400.0, "ki": 200.0, "kd": 20.0},
    "ankle": {"kp": 150.0, "ki": 60.0, "kd": 5.0},
}
SUPPORTS = [(0.0, 100.0), (0.0, 2000.0), (5000.0, 2000.0), (1.0e4, 1000.0), (1.0e4, 2000.0)]


def contacts(traces: dict, metrics: dict, period: float) -> dict:
    """Per foot: its touches of the floor and the lowest point of each swing (see the module)."""
    t = traces["t"]
    dt = float(t[1] - t[0])
    window = (t >= metrics["loading"]["window_s"][0]) & (t < metrics["loading"]["window_s"][1])
    shortest = max(1, int(round(loading.MIN_PHASE_S / dt)))
    out = {}
    for f, side in enumerate(traces["foot_sides"]):
        geoms = np.asarray(traces["contact_geom_side"]) == side
        height = traces["contact_geom_height"][window][:, geoms].min(axis=1)
        force = traces["foot_force"][window, f] / traces["body_weight_n"]
        # The foot's own phase: the right leg's cycle starts half a cycle after the left's.
        phase = (t[window] / period - (0.5 if side == "r" else 0.0)) % 1.0
        touches = loading.runs(height <= 0.0)
        stances = loading.runs(loading.stance_mask(force > loading.LOADED_BW, shortest))
        lowest = []
        for (_, a), (b, _) in zip(stances[:-1], stances[1:], strict=True):
            lo, hi = a + (b - a) // 4, a + (3 * (b - a) + 3) // 4
            k = lo + int(np.argmin(height[lo:hi]))
            lowest.append([round(float(phase[k]), 3), round(float(force[k]), 3)])
        out[side] = {
            "touches": len(touches),
            "short_touches": sum(b - a < shortest for a, b in touches),
            "swing_lowest": lowest,
        }
    return out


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
            metrics, traces = evaluation.simulate(config, gains_files.coerce(gains), "mujoco")
            row = {"gains": name, "harness_stiffness": stiffness, "support_damping": damping}
            row |= figures(metrics) | {"contacts": contacts(traces, metrics, config.gait.period)}
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
