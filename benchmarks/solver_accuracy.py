"""How far solver iteration caps move ITAE, and how many solver trips a step takes, C engine.

    python benchmarks/solver_accuracy.py

Scores the benchmark's 31 gain sets (0.5 to 1.5 times Z-N-like gains, `bench.particle_gains`)
over the paper's horizon with Newton at several caps, against a converged solve (100
iterations, 50 line-search iterations, tolerance 1e-12), and, as a yardstick for how sensitive
those scores are, against the converged solve of gains moved by one part in a million. For each
cap it also gives the mean over steps of the batch's largest Newton iteration count: a vmapped
MJX step runs its solver loop until the slowest simulation is done, so this is (near enough)
the solver trips MJX runs a step. Figures in RESULTS.md (change 5).
"""

import numpy as np

from exojax.body import model, task
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench import particle_gains

CONVERGED = (100, 50, 1e-12)
# The model's setting, the one it had before, then others around them.
CAPS = [(8, 4), (4, 8), (4, 4), (8, 2), (6, 4), (2, 4)]


def _task(iterations, ls_iterations, tolerance=None):
    mj_model = model.load_model()
    mj_model.opt.iterations, mj_model.opt.ls_iterations = iterations, ls_iterations
    if tolerance is not None:
        mj_model.opt.tolerance = tolerance
    return task.make_task(mj_model)


def report(name, itae, reference, trips=""):
    finite = np.isfinite(itae).all(axis=1)
    worst = (np.abs(itae[finite] - reference[finite]) / reference[finite]).max(axis=1)
    print(
        f"{name:>26}: finite {finite.sum():2d}/{len(itae)}, relative to converged: "
        f"median {np.median(worst):.1e}, max {worst.max():.1e}{trips}"
    )


def main():
    gains = particle_gains(31)
    reference = rollout_mujoco.evaluate(_task(*CONVERGED), gains)
    for iterations, ls_iterations in CAPS:
        capped = _task(iterations, ls_iterations)
        itae = rollout_mujoco.evaluate(capped, gains)
        slowest = rollout_mujoco.solver_iterations(capped, gains).max(axis=1)
        trips = f"; batch's solver trips a step {slowest.mean():.2f} (max {slowest.max()})"
        report(f"{iterations} iterations, {ls_iterations} line", itae, reference, trips)
    perturbed = rollout_mujoco.evaluate(_task(*CONVERGED), gains * (1 + 1e-6))
    report("converged, gains x (1+1e-6)", perturbed, reference)


if __name__ == "__main__":
    main()
