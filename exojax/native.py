"""The C engine's closed loop in native code: the PID law and the ITAE sum inside every mj_step.

`mujoco.batch.Batch.rollout` runs a whole horizon in C on every thread; MuJoCo calls its control
callback (`mjcb_control`) inside each `mj_step`, between the velocity and the actuation stages,
with the state the step starts from. This module installs a callback compiled by numba's `@cfunc`
that runs exojax's law there, so one call steps every simulation through the horizon with no
Python between steps:

- the same law as `exojax.pid` (derivative filter, saturation, conditional-integration
  anti-windup), in float64 and in the same order of operations, so that its ITAE equals the
  NumPy loop's to rounding (the parity test holds it to 1e-9 relative);
- the same trapezoidal ITAE as `exojax.metrics.itae_increment`, sample k at t = k dt;
- the divergence rule: a non-finite command or |e| above the limit marks the simulation; at
  its next step the callback writes NaN into its ctrl, so MuJoCo raises its bad-control warning
  and the rollout stops that simulation (`Batch.rollout` stops a simulation whose warning
  counters rise); every rise of the warning counters, this one or the engine's own, scores +inf
  (the warnings are counted, not printed, during the call).

Why this route: the callback is the only place inside `mj_step` where exojax's own law can run
on MuJoCo's threads; MuJoCo's `<pid>` actuator has another law (derivative on velocity, a clamp
on the integral) that MJX would then have to run too; ctypes callbacks need a C compiler on the
machine, numba and llvmlite come as wheels from pip.

State and tables. Each simulation's gains and PID/ITAE state live in its `mjData.userdata`
(`USERDATA_SIZE` numbers, reserved by `model.compile_spec` in every model exojax builds), which
`mujoco.batch` saves and loads with the rest of the simulation's state. The read-only table (the
joints' addresses, torque limits, the reference (R, j)) is one float64 array shared by the
threads; each simulation's userdata holds its address (an integer below 2^53, exact in a
float64). `mjcb_control` is process-global: it is installed for the call and the previous one
restored after, and the callback leaves any mjData without exojax's marker in its userdata alone.

Struct offsets. The callback reads `d->qpos`, `d->ctrl` and `d->userdata` from the mjData it is
given. Their offsets in the struct are found at run time, not written down: the pointer values
of an MjData's qpos, ctrl and userdata arrays are located among the struct's words
(`MjData._address`), each exactly once, in the header's order, at the same offsets in the
MjData of a second model of other sizes; then the compiled loop is run on a probe model and
checked against the NumPy law. The small callback that bakes the offsets in is compiled once per
process; the loop it calls is compiled once and cached on disk by numba.

If numba is missing or any of this fails, `available()` says so in one line on stderr (once) and
the callers run the NumPy loop instead. `EXOJAX_NATIVE=0` in the environment turns the native
loop off on purpose (no warning).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import batch

# userdata layout, per simulation (float64 slots). MAX_JOINTS joints at most per loop.
MAX_JOINTS = 6
MARKER, TABLE, STEP, DIVERGED = 0, 1, 2, 3
GAINS = 4  # (MAX_JOINTS, 3) Kp, Ki, Kd
INTEGRAL = GAINS + 3 * MAX_JOINTS
DERIVATIVE = INTEGRAL + MAX_JOINTS
ERROR = DERIVATIVE + MAX_JOINTS  # the previous sample's error
ITAE = ERROR + MAX_JOINTS
ABS_PREV = ITAE + MAX_JOINTS  # the previous sample's |e|
USERDATA_SIZE = ABS_PREV + MAX_JOINTS
# Tells exojax's userdata from another user's, in a callback that is process-global.
MARKER_VALUE = 7_355_608.0

# Shared table layout: a header, then (j,) qpos addresses, actuator ids, limits, the reference.
HEADER = 7  # njoint, nref, dt, alpha, max_error, nqpos, nctrl

_logger = logging.getLogger(__name__)


class Loop(NamedTuple):
    """What stays fixed in a closed loop of j joints; shared read-only by every simulation."""

    qpos: np.ndarray  # (j,) int qpos address of each controlled joint
    actuator: np.ndarray  # (j,) int actuator driving it
    limit: np.ndarray  # (j,) N m, torque limit
    qref: np.ndarray  # (R, j) rad, the reference at sample k is row min(k, R - 1)
    dt: float  # s, control period (the model's timestep)
    derivative_tau: float  # s, the derivative filter's time constant
    max_error: float  # rad, |e| beyond it has diverged (inf: never)


class Result(NamedTuple):
    itae: np.ndarray  # (n, j) ITAE per simulation and joint
    diverged: np.ndarray  # (n,) bool: the divergence rule fired, the engine warned or failed
    records: dict  # field -> (n, T, ...) recorded after each step (`Batch.rollout`'s)


# Filled in by _compile_kernel, where numba is imported: the loop body below refers to them.
_carray = _as_f64_pointer = None


def _control_step(qpos_address, ctrl_address, userdata_address):  # pragma: no cover (native)
    ud = _carray(_as_f64_pointer(userdata_address), (USERDATA_SIZE,))
    if ud[MARKER] != MARKER_VALUE:
        return
    head = _carray(_as_f64_pointer(np.int64(ud[TABLE])), (HEADER,))
    n, nref = int(head[0]), int(head[1])
    dt, alpha, max_error = head[2], head[3], head[4]
    table = _carray(_as_f64_pointer(np.int64(ud[TABLE])), (HEADER + 3 * n + nref * n,))
    qpos = _carray(_as_f64_pointer(qpos_address), (int(head[5]),))
    ctrl = _carray(_as_f64_pointer(ctrl_address), (int(head[6]),))
    if ud[DIVERGED] != 0.0:
        # Diverged at the previous step: NaN makes the engine warn, and the rollout stops it.
        ctrl[int(table[HEADER + n])] = np.nan
        return
    k = int(ud[STEP])
    row = HEADER + 3 * n + min(k, nref - 1) * n
    t = k * dt
    t_prev = (k - 1) * dt if k > 0 else 0.0
    bad = False
    for j in range(n):
        error = table[row + j] - qpos[int(table[HEADER + j])]
        abs_e = abs(error)
        if k == 0:  # pid.init: no integral, no derivative, no kick
            ud[ERROR + j] = error
            ud[INTEGRAL + j] = 0.0
            ud[DERIVATIVE + j] = 0.0
            ud[ABS_PREV + j] = abs_e
        ud[ITAE + j] += 0.5 * dt * (t_prev * ud[ABS_PREV + j] + t * abs_e)
        ud[ABS_PREV + j] = abs_e
        kp, ki, kd = ud[GAINS + 3 * j], ud[GAINS + 3 * j + 1], ud[GAINS + 3 * j + 2]
        derivative = ud[DERIVATIVE + j] + alpha * (
            (error - ud[ERROR + j]) / dt - ud[DERIVATIVE + j]
        )
        integral = ud[INTEGRAL + j] + error * dt
        unsaturated = kp * error + ki * integral + kd * derivative
        limit = table[HEADER + 2 * n + j]
        u = unsaturated  # NaN passes through, as in np.clip
        if u < -limit:
            u = -limit
        if u > limit:
            u = limit
        if not ((unsaturated != u) and (error * unsaturated > 0)):
            ud[INTEGRAL + j] = integral
        ud[DERIVATIVE + j] = derivative
        ud[ERROR + j] = error
        finite = np.isfinite(u)
        if not finite or not (abs_e <= max_error):
            bad = True
        ctrl[int(table[HEADER + n + j])] = u if finite else 0.0
    ud[STEP] = k + 1
    if bad:  # this step runs with the law's command (a trace shows it); the next one stops
        ud[DIVERGED] = 1.0


def _compile_kernel():
    """The loop body compiled by numba, cached on disk (the file's changes invalidate it)."""
    global _carray, _as_f64_pointer  # noqa: PLW0603 (numba resolves the body's globals)
    import numba  # noqa: PLC0415
    from numba import types  # noqa: PLC0415
    from numba.extending import intrinsic  # noqa: PLC0415

    @intrinsic
    def as_f64_pointer(typingctx, address):
        sig = types.CPointer(types.float64)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    _carray, _as_f64_pointer = numba.carray, as_f64_pointer
    return numba.njit(cache=True)(_control_step)


# Each member is found with the one after it in mjdata.h: an empty array's pointer (act_dot with
# no activations, say) or the buffer's start share a value with their neighbour, a pair does not.
_MEMBER_PAIRS = {"qpos": "qvel", "ctrl": "qfrc_applied", "userdata": "sensordata"}


def _struct_offsets(mj_data: mujoco.MjData) -> dict:
    """Byte offsets in the mjData struct of the pointer members qpos, ctrl and userdata.

    Each is where the struct holds its array's address followed by the next member's. The scan
    stops once all are found, so it reads only the struct's own words (these members precede
    hundreds of others in it).
    """
    pointer = {
        n: int(getattr(mj_data, n).ctypes.data) for pair in _MEMBER_PAIRS.items() for n in pair
    }
    found: dict[str, list[int]] = {n: [] for n in _MEMBER_PAIRS}
    chunk, limit, word = 512, 1 << 17, 0  # words: the scan gives up after 1 MiB
    while word < limit and not all(found.values()):
        # One word of overlap, so that a pair across two chunks is seen.
        block = (ctypes.c_uint64 * (chunk + 1)).from_address(mj_data._address + 8 * word)
        values = np.frombuffer(block, dtype=np.uint64)
        for name, after in _MEMBER_PAIRS.items():
            hits = (values[:-1] == pointer[name]) & (values[1:] == pointer[after])
            found[name] += [8 * (word + int(i)) for i in np.flatnonzero(hits)]
        word += chunk
    if not all(len(v) == 1 for v in found.values()):
        raise RuntimeError(f"mjData members not found exactly once: {found}")
    offsets = {n: v[0] for n, v in found.items()}
    if list(offsets.values()) != sorted(offsets.values()):
        raise RuntimeError(f"mjData members out of the header's order: {offsets}")
    return offsets


_PROBE_XML = """
<mujoco>
  <size nuserdata="{size}"/>
  <option timestep="0.01"/>
  <worldbody>
    <body><joint name="a" axis="0 1 0" damping="1"/><geom size=".1" pos="0 0 -.5"/>
      <body pos="0 0 -.5"><joint name="b" axis="0 1 0"/><geom size=".1" pos="0 0 -.3"/></body>
    </body>
  </worldbody>
  <actuator><motor joint="a" ctrlrange="-3 3"/><motor joint="b" ctrlrange="-1 1"/></actuator>
  <sensor><jointpos joint="a"/></sensor>
</mujoco>
"""


_OTHER_XML = """
<mujoco>
  <size nuserdata="3"/>
  <worldbody><body><freejoint/><geom size="1"/><site name="s"/></body></worldbody>
  <actuator><motor site="s" gear="0 0 1 0 0 0"/><motor site="s" gear="1 0 0 0 0 0"/></actuator>
  <sensor><framepos objtype="site" objname="s"/></sensor>
</mujoco>
"""


def _probe(callback) -> None:
    """Run the callback on a probe model against the NumPy law; raise if they differ."""
    from exojax import metrics, pid  # noqa: PLC0415

    m = mujoco.MjModel.from_xml_string(_PROBE_XML.format(size=USERDATA_SIZE))
    loop = Loop(
        qpos=np.array([0, 1]),
        actuator=np.array([0, 1]),
        limit=np.array([3.0, 1.0]),
        qref=np.array([[0.3, -0.2]]),
        dt=m.opt.timestep,
        derivative_tau=0.02,
        max_error=np.inf,
    )
    gains = np.array([[40.0, 5.0, 2.0], [3.0, 1.0, 0.5]])
    table = _table(loop)
    d = mujoco.MjData(m)
    _init_userdata(d.userdata[None], table, gains[None])
    state, itae = None, np.zeros(2)
    previous = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(callback)
    try:
        for k in range(20):
            q = d.qpos[loop.qpos].copy()
            error = loop.qref[0] - q
            if state is None:
                state, abs_prev = pid.init(error), np.abs(error)
            t, t_prev = k * loop.dt, max(k - 1, 0) * loop.dt
            itae += metrics.itae_increment(t_prev, abs_prev, t, np.abs(error), loop.dt)
            abs_prev = np.abs(error)
            u, state = pid.step(state, error, gains, loop.limit, loop.dt, loop.derivative_tau)
            mujoco.mj_step(m, d)
            if not np.array_equal(d.ctrl, u):
                raise RuntimeError(f"native control {d.ctrl} != the NumPy law's {u} at step {k}")
    finally:
        mujoco.set_mjcb_control(previous)
    if not np.array_equal(d.userdata[ITAE : ITAE + 2], itae):
        raise RuntimeError("native ITAE differs from the NumPy sum on the probe")


@functools.cache
def mjdata_offsets() -> dict:
    """{member: byte offset} of qpos, ctrl and userdata in the mjData struct, found on two probe
    models of different sizes (with every neighbouring array non-empty) and checked equal."""
    probe = mujoco.MjModel.from_xml_string(_PROBE_XML.format(size=USERDATA_SIZE))
    offsets = _struct_offsets(mujoco.MjData(probe))
    other = mujoco.MjModel.from_xml_string(_OTHER_XML)
    if _struct_offsets(mujoco.MjData(other)) != offsets:
        raise RuntimeError("mjData member offsets differ between two models")
    return offsets


@functools.cache
def _callback():
    """The control callback and a silent warning handler (ctypes function pointers), built and
    checked once."""
    from numba import carray, cfunc, types  # noqa: PLC0415
    from numba.extending import intrinsic  # noqa: PLC0415

    kernel = _compile_kernel()
    offsets = mjdata_offsets()
    words = offsets["userdata"] // 8 + 1
    qpos_word, ctrl_word, userdata_word = (offsets[n] // 8 for n in ("qpos", "ctrl", "userdata"))

    @intrinsic
    def as_i64_pointer(typingctx, address):
        sig = types.CPointer(types.int64)(types.voidptr)

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    @cfunc(types.void(types.voidptr, types.voidptr))
    def control(m, d):  # pragma: no cover (native)
        struct = carray(as_i64_pointer(d), (words,))
        kernel(struct[qpos_word], struct[ctrl_word], struct[userdata_word])

    @cfunc(types.void(types.voidptr))
    def quiet(message):  # pragma: no cover (native)
        return

    _probe(control.ctypes)
    return control.ctypes, quiet.ctypes


@functools.cache
def available() -> bool:
    """Whether the native loop runs here; if it cannot, says why in one line on stderr, once."""
    if os.environ.get("EXOJAX_NATIVE", "1") == "0":
        return False
    try:
        _callback()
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


def _table(loop: Loop) -> np.ndarray:
    qref = np.atleast_2d(np.asarray(loop.qref, dtype=float))
    n = len(loop.qpos)
    if not 1 <= n <= MAX_JOINTS or qref.shape[1] != n:
        raise ValueError(f"a loop has 1 to {MAX_JOINTS} joints and qref (R, j), got {qref.shape}")
    alpha = loop.dt / (loop.derivative_tau + loop.dt)
    head = [
        n,
        len(qref),
        loop.dt,
        alpha,
        loop.max_error,
        max(loop.qpos) + 1,
        max(loop.actuator) + 1,
    ]
    parts = [head, loop.qpos, loop.actuator, loop.limit, qref.ravel()]
    return np.ascontiguousarray(np.concatenate([np.asarray(p, dtype=float) for p in parts]))


def _init_userdata(userdata: np.ndarray, table: np.ndarray, gains: np.ndarray) -> None:
    """Each simulation's userdata (n, nuserdata): marker, table, step 0, gains (n, j, 3)."""
    n, j = gains.shape[:2]
    userdata[:, :USERDATA_SIZE] = 0.0
    userdata[:, MARKER] = MARKER_VALUE
    userdata[:, TABLE] = float(table.ctypes.data)
    userdata[:, GAINS : GAINS + 3 * j] = gains.reshape(n, 3 * j)


def _templates(mj_model: mujoco.MjModel, fields):
    """(field, an array of its shape and dtype) for mjData fields; an int count is int32."""
    data = mujoco.MjData(mj_model) if fields else None
    for f in fields:
        value = getattr(data, f)
        yield f, (np.zeros((), np.int32) if isinstance(value, int) else np.asarray(value))


def run(
    mj_model: mujoco.MjModel,
    loop: Loop,
    gains: np.ndarray,
    qpos0: np.ndarray,
    qvel0: np.ndarray,
    steps: int,
    nthread: int = 0,
    record: tuple[str, ...] = (),
) -> Result:
    """Every simulation through the whole horizon in one native call.

    Args:
        mj_model: a model that `supports` the loop (compiled through `model.compile_spec`).
        loop: the joints, limits, reference and filter of the law.
        gains: (n, j, 3) Kp, Ki, Kd per simulation and joint.
        qpos0: (nq,) initial positions; velocities qvel0 (nv,); activations and controls 0.
        steps: physics steps, each with one control step before it.
        nthread: threads for the batch; 0 takes every core.
        record: mjData fields to record after each step (e.g. "qpos", "ctrl").

    Returns:
        Result: ITAE (n, j) of the samples t_k = k dt, k < steps; which diverged; the records.

    Raises:
        RuntimeError: the native loop is unavailable (check `available()` first).
    """
    gains = np.asarray(gains, dtype=float)
    n = len(gains)
    table = _table(loop)  # kept alive here: every simulation's userdata points at it
    callback, quiet = _callback()
    sims = batch.Batch(mj_model, nsim=n, nthread=nthread)
    sims.bind("qpos")[:] = qpos0
    sims.bind("qvel")[:] = qvel0
    sims.bind("act")[:] = 0.0
    sims.bind("ctrl")[:] = 0.0
    userdata = sims.bind("userdata")
    _init_userdata(userdata, table, gains)
    warnings_before = sims.warning[..., 1].sum(axis=-1)
    # Given to the rollout, so that a failing simulation leaves the others' records.
    out = {f: np.zeros((n, steps, *v.shape), v.dtype) for f, v in _templates(mj_model, record)}
    failed = np.zeros(n, dtype=bool)
    previous = mujoco.get_mjcb_control(), mujoco.get_mju_user_warning()
    mujoco.set_mjcb_control(callback)
    # A diverging particle is an expected outcome of a swarm: its warnings are counted (and score
    # +inf), not printed or logged to MUJOCO_LOG.TXT, one a simulation.
    mujoco.set_mju_user_warning(quiet)
    try:
        sims.rollout(steps, control=None, record=record, out=out)
    except batch.SimulationError as err:
        failed[err.ids] = True
    finally:
        mujoco.set_mjcb_control(previous[0])
        mujoco.set_mju_user_warning(previous[1])
    j = gains.shape[1]
    diverged = failed | (userdata[:, DIVERGED] != 0) | (userdata[:, MARKER] != MARKER_VALUE)
    diverged |= sims.warning[..., 1].sum(axis=-1) > warnings_before
    diverged |= userdata[:, STEP] != steps
    return Result(itae=userdata[:, ITAE : ITAE + j].copy(), diverged=diverged, records=out)
