"""The rollout on the MuJoCo C engine: `mujoco.batch.Batch` steps all particles on all cores.

Two loops run the same law (`exojax.core.pid`, the law the MJX rollout runs) and the same ITAE:
- native (the default where it loads): the whole horizon in one `Batch.rollout` call, the law
  and the ITAE sum inside MuJoCo's control callback on every thread
  (`exojax.engines.mujoco.native`);
- NumPy: the law between physics steps in Python (the batch releases the GIL while it steps),
  the reference the native loop is tested against, and the fallback where it cannot load.
Both score +inf for a particle whose command is not finite, whose error passes the limit, or
whose MuJoCo warning counters rise, and stop it alike: the step the divergence rule fires at
still runs, the next does not, and the command its replay records reads NaN from there (so its
loading traces end at the same step on both).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch

from exojax.body.task import Task
from exojax.core import metrics, pid
from exojax.core.joints import JOINT_NAMES
from exojax.engines.batch import ScenarioError, loops_differ, same_loop_but_world
from exojax.engines.mujoco import feet, native

NEEDS_NATIVE = (
    "worlds of their own controller delay or encoder noise need the native loop (numba): "
    "install it, or keep [uncertainty] delay_periods and noise_std nominal"
)


def require_world_loops(varies_loop: bool, native_loop: bool | None = None) -> None:
    """Refuse, before anything runs, worlds of their own loop (`UncertaintyConfig.varies_loop`)
    where the native loop is not what runs them: the NumPy loop closes over one loop.

    Raises:
        ScenarioError: one line naming what to install or keep nominal.
    """
    if varies_loop and not (native_loop is not False and native.available()):
        raise ScenarioError(NEEDS_NATIVE)


def _use_native(tasks, native_loop: bool | None) -> bool:
    """native_loop None: the native loop where it loads and the models have room for it."""
    room = all(native.supports(t.mj_model) for t in tasks)
    if native_loop is None:
        return room and native.available()
    if native_loop and not room:
        raise ValueError(
            "the model has no room for the native loop: compile it through compile_spec"
        )
    return native_loop


def _run(
    tasks,
    scenario,
    gains,
    nthread: int,
    record: bool,
    native_loop=None,
    noise=None,
    replay: bool = True,
):
    """Simulation i on tasks[scenario[i]] (scenario None: every simulation on tasks[0]).

    noise: one table (`Task.noise_shape`) per task, or None for each task's evaluation stream.
    replay: with `record`, the state after each step as well (`feet.REPLAY_FIELDS`, for the
        loading traces): on the built-in model 120 of the 140 numbers recorded a simulation a
        step, so a caller that reads only q, ctrl and tau leaves it out.
    """
    worlds = loops_differ(tasks)
    if noise is None and worlds:  # uncertain worlds, each its own noise
        noise = [t.noise() for t in tasks]
    elif noise is None:
        # The tasks of one batch share their [loop] and horizon: one table serves them all.
        noise = [tasks[0].noise()] * len(tasks)
    noise = [np.asarray(n, float) for n in noise]
    for t, table in zip(tasks, noise, strict=True):
        # A table of another stream has the evaluation stream's shape; none where it has none.
        expected = t.noise_shape
        if table.shape != expected:
            raise ValueError(f"noise must be {expected} for this task, got {table.shape}")
    if _use_native(tasks, native_loop):
        return _run_native(tasks, scenario, gains, nthread, record, noise, replay)
    if worlds:
        raise ScenarioError(NEEDS_NATIVE)
    return _run_numpy(tasks, scenario, gains, nthread, record, noise, replay)


def _which(scenario, n: int) -> np.ndarray:
    return np.zeros(n, dtype=int) if scenario is None else np.asarray(scenario, dtype=int)


def split_noise(task: Task, noise):
    """(angle's, velocity's) noise of a table of `task.noise_shape` (`Task.noise`); each None
    where the table has none (the angle's where only the velocity is noisy: zeros added)."""
    if noise is None or not np.shape(noise)[-2]:
        return None, None
    if not task.velocity_noise_on:
        return noise, None
    return noise[..., :6], noise[..., 6:]


def native_loop_of(task: Task, noise: np.ndarray | None = None) -> native.Loop:
    """The task's six joints, limits, reference, filter and loop, as the native loop reads them;
    `noise` (`Task.noise_shape`), None for none."""
    adr, loop = task.adr, task.loop
    angle, velocity = split_noise(task, noise)
    law = task.control.pid_law
    return native.Loop(
        qpos=adr.qpos,
        actuator=adr.actuator,
        limit=adr.torque_limit,
        qref=task.qref,
        dt=task.dt,
        derivative_tau=task.control.derivative_tau,
        max_error=task.control.max_error,
        control_every=loop.control_every,
        delay=loop.delay_periods,
        resolution=loop.resolution,
        torque_rate_limit=loop.torque_rate_limit,
        noise=angle,
        **native_law_fields(law),
        # The velocity form's: the joints' dofs, the reference's velocity and the velocity's noise.
        **(
            {"qvel": adr.qvel, "vref": task.velocity_reference, "velocity_noise": velocity}
            if law.velocity
            else {}
        ),
    )


def native_law_fields(law: pid.Law) -> dict:
    """The native Loop's law fields of `law` (`exojax.core.pid_kernel.Loop`)."""
    return {
        "law": law.name,
        "antiwindup": law.antiwindup_code,
        "tracking_time_constant": law.tracking_time_constant,
        "i_min": law.i_clamp_min,
        "i_max": law.i_clamp_max,
        "u_clamp_min": law.u_clamp_min,
        "u_clamp_max": law.u_clamp_max,
        "error_deadband": law.error_deadband,
        "velocity": law.velocity,
    }


def _score(task: Task, itae, effort, at_limit, diverged, groups: int):
    """The objective per group, times the limit factor of its steps at the torque limit where
    `[control] max_limit_fraction` sets a floor; +inf where diverged."""
    score = metrics.per_group(
        metrics.objective(itae, effort, task.control.weight_of_effort), groups
    )
    score = metrics.limited(score, at_limit, task.steps, task.control.max_limit_fraction)
    return np.where(diverged[:, None], np.inf, score)


def _run_native(tasks, scenario, gains, nthread: int, record: bool, noise, replay: bool = True):
    gains = np.asarray(gains, dtype=float)
    fields = ("qpos", "ctrl", "actuator_force") if record else ()
    # The state after each step, for the loading traces' replay (`feet.replay`).
    replay = record and replay
    fields += tuple(f for f in feet.REPLAY_FIELDS if f not in fields) if replay else ()
    # The joints' velocities ("dq"), where the replay records them anyway or the law reads them.
    with_dq = record and ("qvel" in fields or tasks[0].control.pid_law.velocity)
    fields += ("qvel",) if with_dq and "qvel" not in fields else ()
    per_act = pid.per_actuator(gains)
    if scenario is None:
        (task,) = tasks
        out = native.run(
            task.mj_model,
            native_loop_of(task, noise[0]),
            per_act,
            task.qpos0,
            task.qvel0,
            task.steps,
            nthread,
            fields,
        )
    else:
        task = tasks[0]
        out = native.run(
            [t.mj_model for t in tasks],
            [native_loop_of(t, table) for t, table in zip(tasks, noise, strict=True)],
            per_act,
            np.stack([t.qpos0 for t in tasks]),
            np.stack([t.qvel0 for t in tasks]),
            task.steps,
            nthread,
            fields,
            scenario=scenario,
        )
    # The tasks of one batch share their control config, so their objective.
    score = _score(task, out.itae, out.effort, out.at_limit, out.diverged, gains.shape[-2])
    rec = None
    if record:
        adr, qpos = tasks[0].adr, out.records["qpos"]
        qpos0 = np.stack([t.qpos0 for t in tasks])[_which(scenario, len(gains))]
        # Recorded after each step; sample k is the state before step k.
        q = np.concatenate([qpos0[:, None], qpos[:, :-1]], 1)
        rec = {
            "q": q[..., adr.qpos].swapaxes(0, 1),
            "ctrl": out.records["ctrl"][..., adr.actuator].swapaxes(0, 1),
            "tau": out.records["actuator_force"][..., adr.actuator].swapaxes(0, 1),
            "effort": out.effort,
            "at_limit": out.at_limit,
        }
        if with_dq:
            qvel0 = np.stack([t.qvel0 for t in tasks])[_which(scenario, len(gains))]
            dq = np.concatenate([qvel0[:, None], out.records["qvel"][:, :-1]], 1)
            rec["dq"] = dq[..., adr.qvel].swapaxes(0, 1)
        if replay:
            rec["replay"] = {f: out.records[f].swapaxes(0, 1) for f in feet.REPLAY_FIELDS}
    return score, rec


def _run_numpy(tasks, scenario, gains, nthread: int, record: bool, noise, replay: bool = True):
    gains = np.asarray(gains, dtype=float)
    n = len(gains)
    which = _which(scenario, n)
    task = tasks[0]  # what the tasks share: addresses, step, horizon, control, loop
    adr, dt, control, loop = task.adr, task.dt, task.control, task.loop
    control_dt = task.control_dt
    law = control.pid_law
    rate_step = loop.torque_rate_limit * control_dt
    sims = batch.Batch(task.mj_model, nsim=n, nthread=nthread)
    if any(t.mj_model is not task.mj_model for t in tasks):
        sims.set_models([tasks[s].mj_model for s in which])
    qpos, qvel, ctrl, act = (sims.bind(f) for f in ("qpos", "qvel", "ctrl", "act"))
    force = sims.bind("actuator_force") if record else None
    niter = sims.bind("solver_niter") if record else None
    qpos[:] = np.stack([t.qpos0 for t in tasks])[which]
    qvel[:] = np.stack([t.qvel0 for t in tasks])[which]
    act[:] = 0.0
    qref = np.stack([t.qref for t in tasks])  # (S, T, 6); simulation i reads row which[i]
    # The velocity form's reference velocity, (S, T, 6) as qref.
    vref = np.stack([t.velocity_reference for t in tasks]) if law.velocity else None
    limit = np.stack([t.adr.torque_limit for t in tasks])[which]  # (n, 6)
    per_act = pid.per_actuator(gains)
    error = qref[which, 0] - qpos[:, adr.qpos]
    hold = pid.hold_init(error.shape, loop.delay_periods)
    itae, effort, at_limit = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6))
    # (S, updates, 6) of the angle, and of the velocity where noisy; simulation i reads row
    # which[i].
    angle_noise, velocity_noise = split_noise(task, np.stack(noise))
    abs_prev, t_prev = np.abs(error), 0.0
    diverged = np.zeros(n, dtype=bool)
    warnings = sims.warning[..., 1]  # (n, mjNWARNING) counts, live
    warned_before = warnings.sum(axis=-1)
    rec = {k: np.zeros((task.steps, n, 6)) for k in ("q", "dq", "ctrl", "tau")} if record else None
    replayed = {}
    if record:
        rec["solver_niter"] = np.zeros((task.steps, n), dtype=int)
    if record and replay:
        # The state after each step, for the loading traces' replay (`feet.replay`).
        replayed = {f: sims.bind(f) for f in feet.REPLAY_FIELDS}
        rec["replay"] = {f: np.zeros((task.steps, *v.shape)) for f, v in replayed.items()}
    # The step each simulation stopped at (steps: none did), for the replay's records.
    stopped_at = np.full(n, task.steps)
    with np.errstate(invalid="ignore", over="ignore"):
        for k in range(task.steps):
            # As the native loop: a simulation the rule marks takes that step with the law's
            # command and stops at the next.
            stopped_at[diverged & (stopped_at == task.steps)] = k
            alive = np.flatnonzero(~diverged)
            t = k * dt
            q = qpos[:, adr.qpos]
            error = qref[which, k] - q
            abs_e = np.abs(error)
            itae += metrics.itae_increment(t_prev, abs_prev, t, abs_e, dt)
            abs_prev, t_prev = abs_e, t
            if k % loop.control_every == 0:  # a controller update; else the command is held
                m = k // loop.control_every
                measured = qref[which, k] - pid.measure(
                    q, None if angle_noise is None else angle_noise[which, m], loop.resolution
                )
                error_dot = None
                if law.velocity:
                    error_dot = vref[which, k] - pid.measure_velocity(
                        qvel[:, adr.qvel],
                        None if velocity_noise is None else velocity_noise[which, m],
                    )
                if k == 0:
                    state = pid.init_law(law, measured)
                u, state = pid.update(
                    law, state, measured, per_act, limit, control_dt, error_dot=error_dot
                )
                bad = ~np.isfinite(u)
                diverged |= bad.any(-1)
                u, hold = pid.actuate(hold, np.where(bad, 0.0, u), loop.delay_periods, rate_step)
            diverged |= ~(abs_e <= control.max_error).all(-1)
            u = hold.held
            effort += metrics.effort_increment(u, limit, dt)
            at_limit += metrics.at_limit(u, limit)
            ctrl[:, adr.actuator] = u
            if record:
                rec["q"][k], rec["dq"][k], rec["ctrl"][k] = q, qvel[:, adr.qvel], u
            try:
                # A diverged simulation is out of the running: stepping it costs time for nothing.
                sims.step(None if len(alive) == n else alive)
            except batch.SimulationError as err:
                diverged[err.ids] = True
            diverged |= warnings.sum(axis=-1) > warned_before
            if record:
                rec["tau"][k] = force[:, adr.actuator]
                rec["solver_niter"][k] = niter.max(axis=-1)  # the slowest island
                for f, v in replayed.items():
                    rec["replay"][f][k] = v
    if record:
        rec["effort"], rec["at_limit"] = effort, at_limit
        # From its stop on, a simulation's command reads NaN, as the native loop's callback
        # writes it: the replay ends its loading traces there on both loops.
        for i in np.flatnonzero(stopped_at < task.steps):
            rec["replay"]["ctrl"][stopped_at[i] :, i] = np.nan
    return _score(task, itae, effort, at_limit, diverged, gains.shape[-2]), rec


def evaluate(
    task: Task,
    gains: np.ndarray,
    nthread: int = 0,
    native_loop: bool | None = None,
    noise: np.ndarray | None = None,
) -> np.ndarray:
    """ITAE (the objective: plus the weighted effort where it counts it) per particle and gain
    group (joint kind or joint).

    Args:
        task: the prepared task.
        gains: (P, K, 3) particle x gain group x (Kp, Ki, Kd): K = 3 joint kinds (hip, knee,
            ankle; left and right share them) or K = 6 joints (`exojax.JOINT_NAMES` order).
        nthread: threads for the batch; 0 takes every core.
        native_loop: True for the native loop, False for the NumPy loop, None for the native
            one where it loads.
        noise: (control_updates, 6) rad, the measurement noise (`task.noise(stream)`); None
            reads the evaluation stream (nothing where the loop has no noise).

    Returns:
        (P, K) ITAE per group (for K = 3 left and right summed); +inf where the particle
        diverged.
    """
    tables = None if noise is None else [noise]
    return _run((task,), None, gains, nthread, False, native_loop, tables)[0]


def evaluate_batch(
    tasks,
    scenario: np.ndarray,
    gains: np.ndarray,
    nthread: int = 0,
    native_loop=None,
    noise=None,
) -> np.ndarray:
    """ITAE (n, K) of n simulations in one batch, simulation i on tasks[scenario[i]].

    Each runs its own task's compiled model (`Batch.set_models`), reference, initial state and
    torque limits; `evaluate`'s law, loop choice and divergence rule, for every simulation.

    Args:
        tasks: S tasks of one structure, step, horizon and control config (`scenarios.stack`
            checks them).
        scenario: (n,) int, the task each simulation runs.
        gains: (n, K, 3) as for `evaluate`.
        nthread: threads for the batch; 0 takes every core.
        native_loop: as for `evaluate`.
        noise: one table (control_updates, 6) per task (`task.noise(stream)`), or None for each
            task's evaluation stream.

    Returns:
        (n, K) ITAE per simulation and group; +inf where it diverged.

    Raises:
        ValueError: tasks that differ in what one batch shares, or a scenario index out of range.
    """
    tasks = tuple(tasks)
    scenario = np.asarray(scenario, dtype=int)
    first = tasks[0]
    for t in tasks[1:]:
        same = (
            t.steps == first.steps
            and t.dt == first.dt
            and t.control == first.control
            and same_loop_but_world(t.loop, first.loop)
            and np.array_equal(t.adr.qpos, first.adr.qpos)
            and np.array_equal(t.adr.actuator, first.adr.actuator)
        )
        if not same:
            raise ValueError(
                "tasks of one batch share their horizon, step, control, loop and joint addresses"
            )
    if scenario.shape != (len(gains),) or (
        len(scenario) and not 0 <= scenario.min() <= scenario.max() < len(tasks)
    ):
        raise ValueError(f"scenario must be ({len(gains)},) indices below {len(tasks)}")
    return _run(tasks, scenario, gains, nthread, False, native_loop, noise)[0]


def record_batch(
    tasks, scenario: np.ndarray, gains: np.ndarray, nthread: int = 0, replay: bool = True
) -> tuple:
    """`evaluate_batch`'s score (n, K) and every simulation's records, on the evaluation noise
    stream: q, ctrl and tau (T, n, 6) and the effort (n, 6) (`traces`' fields, batched).

    replay: with them the state after each step ("replay": field -> (T, n, ...), what the
    loading traces replay); False leaves it out (20 numbers a simulation a step instead of 140
    on the built-in model; the call's peak memory about 8 times less) for a caller that reads
    only q, ctrl and tau (certify's worlds)."""
    tasks = tuple(tasks)
    return _run(tasks, np.asarray(scenario, dtype=int), gains, nthread, True, replay=replay)


def solver_iterations(task: Task, gains: np.ndarray) -> np.ndarray:
    """(T, P) Newton iterations each simulation's constraint solve took at each step."""
    return _run_numpy((task,), None, gains, 0, True, [task.noise()])[1]["solver_niter"]


def traces(task: Task, gains: np.ndarray, native_loop: bool | None = None) -> dict:
    """Full traces of one gain set (K, 3): t (T,), qref q ctrl tau (T, 6), the score (K,) as
    `evaluate` gives it ("itae") and the effort per joint (6,), on the evaluation noise stream.

    `ctrl` is what was written to data.ctrl before each step: replayed, it reproduces `q`.
    With them, the loading traces (`feet.replay`): each foot's vertical force, the support's,
    each foot geom's height and x.
    """
    score, rec = _run((task,), None, np.asarray(gains)[None], 1, True, native_loop)
    return {
        **loading_traces(task, {f: v[:, 0] for f, v in rec["replay"].items()}),
        "t": task.times,
        "qref": task.qref.copy(),
        "q": rec["q"][:, 0],
        # The joints' velocities at each sample (rad/s), what the velocity form measures.
        "dq": rec["dq"][:, 0],
        "vref": task.velocity_reference.copy(),
        "ctrl": rec["ctrl"][:, 0],
        "tau": rec["tau"][:, 0],
        "itae": score[0],
        "effort": rec["effort"][0],
        "qpos0": task.qpos0.copy(),
        "qvel0": task.qvel0.copy(),
    }


def loading_traces(task: Task, records: dict) -> dict:
    """`feet.replay` of one simulation's records (field -> (T, ...)), from the task's start."""
    m = task.mj_model
    initial = {
        "qpos": task.qpos0,
        "qvel": task.qvel0,
        "act": np.zeros(m.na),
        "qacc_warmstart": np.zeros(m.nv),
    }
    return feet.replay(m, task.adr, records, initial, task.steps)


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
