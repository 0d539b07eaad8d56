"""Z-N of a cohort: every patient's searches one after another against all of them in lockstep.

    python benchmarks/zn_lockstep.py [patients]

`[zn.run_zn(m) for m in models]` and `zn.run_zn_many(models)` on the same patients (default 8,
heights and masses spread over the supported range), each timed once in one process after the
native loop has loaded, the lockstep timed before and after the sequential run so that a change
in the machine's load shows; the results must be equal. Prints one JSON line. Figures in
RESULTS.md (change 12).
"""

import json
import os
import sys
import time

import numpy as np

from exojax import config as cfg
from exojax import zn
from exojax.engines.mujoco import native


def patients(n: int) -> list:
    """n subjects from 1.50 m/45 kg to 1.95 m/110 kg, mass rising with height."""
    heights, masses = np.linspace(1.50, 1.95, n), np.linspace(45.0, 110.0, n)
    return [
        cfg.build_model(cfg.override(cfg.default_config(), height=float(h), mass=float(m)))
        for h, m in zip(heights, masses, strict=True)
    ]


def timed(run):
    start = time.perf_counter()
    result = run()
    return result, time.perf_counter() - start


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    assert native.available(), "the native loop does not load here"
    models = patients(n)
    together, lockstep_s = timed(lambda: zn.run_zn_many(models))
    one_by_one, sequential_s = timed(lambda: [zn.run_zn(m) for m in models])
    again, lockstep_again_s = timed(lambda: zn.run_zn_many(models))
    print(
        json.dumps(
            {
                "patients": n,
                "cpus": os.cpu_count(),
                "load_1min": os.getloadavg()[0],
                "sequential_s": round(sequential_s, 2),
                "lockstep_s": [round(lockstep_s, 2), round(lockstep_again_s, 2)],
                "equal": together == one_by_one == again,
            }
        )
    )


if __name__ == "__main__":
    main()
