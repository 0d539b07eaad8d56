"""What the integrator changes: ITAE on the C engine and the compiled MJX step's size.

    python benchmarks/integrator_choice.py

Scores the benchmark's 31 gain sets over the paper's horizon under each integrator, against the
model's `implicitfast`, and counts the operations of one compiled MJX step by loop depth as
`exojax.experiments.step_cost` does. Figures in RESULTS.md (change 7).
"""

import mujoco
import numpy as np

from exojax import config as cfg
from exojax.body import model, task
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench import particle_gains
from exojax.experiments.step_cost import hlo_counts_by_loop_depth, traced_step

INTEGRATORS = {
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}


def itae_under(integrator, gains):
    mj_model = model.load_model()
    mj_model.opt.integrator = integrator
    return rollout_mujoco.evaluate(task.make_task(mj_model), gains)


def compiled_step_by_depth(integrator):
    short = cfg.build_task(cfg.override(cfg.default_config(), steps=2))
    short.mj_model.opt.integrator = integrator
    return hlo_counts_by_loop_depth(traced_step(short)[1])


def main():
    gains = particle_gains(31)
    reference = itae_under(INTEGRATORS["implicitfast"], gains)
    for name, integrator in INTEGRATORS.items():
        itae = itae_under(integrator, gains)
        finite = np.isfinite(itae).all(axis=1) & np.isfinite(reference).all(axis=1)
        worst = (np.abs(itae[finite] - reference[finite]) / reference[finite]).max(axis=1)
        # MJX steps Euler, RK4 and implicitfast only.
        depth = compiled_step_by_depth(integrator) if name != "implicit" else "-"
        print(
            f"{name:>12}: finite {finite.sum()}/{len(itae)}, relative to implicitfast: median "
            f"{np.median(worst):.1e}, max {worst.max():.1e}; MJX step by loop depth {depth}"
        )


if __name__ == "__main__":
    main()
