"""The C engine's closed loop in native code: the PID law and the ITAE sum inside every mj_step.

`mujoco.batch.Batch.rollout` runs a whole horizon in C on every thread; MuJoCo calls its control
callback (`mjcb_control`) inside each `mj_step`, between the velocity and the actuation stages,
with the state the step starts from. This module installs a callback compiled by numba's `@cfunc`
that runs exojax's law there, so one call steps every simulation through the horizon with no
Python between steps:

- the same law as `exojax.core.pid` (derivative filter, saturation, conditional-integration
  anti-windup; or control_toolbox's Pid where `[control] law = "ros2"`), in float64 and in
  the same order of operations, so that its ITAE equals the NumPy loop's to rounding (the
  parity test holds it to 1e-9 relative);
- the same loop around the law (`exojax.core.loop`: the controller's rate with the command
  held between updates, the delay line, the encoder's noise and counts, the torque-rate limit;
  `pid.measure` and `pid.actuate`), the noise read from the table, row n at update n;
- the same trapezoidal ITAE as `exojax.core.metrics.itae_increment`, sample k at t = k dt, on the
  true angle, the same effort sum as `exojax.core.metrics.effort_increment`, and the steps
  whose command sat at the torque limit (`exojax.core.metrics.at_limit`);
- the divergence rule: a non-finite command or |e| above the limit marks the simulation; at
  its next step the callback writes NaN into its ctrl, so MuJoCo raises its bad-control warning
  and the rollout stops that simulation (`Batch.rollout` stops a simulation whose warning
  counters rise); every rise of the warning counters, this one or the engine's own, scores +inf
  (the warnings are counted, not printed, during the call).

Why this route: the callback is the only place inside `mj_step` where exojax's own law can run
on MuJoCo's threads. MuJoCo's `<pid>` actuator has another law (derivative on velocity, a clamp
on the integral) that MJX would then have to run too. A callback written in C needs a compiler on
the machine, and a Python function behind ctypes would take the GIL at every step of every
thread; numba and llvmlite come as wheels from pip and compile the law where it runs.

State and tables. Each simulation's gains and PID/ITAE state live in its `mjData.userdata`
(`USERDATA_SIZE` numbers, reserved by `model.compile_spec` in every model exojax builds), which
`mujoco.batch` saves and loads with the rest of the simulation's state. The read-only table (the
joints' addresses, torque limits, the reference (R, j)) is one float64 array shared by the
threads; each simulation's userdata holds its address (an integer below 2^53, exact in a
float64). `mjcb_control` is process-global: it is installed for the call and the previous one
restored after, and the callback leaves any mjData without exojax's marker in its userdata alone.

Struct offsets. The callback reads `d->qpos`, `d->qvel`, `d->ctrl` and `d->userdata` from the
mjData it is given. Their offsets in the struct are found at run time, not written down: each
member is where the struct's words (from `MjData._address`) hold its array's address followed by
the next member's, exactly once, in the header's order, at the same offsets for two models of
different sizes (qvel is the word after qpos, which the qpos pair itself matched); then the
compiled loop runs on a probe model and must match the NumPy law bit for bit, on the ideal loop,
on one with every part of the loop around the law switched on, and on the ros2 law's velocity
form (the velocity read through `d->qvel`).
The callback that bakes the offsets in is compiled once a process (about half a second); the
loop body it calls (`exojax.core.pid_kernel`) is compiled once and cached on disk by numba. A
`Batch` used from several Python threads at once would race on the global callback: one call
at a time.

If numba is missing or any of this fails, `available()` says so in one line on stderr (once) and
the callers run the NumPy loop instead. `EXOJAX_NATIVE=0` in the environment turns the native
loop off on purpose (no warning).
"""

from __future__ import annotations

import functools
import logging
import os
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import batch

from exojax.core import pid_kernel as kernel
from exojax.core.pid_kernel import (  # noqa: F401 (the layout, for compile_spec and the tests)
    MAX_JOINTS,
    USERDATA_SIZE,
    Loop,
    mjdata_offsets,
)

_logger = logging.getLogger(__name__)


class Result(NamedTuple):
    """What `run` returns for a batch of n simulations of j joints."""

    itae: np.ndarray  # (n, j) ITAE per simulation and joint
    effort: np.ndarray  # (n, j) integral of (u / u_max)^2 dt per simulation and joint
    at_limit: np.ndarray  # (n, j) steps whose command sat at the torque limit (metrics.at_limit)
    diverged: np.ndarray  # (n,) bool: the divergence rule fired, the engine warned or failed
    records: dict  # field -> (n, T, ...) recorded after each step (`Batch.rollout`'s)


def _probe_loops(dt: float):
    """The probe's loops: the ideal one, and one with every part of the loop around the law."""
    ideal = Loop(
        qpos=np.array([0, 1]),
        actuator=np.array([0, 1]),
        limit=np.array([3.0, 1.0]),
        qref=np.array([[0.3, -0.2]]),
        dt=dt,
        derivative_tau=0.02,
        max_error=np.inf,
    )
    noise = np.random.default_rng(0).normal(0.0, 0.01, (10, 2))
    robot = ideal._replace(
        control_every=2, delay=2, resolution=2 * np.pi / 4096, torque_rate_limit=40.0, noise=noise
    )
    # control_toolbox's law, back-calculating with an i_term clamp and a tighter u_clamp (the
    # probe's gains saturate it), then conditionally integrating on the robot's loop.
    ros2 = ideal._replace(law="ros2", antiwindup=2, i_min=-0.5, i_max=0.5, u_clamp_max=2.0)
    ros2_robot = robot._replace(law="ros2", antiwindup=1, u_clamp_min=-0.8)
    # The velocity form: the dofs' velocities against a reference velocity, with their noise.
    vnoise = np.random.default_rng(1).normal(0.0, 0.05, (10, 2))
    velocity = ros2_robot._replace(
        velocity=True, qvel=np.array([0, 1]), vref=np.array([[0.4, -0.1]]), velocity_noise=vnoise
    )
    return ideal, robot, ros2, ros2_robot, velocity


def law_of(loop: Loop):
    """The `exojax.core.pid.Law` a native Loop runs (its NumPy statement's parameters)."""
    from exojax.core import pid  # noqa: PLC0415 (native's import stays free of the array law)

    return pid.Law(
        name=loop.law,
        derivative_tau=loop.derivative_tau,
        antiwindup=pid.ANTIWINDUP[loop.antiwindup],
        tracking_time_constant=loop.tracking_time_constant,
        i_clamp_min=loop.i_min,
        i_clamp_max=loop.i_max,
        u_clamp_min=loop.u_clamp_min,
        u_clamp_max=loop.u_clamp_max,
        error_deadband=loop.error_deadband,
        velocity=loop.velocity,
    )


def _reference_step(loop: Loop, k: int, q, qvel, gains, memory: dict):
    """Step k of `loop` by exojax.core.pid, the law's NumPy statement: the command at the motor."""
    from exojax.core import metrics, pid  # noqa: PLC0415

    error = loop.qref[0] - q
    if k == 0:
        memory.update(
            itae=np.zeros(len(q)),
            effort=np.zeros(len(q)),
            at_limit=np.zeros(len(q)),
            abs_prev=np.abs(error),
        )
        memory["hold"] = pid.hold_init(q.shape, loop.delay)
    t, t_prev = k * loop.dt, max(k - 1, 0) * loop.dt
    memory["itae"] += metrics.itae_increment(t_prev, memory["abs_prev"], t, np.abs(error), loop.dt)
    memory["abs_prev"] = np.abs(error)
    if k % loop.control_every == 0:
        m = k // loop.control_every
        noise = None if loop.noise is None else loop.noise[m]
        measured = loop.qref[0] - pid.measure(q, noise, loop.resolution)
        law = law_of(loop)
        error_dot = None
        if law.velocity:
            vnoise = None if loop.velocity_noise is None else loop.velocity_noise[m]
            error_dot = loop.vref[0] - pid.measure_velocity(qvel[loop.qvel], vnoise)
        if k == 0:
            memory["pid"] = pid.init_law(law, measured)
        control_dt = loop.control_every * loop.dt
        u, memory["pid"] = pid.update(
            law, memory["pid"], measured, gains, loop.limit, control_dt, error_dot=error_dot
        )
        rate_step = loop.torque_rate_limit * control_dt
        _, memory["hold"] = pid.actuate(memory["hold"], u, loop.delay, rate_step)
    held = memory["hold"].held
    memory["effort"] += metrics.effort_increment(held, loop.limit, loop.dt)
    memory["at_limit"] += metrics.at_limit(held, loop.limit)
    return held


def _probe(callback) -> None:
    """Run the callback on the probe model against the NumPy law; raise if they differ."""
    m = mujoco.MjModel.from_xml_string(kernel.PROBE_XML.format(size=USERDATA_SIZE))
    three = np.array([[40.0, 5.0, 2.0], [3.0, 1.0, 0.5]])
    # Each joint's own filter Tf (the fourth column), on the ideal loop and the robot's.
    four = np.concatenate([three, [[0.004], [0.03]]], axis=1)
    loops = _probe_loops(m.opt.timestep)
    for loop, gains in [*((lp, three) for lp in loops), (loops[0], four), (loops[1], four)]:
        table = kernel.table(loop)
        d = mujoco.MjData(m)
        kernel.init_userdata(d.userdata[None], table, gains[None])
        memory: dict = {}
        previous = mujoco.get_mjcb_control()
        mujoco.set_mjcb_control(callback)
        try:
            for k in range(20):
                u = _reference_step(loop, k, d.qpos[loop.qpos].copy(), d.qvel.copy(), gains, memory)
                mujoco.mj_step(m, d)
                if not np.array_equal(d.ctrl, u):
                    raise RuntimeError(f"native control {d.ctrl} != the NumPy law's {u} at {k}")
        finally:
            mujoco.set_mjcb_control(previous)
        slots = (("itae", kernel.ITAE), ("effort", kernel.EFFORT))
        for name, slot in (*slots, ("at_limit", kernel.AT_LIMIT_STEPS)):
            if not np.array_equal(d.userdata[slot : slot + 2], memory[name]):
                raise RuntimeError(f"native {name} differs from the NumPy sum on the probe")


@functools.cache
def available() -> bool:
    """Whether the native loop runs here; if it cannot, says why in one line on stderr, once."""
    if os.environ.get("EXOJAX_NATIVE", "1") == "0":
        return False
    try:
        _probe(kernel.callbacks()[0].ctypes)
    except Exception as err:  # noqa: BLE001 (any failure means: run the NumPy loop)
        _logger.warning(
            "exojax: the native C-engine loop is unavailable (%s: %s); running the NumPy loop",
            type(err).__name__,
            str(err).splitlines()[0] if str(err) else "",
        )
        return False
    return True


def supports(mj_model: mujoco.MjModel) -> bool:
    """Whether `mj_model` can run the native loop: room in userdata, and one control call a step
    (RK4 calls the callback four times a step; disabled actuation never calls it)."""
    return (
        mj_model.nuserdata >= USERDATA_SIZE
        and mj_model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4
        and not mj_model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ACTUATION
    )


def _templates(mj_model: mujoco.MjModel, fields):
    """(field, an array of its shape and dtype) for mjData fields; an int count is int32."""
    data = mujoco.MjData(mj_model) if fields else None
    for f in fields:
        value = getattr(data, f)
        yield f, (np.zeros((), np.int32) if isinstance(value, int) else np.asarray(value))


@functools.lru_cache(maxsize=8)
def _batch(
    models: tuple[mujoco.MjModel, ...], scenario: tuple[int, ...] | None, n: int, nthread: int
) -> batch.Batch:
    """A batch kept for the calls that follow: making one starts its threads, which on a
    many-core host costs as much as a whole rollout of a tune's iteration (benchmarks/RESULTS.md,
    change 11). With several models, simulation i runs on models[scenario[i]] (`set_models`,
    once: the batch keeps them)."""
    sims = batch.Batch(models[0], nsim=n, nthread=nthread)
    if scenario is not None:
        sims.set_models([models[s] for s in scenario])
    return sims


def _per_scenario(mj_model, loop, qpos0, qvel0, scenario, n: int):
    """(models, loops, qpos0 (S, nq), qvel0 (S, nv), scenario (n,)) of `run`'s two forms."""
    if scenario is None:
        return (mj_model,), (loop,), np.asarray(qpos0)[None], np.asarray(qvel0)[None], None
    models, loops = tuple(mj_model), tuple(loop)
    scenario = np.asarray(scenario, dtype=int)
    qpos0, qvel0 = np.asarray(qpos0, dtype=float), np.asarray(qvel0, dtype=float)
    if not len(models) == len(loops) == len(qpos0) == len(qvel0):
        raise ValueError(
            f"one model, loop, qpos0 and qvel0 per scenario: got {len(models)}, {len(loops)}, "
            f"{len(qpos0)} and {len(qvel0)}"
        )
    if scenario.shape != (n,) or (n and not 0 <= scenario.min() <= scenario.max() < len(models)):
        raise ValueError(f"scenario must be ({n},) indices below {len(models)}")
    if any(len(lp.qpos) != len(loops[0].qpos) for lp in loops):
        raise ValueError("every scenario's loop must have the same joints count")
    return models, loops, qpos0, qvel0, scenario


def _rollout_each(sims, steps, record, out, failed, warnings_before) -> None:
    """Each simulation through its own `steps` (n,), in segments between successive lengths.

    A simulation that reaches its length is left out of the segments after it, so that its
    state, userdata and warning counters stay as its own length leaves them: `run`'s checks
    then read what a call of that length alone would have. Stepping a batch's simulation in two
    calls is stepping it in one: `rollout` sets nothing between calls when given no control.
    A simulation that fails, or whose warning counters rise, stops there as in one rollout;
    past its end, its records repeat its last (`Batch.rollout`'s rule for a stopped one).

    Args:
        sims: the batch, reset and loaded.
        steps: (n,) each simulation's length.
        record: the fields recorded after each step.
        out: field -> (n, max(steps), ...), filled in.
        failed: (n,) bool, set where a simulation failed.
        warnings_before: (n,) the warning counts at the start.
    """
    done, stopped = 0, np.zeros(len(steps), dtype=bool)
    reached = np.zeros(len(steps), dtype=int)  # each simulation's records written so far
    for end in np.unique(steps[steps > 0]):
        active = np.flatnonzero((steps >= end) & ~stopped)
        if not len(active):
            continue
        part = {
            f: np.zeros((len(active), end - done, *v.shape[2:]), v.dtype) for f, v in out.items()
        }
        try:
            sims.rollout(int(end - done), control=None, record=record, ids=active, out=part)
        except batch.SimulationError as err:
            failed[err.ids] = True
        for f, v in part.items():
            out[f][active, done:end] = v
        reached[active] = end
        stopped |= failed | (sims.warning[..., 1].sum(axis=-1) > warnings_before)
        done = int(end)
    for v in out.values():
        for i in np.flatnonzero((reached > 0) & (reached < v.shape[1])):
            v[i, reached[i] :] = v[i, reached[i] - 1]


def run(
    mj_model: mujoco.MjModel,
    loop: Loop,
    gains: np.ndarray,
    qpos0: np.ndarray,
    qvel0: np.ndarray,
    steps: int | np.ndarray,
    nthread: int = 0,
    record: tuple[str, ...] = (),
    scenario: np.ndarray | None = None,
) -> Result:
    """Every simulation through the whole horizon in one native call.

    With `scenario`, the simulations run S scenarios at once: `mj_model`, `loop`, `qpos0` and
    `qvel0` then hold one entry per scenario, and simulation i runs on scenario[i]'s model
    (`Batch.set_models`), loop table, initial state.

    Args:
        mj_model: a model that `supports` the loop (compiled through `model.compile_spec`); with
            `scenario`, a sequence of S such models of one layout (the same sizes).
        loop: the joints, limits, reference and filter of the law; with `scenario`, S of them,
            of the same joint count.
        gains: (n, j, 3) Kp, Ki, Kd per simulation and joint; (n, j, 4) with each joint's
            filter Tf, s (`exojax.core.pid.filter_tau`).
        qpos0: (nq,) initial positions; velocities qvel0 (nv,); activations and controls 0.
            With `scenario`, (S, nq) and (S, nv).
        steps: physics steps, each with one control step before it; or (n,) ints, each
            simulation's own (`_rollout_each`): it then ends where a call of its length alone
            would, and its records past its length repeat its last.
        nthread: threads for the batch; 0 takes every core.
        record: mjData fields to record after each step (e.g. "qpos", "ctrl").
        scenario: (n,) int, the scenario each simulation runs; None: one model for all.

    Returns:
        Result: ITAE (n, j) of the samples t_k = k dt, k < steps; the effort (n, j); the steps
        at the torque limit (n, j); which diverged; the records, (n, max(steps), ...).

    Raises:
        ValueError: gains are not (n, j, 3) or (n, j, 4), the per-scenario arguments disagree
            in number, or steps are neither one count nor one a simulation.
        RuntimeError: the native loop is unavailable (check `available()` first).
    """
    gains = np.asarray(gains, dtype=float)
    n = len(gains)
    models, loops, qpos0, qvel0, scenario = _per_scenario(mj_model, loop, qpos0, qvel0, scenario, n)
    j = len(loops[0].qpos)
    if gains.ndim != 3 or gains.shape[1:] not in ((j, 3), (j, 4)):
        raise ValueError(f"gains must be (n, {j}, 3) or (n, {j}, 4), got {gains.shape}")
    steps = np.asarray(steps, dtype=int)
    if steps.shape not in ((), (n,)) or (steps < 0).any():
        raise ValueError(f"steps must be one count or ({n},) counts, none negative")
    each = np.broadcast_to(steps, (n,))
    horizon = int(steps.max()) if steps.size else 0
    # Kept alive here: every simulation's userdata points at its scenario's table.
    tables = [kernel.table(lp) for lp in loops]
    control, quiet = kernel.callbacks()
    # One model object for every scenario (runs of one subject) needs no per-simulation models.
    several = any(m is not models[0] for m in models)
    key = (models, tuple(scenario.tolist())) if several else (models[:1], None)
    sims = _batch(*key, n, nthread)
    # As new: a reset batch is a fresh one (warm starts and warning counters included).
    sims.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
    which = np.zeros(n, dtype=int) if scenario is None else scenario
    sims.bind("qpos")[:] = qpos0[which]
    sims.bind("qvel")[:] = qvel0[which]
    sims.bind("act")[:] = 0.0
    sims.bind("ctrl")[:] = 0.0
    userdata = sims.bind("userdata")
    per_sim = tables[0] if len(tables) == 1 else [tables[s] for s in which]
    kernel.init_userdata(userdata, per_sim, gains)
    warnings_before = sims.warning[..., 1].sum(axis=-1)
    # Given to the rollout, so that a failing simulation leaves the others' records.
    out = {f: np.zeros((n, horizon, *v.shape), v.dtype) for f, v in _templates(models[0], record)}
    failed = np.zeros(n, dtype=bool)
    previous = mujoco.get_mjcb_control(), mujoco.get_mju_user_warning()
    mujoco.set_mjcb_control(control.ctypes)
    # A diverging particle is an expected outcome of a swarm: its warnings are counted (and score
    # +inf), not printed or logged to MUJOCO_LOG.TXT, one a simulation.
    mujoco.set_mju_user_warning(quiet.ctypes)
    try:
        if steps.ndim == 0 or (each == horizon).all():
            try:
                sims.rollout(horizon, control=None, record=record, out=out)
            except batch.SimulationError as err:
                failed[err.ids] = True
        else:
            _rollout_each(sims, each, record, out, failed, warnings_before)
    finally:
        mujoco.set_mjcb_control(previous[0])
        mujoco.set_mju_user_warning(previous[1])
    diverged = (
        failed
        | (userdata[:, kernel.DIVERGED] != 0)
        | (userdata[:, kernel.MARKER] != kernel.MARKER_VALUE)
    )
    diverged |= sims.warning[..., 1].sum(axis=-1) > warnings_before
    diverged |= userdata[:, kernel.STEP] != each
    return Result(
        itae=userdata[:, kernel.ITAE : kernel.ITAE + j].copy(),
        effort=userdata[:, kernel.EFFORT : kernel.EFFORT + j].copy(),
        at_limit=userdata[:, kernel.AT_LIMIT_STEPS : kernel.AT_LIMIT_STEPS + j].copy(),
        diverged=diverged,
        records=out,
    )
