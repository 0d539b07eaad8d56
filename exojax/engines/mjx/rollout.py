"""The rollout on MuJoCo MJX: `jax.jit(jax.vmap(...))` over particles around a `lax.scan` over time.

Same contract, same PID law (`exojax.core.pid` with `jax.numpy`) and same ITAE accumulation as the
C-engine rollout; only the physics engine differs, which is what the parity test measures.
"""

from __future__ import annotations

import contextlib
import io
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from exojax.body.task import Task
from exojax.core import metrics, pid
from exojax.engines.names import MJX_IMPLS

with contextlib.redirect_stdout(io.StringIO()):
    # Without warp-lang installed, MJX prints an import notice to stdout; it is harmless noise
    # for exojax, which uses MJX's JAX implementation unless asked for the warp one.
    from mujoco import mjx


class Device(NamedTuple):
    """The task's arrays on the accelerator (a pytree: passed to jit, never closed over)."""

    mjx_model: mjx.Model
    data0: mjx.Data
    qref: jax.Array  # (T, 6)
    limit: jax.Array  # (6,)
    # The measurement noise (`Task.noise_shape`: (control_updates, 6) rad, the angle's, then the
    # velocity's rad/s where it is noisy; (0, 6) without noise). An argument, not a constant: a
    # tune replaces it every iteration (`with_noise`) with no new program.
    noise: jax.Array
    # (T, 6) rad/s, the reference's velocity, where the law reads it (the ros2 law's velocity
    # form); (0, 6) else, so that the other laws' programs read nothing new.
    vref: jax.Array


def with_noise(device: Device, noise) -> Device:
    """`device` with another noise table of the same shape (`Task.noise(stream)`)."""
    noise = jnp.asarray(noise, dtype=device.noise.dtype)
    if noise.shape != device.noise.shape:
        raise ValueError(f"noise must be {device.noise.shape}, got {noise.shape}")
    return device._replace(noise=noise)


def contacts_per_world(mj_model) -> int:
    """The most contacts one simulation of `mj_model` can have at once.

    MuJoCo Warp allocates its contact buffer once for all simulations of a batch and drops
    contacts beyond it, so this bound must hold exactly, not on average. It does for models whose
    collisions are all explicit pairs of a sphere with a plane (one contact each), as here.
    """
    dynamic = (mj_model.geom_contype != 0) | (mj_model.geom_conaffinity != 0)
    sphere, plane = mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_PLANE
    pair_types = {
        frozenset(mj_model.geom_type[[g1, g2]].tolist())
        for g1, g2 in zip(mj_model.pair_geom1, mj_model.pair_geom2, strict=True)
    }
    if dynamic.any() or not pair_types <= {frozenset((sphere, plane))}:
        raise ValueError("the warp implementation needs collisions as sphere-plane pairs only")
    return mj_model.npair


def constraint_rows(mj_model) -> int:
    """The most constraint rows one simulation can have: contacts, joint limits, dry friction
    and equalities (6 rows at most each), so that MuJoCo Warp's per-simulation buffer suffices."""
    dim = int(mj_model.pair_dim.max(initial=1))
    pyramidal = mj_model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    per_contact = max(1, 2 * (dim - 1)) if pyramidal else dim
    return (
        per_contact * contacts_per_world(mj_model)
        + int(mj_model.jnt_limited.sum())
        + int((mj_model.dof_frictionloss > 0).sum())
        + 6 * mj_model.neq
    )


def quiet_line_search(mjx_model):
    """The warp model without its warning for a line search that ends at its cap.

    Warp prints that line from the device for every simulation and step whose line search uses
    all `ls_iterations` trips: on an H100 it flooded a tune's log with thousands of lines. exojax
    caps the line search on purpose and checks the cap against a converged solve (tests and
    benchmarks/solver_accuracy.py), so the warning says nothing new there. Every other overflow
    (contacts, constraint rows, the solver's own iterations) still warns.
    """
    from mujoco.mjx.third_party.mujoco_warp import OverflowType  # noqa: PLC0415

    opt = mjx_model.opt
    warn = opt._impl.warn_overflow & ~int(OverflowType.LS_ITERATIONS)
    return mjx_model.replace(opt=opt.replace(_impl=opt._impl.replace(warn_overflow=warn)))


def put(task: Task, impl: str = "jax", batch: int | None = None) -> Device:
    """Move the task to the default JAX device, once.

    `impl` is one of `exojax.engines.names.MJX_IMPLS`; "warp" sizes its buffers for `batch`
    simulations a call (required there: a larger batch would lose contacts).
    """
    if impl not in MJX_IMPLS:
        raise ValueError(f"impl must be one of {', '.join(MJX_IMPLS)}, got {impl!r}")
    if impl == "jax":
        mjx_model = mjx.put_model(task.mj_model)
        data0 = mjx.make_data(mjx_model)
    else:
        if batch is None or batch < 1:
            raise ValueError(f"the warp implementation needs the batch size, got {batch}")
        import warp  # noqa: PLC0415  (optional: only this implementation needs it)

        # Else its start and every kernel module it compiles or loads are lines on stdout.
        warp.config.quiet, warp.config.log_level = True, warp.LOG_WARNING
        mj_model = task.mj_model
        contacts = contacts_per_world(mj_model)
        mjx_model = quiet_line_search(mjx.put_model(mj_model, impl="warp"))
        data0 = mjx.make_data(
            mj_model, impl="warp", naconmax=contacts * batch, njmax=constraint_rows(mj_model)
        )
    return device_of(task, mjx_model, data0)


def check_warp_worlds(sized: int, worlds: int) -> None:
    """Refuse a warp call of `worlds` simulations on buffers `put` sized for `sized`.

    MuJoCo Warp's contact buffer (`naconmax`, contacts per world x the batch `put` was given) is
    one for all the simulations of a call, and contacts beyond it are dropped with a warning, not
    an error: a larger call would run on, wrongly. It is refused before it runs.

    Raises:
        ValueError: `worlds` above `sized`.
    """
    if worlds > sized:
        raise ValueError(
            f"a call of {worlds} simulations exceeds the {sized} the warp implementation's "
            "contact buffer was sized for: make the evaluator for that batch"
        )


def _as_stepped(mjx_model, data):
    """`data` with every leaf in the dtype `mjx.step` returns it in, as a scan's carry must be.
    In float64 (`jax.enable_x64`) a step returns a tendon's wrap indices as int64 where
    `make_data` made them int32 (the harness's spring is a tendon); in float32 they agree and
    `data` is returned as it is."""
    if jax.dtypes.canonicalize_dtype(jnp.float64) != jnp.float64:
        return data
    stepped = jax.eval_shape(mjx.step, mjx_model, data)
    return jax.tree.map(lambda x, s: x if x.dtype == s.dtype else x.astype(s.dtype), data, stepped)


def device_of(task: Task, mjx_model, data0) -> Device:
    """`task`'s Device on a put model and its data: the task's initial state, reference, limits,
    noise (the evaluation stream's) and, where its law reads it, the reference's velocity."""
    data0 = data0.replace(qpos=jnp.asarray(task.qpos0), qvel=jnp.asarray(task.qvel0))
    return Device(
        mjx_model,
        data0,
        jnp.asarray(task.qref),
        jnp.asarray(task.adr.torque_limit),
        jnp.asarray(task.noise()),
        jnp.asarray(task.velocity_reference if task.control.pid_law.velocity else np.zeros((0, 6))),
    )


# Dot products in full float32. Left to XLA, a GPU may run float32 dots at reduced precision
# (TF32 on the tensor cores). At XLA's default an H200's ITAE differed from the C engine's by
# 6e-6 to 3e-5 per rollout, against 1e-6 on the CPU, and a contact knife-edge by 8e-3; reduced-
# precision dots are the suspected cause, not yet confirmed on a GPU (benchmarks/RESULTS.md,
# change 3). MJX's matrices here are 8 x 8: full precision costs no tensor-core speed-up.
MATMUL_PRECISION = "highest"


def make_rollout(
    task: Task,
    record: bool = False,
    unroll: int = 1,
    precision: str = MATMUL_PRECISION,
    stats: bool = False,
):
    """A pure `rollout(device, gains (K, 3)) -> ITAE (K,)` (and traces when `record`), K = 3 or 6.

    The loop around the law is the task's (`exojax.core.loop`), in the NumPy loop's order of
    operations: every physics step scores the true angle; at a controller update (every
    `control_every` steps) the law reads the measured angle (`device.noise`, then the encoder's
    counts) and its command enters the delay line and the rate limit; the held command drives
    the step and adds to the effort. The score is the task's objective, times the limit factor
    of its steps at the torque limit where `[control] max_limit_fraction` sets a floor.

    `unroll` physics steps share one iteration of the compiled loop (fewer loop trips and
    kernel launches on a GPU, a larger program to compile). `precision` is JAX's matmul
    precision while tracing (`jax.default_matmul_precision`); "default" leaves it to XLA.

    `stats` (not with `record`) makes it `rollout(device, gains) -> (ITAE (K,), max_error (6,),
    limit_samples ())`: each joint's largest |q_ref - q| over the samples (rad, NaN skipped as
    NumPy's nanmax skips it) and the samples at which some joint's held command sits at its
    torque limit (`metrics.at_limit`), what certify reads of a world (`exojax.certify.score`);
    two reductions in the scan's carry, so no trace of the horizon is kept. Without it the
    program is the one it was.
    """
    if stats and record:
        raise ValueError("stats and record are two outputs of one rollout: ask for one")
    qpos_adr = np.asarray(task.adr.qpos)
    qvel_adr = np.asarray(task.adr.qvel)
    act_adr = np.asarray(task.adr.actuator)
    dt, control, loop = task.dt, task.control, task.loop
    every, delay, resolution = loop.control_every, loop.delay_periods, loop.resolution
    control_dt = task.control_dt
    law = control.pid_law
    rate_step = loop.torque_rate_limit * control_dt
    noisy = loop.noise_std > 0
    velocity_noisy = task.velocity_noise_on
    # The steps at the torque limit are counted only where a floor reads them: the program
    # without the floor stays the one it was.
    max_fraction = control.max_limit_fraction
    counted = max_fraction > 0

    def rollout(device: Device, gains):
        # Precision is fixed when the dots are traced, so the context covers the whole trace.
        with jax.default_matmul_precision(precision):
            return _rollout(device, gains)

    def _measured_error(device: Device, qref, q, k):
        noise = device.noise[k // every, :6] if noisy else None
        return qref - pid.measure(q, noise, resolution, jnp)

    def _velocity_error(device: Device, qvel, k):
        """v_ref - v of the velocity form (pid.measure_velocity); None for the other laws."""
        if not law.velocity:
            return None
        noise = device.noise[k // every, 6:] if velocity_noisy else None
        return device.vref[k] - pid.measure_velocity(qvel[qvel_adr], noise)

    def _rollout(device: Device, gains):
        per_act = pid.per_actuator(jnp.asarray(gains), jnp)

        def update(state, hold, measured, error_dot):
            """A controller update: the law, then the delay line and the rate limit."""
            u, state = pid.update(
                law, state, measured, per_act, device.limit, control_dt, jnp, error_dot
            )
            finite = jnp.isfinite(u)
            _, hold = pid.actuate(hold, jnp.where(finite, u, 0.0), delay, rate_step, jnp)
            return state, hold, ~finite.all()

        def body(carry, xs):
            data, state, hold, itae, effort, abs_prev, t_prev, diverged = carry[:8]
            qref, k = xs
            t = k * dt
            q = data.qpos[qpos_adr]
            error = qref - q
            abs_e = jnp.abs(error)
            itae = itae + metrics.itae_increment(t_prev, abs_prev, t, abs_e, dt)
            new_state, new_hold, bad = update(
                state,
                hold,
                _measured_error(device, qref, q, k),
                _velocity_error(device, data.qvel, k),
            )
            if every == 1:
                state, hold = new_state, new_hold
            else:  # between updates the law's state and the held command stay as they are
                is_update = k % every == 0
                keep = lambda new, old: jnp.where(is_update, new, old)  # noqa: E731
                state = jax.tree.map(keep, new_state, state)
                hold = jax.tree.map(keep, new_hold, hold)
                bad = bad & is_update
            diverged = diverged | bad | ~(abs_e <= control.max_error).all()
            u = hold.held
            effort = effort + metrics.effort_increment(u, device.limit, dt)
            # q and its velocity are the sample's, before the step (as the C engine's traces).
            dq = data.qvel[qvel_adr]
            data = mjx.step(device.mjx_model, data.replace(ctrl=data.ctrl.at[act_adr].set(u)))
            out = (q, u, data.actuator_force[act_adr], dq) if record else None
            new = (data, state, hold, itae, effort, abs_e, t, diverged)
            if counted:  # int32: exact to 2^31 steps, where float32 would stop at 2^24
                at_limit = carry[8] + metrics.at_limit(u, device.limit).astype(jnp.int32)
                new = (*new, at_limit)
            if stats:  # the sample's error and held command, as the C engine records them
                worst, limited = carry[-2:]
                any_limit = metrics.at_limit(u, device.limit).any().astype(jnp.int32)
                new = (*new, jnp.fmax(worst, abs_e), limited + any_limit)
            return new, out

        q0 = device.data0.qpos[qpos_adr]
        error0 = device.qref[0] - q0
        zeros = jnp.zeros_like(error0)
        carry = (
            _as_stepped(device.mjx_model, device.data0),
            pid.init_law(law, _measured_error(device, device.qref[0], q0, 0), jnp),
            pid.hold_init(error0.shape, delay, jnp),
            zeros,
            zeros,
            jnp.abs(error0),
            jnp.zeros_like(error0[0]),
            jnp.array(False),
        )
        if counted:
            carry = (*carry, jnp.zeros(error0.shape, jnp.int32))
        if stats:
            carry = (*carry, jnp.zeros_like(error0), jnp.array(0, jnp.int32))
        steps = jnp.arange(device.qref.shape[0])
        final, out = jax.lax.scan(body, carry, (device.qref, steps), unroll=unroll)
        itae, effort, diverged = final[3], final[4], final[7]
        objective = metrics.objective(itae, effort, control.weight_of_effort)
        score = metrics.per_group(objective, gains.shape[-2])
        if counted:  # the limit factor (metrics.limited), as the C engine weighs its score
            score = metrics.limited(score, final[8], device.qref.shape[0], max_fraction, jnp)
        score = jnp.where(diverged, jnp.inf, score)
        counts = (final[8],) if counted else ()  # the steps at the limit, where counted
        if stats:
            return score, final[-2], final[-1]
        return (score, (*out, effort, *counts)) if record else score

    return rollout


def make_evaluate(task: Task, unroll: int = 1, precision: str = MATMUL_PRECISION):
    """`evaluate(device, gains (P, K, 3)) -> ITAE (P, K)`, jitted and vmapped over particles."""
    rollout = make_rollout(task, unroll=unroll, precision=precision)
    return jax.jit(jax.vmap(rollout, in_axes=(None, 0)))


def evaluate(task: Task, gains, device: Device | None = None) -> np.ndarray:
    """ITAE (P, K) of gains (P, K, 3), K = 3 or 6; a convenience that compiles on each call."""
    device = put(task) if device is None else device
    return np.asarray(make_evaluate(task)(device, jnp.asarray(gains)))


def traces(task: Task, gains, device: Device | None = None) -> dict:
    """Full traces of one gain set (K, 3), K = 3 or 6, in the C-engine rollout's format."""
    device = put(task) if device is None else device
    score, (q, u, tau, dq, effort, *counts) = jax.jit(make_rollout(task, record=True))(
        device, jnp.asarray(gains)
    )
    # Where a floor counts them, the steps at the torque limit per joint (6,).
    counted = {"at_limit": np.asarray(counts[0], dtype=float)} if counts else {}
    return {
        **counted,
        "t": task.times,
        "qref": task.qref.copy(),
        "q": np.asarray(q, dtype=float),
        "dq": np.asarray(dq, dtype=float),
        "vref": task.velocity_reference.copy(),
        "ctrl": np.asarray(u, dtype=float),
        "tau": np.asarray(tau, dtype=float),
        "itae": np.asarray(score, dtype=float),
        "effort": np.asarray(effort, dtype=float),
        "qpos0": task.qpos0.copy(),
        "qvel0": task.qvel0.copy(),
    }
