"""The rollout on the MuJoCo C engine: `mujoco.batch.Batch` steps all particles on all cores.

The PID law runs in NumPy between physics steps (the batch releases the GIL while it steps), so
it is exactly the law the MJX rollout runs.
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch

from exojax import JOINT_NAMES, metrics, pid
from exojax.task import Task


def _run(task: Task, gains: np.ndarray, nthread: int, record: bool):
    gains = np.asarray(gains, dtype=float)
    n = len(gains)
    adr, dt, control = task.adr, task.dt, task.control
    sims = batch.Batch(task.mj_model, nsim=n, nthread=nthread)
    qpos, qvel, ctrl, act = (sims.bind(f) for f in ("qpos", "qvel", "ctrl", "act"))
    force = sims.bind("actuator_force") if record else None
    niter = sims.bind("solver_niter") if record else None
    qpos[:] = task.qpos0
    qvel[:] = task.qvel0
    act[:] = 0.0
    per_act = pid.per_actuator(gains)
    error = task.qref[0] - qpos[:, adr.qpos]
    state = pid.init(error)
    itae = np.zeros((n, 6))
    abs_prev, t_prev = np.abs(error), 0.0
    diverged = np.zeros(n, dtype=bool)
    rec = {k: np.zeros((task.steps, n, 6)) for k in ("q", "ctrl", "tau")} if record else None
    if record:
        rec["solver_niter"] = np.zeros((task.steps, n), dtype=int)
    with np.errstate(invalid="ignore", over="ignore"):
        for k in range(task.steps):
            t = k * dt
            q = qpos[:, adr.qpos]
            error = task.qref[k] - q
            abs_e = np.abs(error)
            itae += metrics.itae_increment(t_prev, abs_prev, t, abs_e, dt)
            abs_prev, t_prev = abs_e, t
            u, state = pid.step(state, error, per_act, adr.torque_limit, dt, control.derivative_tau)
            bad = ~np.isfinite(u)
            diverged |= bad.any(-1) | ~(abs_e <= control.max_error).all(-1)
            u = np.where(bad, 0.0, u)
            ctrl[:, adr.actuator] = u
            if record:
                rec["q"][k], rec["ctrl"][k] = q, u
            alive = np.flatnonzero(~diverged)
            try:
                # A diverged simulation is out of the running: stepping it costs time for nothing.
                sims.step(None if len(alive) == n else alive)
            except batch.SimulationError as err:
                diverged[err.ids] = True
            if record:
                rec["tau"][k] = force[:, adr.actuator]
                rec["solver_niter"][k] = niter.max(axis=-1)  # the slowest island
    score = np.where(diverged[:, None], np.inf, metrics.per_group(itae, gains.shape[-2]))
    return score, rec


def evaluate(task: Task, gains: np.ndarray, nthread: int = 0) -> np.ndarray:
    """ITAE per particle and joint kind.

    Args:
        task: the prepared task.
        gains: (P, K, 3) particle x gain group x (Kp, Ki, Kd): K = 3 joint kinds (hip, knee,
            ankle; left and right share them) or K = 6 joints (`exojax.JOINT_NAMES` order).
        nthread: threads for the batch; 0 takes every core.

    Returns:
        (P, K) ITAE per group (for K = 3 left and right summed); +inf where the particle
        diverged.
    """
    return _run(task, gains, nthread, record=False)[0]


def solver_iterations(task: Task, gains: np.ndarray) -> np.ndarray:
    """(T, P) Newton iterations each simulation's constraint solve took at each step."""
    return _run(task, gains, nthread=0, record=True)[1]["solver_niter"]


def traces(task: Task, gains: np.ndarray) -> dict:
    """Full traces of one gain set (K, 3): t (T,), qref q ctrl tau (T, 6), and the ITAE (K,)."""
    score, rec = _run(task, np.asarray(gains)[None], nthread=1, record=True)
    return {
        "t": task.times,
        "qref": task.qref.copy(),
        "q": rec["q"][:, 0],
        "ctrl": rec["ctrl"][:, 0],
        "tau": rec["tau"][:, 0],
        "itae": score[0],
        "qpos0": task.qpos0.copy(),
        "qvel0": task.qvel0.copy(),
    }


def ankle_point_error(task: Task, q: np.ndarray, qpos_trunk: np.ndarray | None = None):
    """Distance (m) of each ankle from where the reference pose puts it, for joint traces q (T, 6).

    The ankle is its joint's anchor (`xanchor`), so the figure needs no named site and holds for
    any model. The trunk is held at qpos0 for both poses: the figure isolates the joints'
    tracking.
    """
    m = task.mj_model
    d = mujoco.MjData(m)
    ankles = task.adr.joint[[JOINT_NAMES.index("ankle_l"), JOINT_NAMES.index("ankle_r")]]
    out = np.zeros((len(q), 2))
    for k in range(len(q)):
        where = []
        for pose in (q[k], task.qref[k]):
            d.qpos[:] = task.qpos0
            d.qpos[task.adr.qpos] = pose
            mujoco.mj_kinematics(m, d)
            where.append(d.xanchor[ankles].copy())
        out[k] = np.linalg.norm(where[0] - where[1], axis=1)
    return out
