"""Where a C-engine step's time goes: the physics, and the NumPy work between steps.

    python benchmarks/c_engine_overhead.py

For one simulation on one thread and 31 on every core, the time per step of a full-horizon
rollout on the NumPy loop (`rollout_mujoco.evaluate(..., native_loop=False)`), of `mujoco.batch`
stepping alone once a step, and of that rollout with its physics step made a no-op (the PID law,
the ITAE sum and the checks alone); then of the native loop (`exojax.engines.mujoco.native`,
the law inside MuJoCo's control callback) and of the same batch's physics alone in one
`Batch.rollout` call, each the median of five; and one call of the PID law alone for 31
simulations. Figures in RESULTS.md (changes 8 and 10).
"""

import functools
import os
import timeit

import numpy as np
from mujoco import batch

from exojax.body import model, task
from exojax.core import pid
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench import median_time, particle_gains

REPEATS = 5


def per_step_us(run, steps):
    return 1e6 * median_time(run, REPEATS) / steps


def physics_alone(the_task, n, nthread, one_call=False):
    sims = batch.Batch(the_task.mj_model, nsim=n, nthread=nthread)
    sims.bind("qpos")[:] = the_task.qpos0
    sims.bind("qvel")[:] = the_task.qvel0
    if one_call:
        sims.rollout(the_task.steps, record=())
        return
    for _ in range(the_task.steps):
        sims.step(None)


def pid_law_us(the_task, n):
    """One call of the PID law on n simulations' six joints, as the rollout makes it."""
    gains = pid.per_actuator(particle_gains(31)[:n])
    error = np.full((n, 6), 0.01)
    state = pid.init(error)
    limit, control = the_task.adr.torque_limit, the_task.control

    def call():
        pid.step(state, error, gains, limit, the_task.dt, control.derivative_tau)

    return 1e6 * min(timeit.repeat(call, number=2000, repeat=REPEATS)) / 2000


def main():
    the_task = task.make_task(model.load_model())
    steps = the_task.steps
    for n, nthread in ((1, 1), (31, os.cpu_count())):
        gains = particle_gains(31)[:n]
        rollout = functools.partial(
            rollout_mujoco.evaluate, the_task, gains, nthread, native_loop=False
        )
        rollout_us = per_step_us(rollout, steps)
        physics_us = per_step_us(functools.partial(physics_alone, the_task, n, nthread), steps)
        real_step = batch.Batch.step
        batch.Batch.step = lambda self, ids=None: None
        try:
            between_us = per_step_us(rollout, steps)
        finally:
            batch.Batch.step = real_step
        print(
            f"{n:2d} simulations, {nthread} threads: rollout {rollout_us:.1f} us a step, physics "
            f"alone {physics_us:.1f}, the work between steps alone {between_us:.1f}"
        )
        native = functools.partial(
            rollout_mujoco.evaluate, the_task, gains, nthread, native_loop=True
        )
        native_us = per_step_us(native, steps)
        one_call = functools.partial(physics_alone, the_task, n, nthread, one_call=True)
        print(
            f"{n:2d} simulations, {nthread} threads: native loop {native_us:.1f} us a step, "
            f"physics alone in one Batch.rollout {per_step_us(one_call, steps):.1f}"
        )
    print(f"the PID law alone, 31 simulations: {pid_law_us(the_task, 31):.1f} us a call")


if __name__ == "__main__":
    main()
