"""The PID law and the ITAE sum compiled by numba to run inside mj_step (the C engine's native
loop, `exojax.engines.mujoco.native`): the per-simulation userdata layout, the shared table,
the loop body, and the callback that hands it the mjData's qpos, qvel, ctrl and userdata.

Everything the loop body reads is defined in this file, so that numba's on-disk cache of it,
which a change of this file invalidates, never outlives the layout it was compiled for. It sits
in `core` beside the array form of the same law (`exojax.core.pid`): it imports mujoco, numpy and
`exojax.core.metrics` (whose at-limit threshold the table carries, so the body never reads it),
and every model exojax compiles reserves its userdata (`exojax.body.model.compile_spec`).
"""

from __future__ import annotations

import ctypes
import functools
from typing import NamedTuple

import mujoco
import numpy as np

from exojax.core import metrics

# userdata layout, per simulation (float64 slots). MAX_JOINTS joints at most per loop.
MAX_JOINTS = 6
MAX_DELAY = 16  # control periods at most in the delay line ([loop] delay_periods)
MARKER, TABLE, STEP, DIVERGED = 0, 1, 2, 3
GAINS = 4  # (MAX_JOINTS, 3) Kp, Ki, Kd
INTEGRAL = GAINS + 3 * MAX_JOINTS
DERIVATIVE = INTEGRAL + MAX_JOINTS  # the d_error used ("ros2"), the filtered one ("exojax")
ERROR = DERIVATIVE + MAX_JOINTS  # the previous update's (measured) error
ITAE = ERROR + MAX_JOINTS
ABS_PREV = ITAE + MAX_JOINTS  # the previous sample's |e| (true angle)
HELD = ABS_PREV + MAX_JOINTS  # the command at the motor, held between updates
EFFORT = HELD + MAX_JOINTS  # the integral of (u / u_max)^2 dt
PENDING = EFFORT + MAX_JOINTS  # (MAX_DELAY, MAX_JOINTS) the delay line, a ring of d slots
AT_LIMIT_STEPS = PENDING + MAX_DELAY * MAX_JOINTS  # steps whose command sat at the torque limit
# The derivative filter's alpha = control_dt / (Tf + control_dt) per joint ("exojax"): the table's
# for every joint, or each joint's own where the gains carry its Tf (`init_userdata`).
ALPHA = AT_LIMIT_STEPS + MAX_JOINTS
USERDATA_SIZE = ALPHA + MAX_JOINTS
# Tells exojax's userdata from another user's, in a callback that is process-global.
MARKER_VALUE = 7_355_608.0

# Shared table layout: a header, then (j,) qpos addresses, actuator ids, limits, the reference
# (R, j), the measurement noise (N, j); then (j,) qvel addresses, the reference's velocity (R, j)
# where the law reads it (else none) and the velocity's noise (Nv, j).
HEADER = 25  # njoint, nref, dt, alpha (init_userdata's default), max_error, nqpos, nctrl,
#              control_every, delay, resolution, rate_step, nnoise, control_dt,
#              law (0 exojax, 1 ros2), antiwindup (pid.ANTIWINDUP's index),
#              tracking_time_constant, i_min, i_max, u_clamp_min, u_clamp_max, error_deadband,
#              at_limit (the share of u_max at which a command counts as at the limit),
#              velocity (1: "ros2"'s velocity form), nqvel, nvnoise
LAW_CODES = ("exojax", "ros2")
EPSILON = float(np.finfo(float).eps)  # control_toolbox's is_zero tolerance


class Loop(NamedTuple):
    """What stays fixed in a closed loop of j joints; shared read-only by every simulation."""

    qpos: np.ndarray  # (j,) int qpos address of each controlled joint
    actuator: np.ndarray  # (j,) int actuator driving it
    limit: np.ndarray  # (j,) N m, torque limit
    qref: np.ndarray  # (R, j) rad, the reference at sample k is row min(k, R - 1)
    dt: float  # s, the physics step
    derivative_tau: float  # s, the derivative filter's time constant
    max_error: float  # rad, |e| beyond it has diverged (inf: never)
    # The loop around the law (exojax.core.loop); the defaults are the ideal loop.
    control_every: int = 1  # physics steps per controller update
    delay: int = 0  # controller updates from a command's computation to the motor
    resolution: float = 0.0  # rad per encoder count (0: exact angle)
    torque_rate_limit: float = 0.0  # N m/s (0: none)
    noise: np.ndarray | None = None  # (N, j) rad, added to the angle at update n (row n)
    # The law (exojax.core.pid.Law): "exojax", or "ros2" (control_toolbox's Pid) and its
    # parameters; i_term sits in the INTEGRAL slot, e_last in ERROR, d_error in DERIVATIVE.
    law: str = "exojax"
    antiwindup: int = 0  # index in pid.ANTIWINDUP: none, conditional_integration, back_calc.
    tracking_time_constant: float = 0.0  # s; 0: sqrt(Kd / Ki), Kp / Ki where Kd is zero
    i_min: float = -np.inf  # N m
    i_max: float = np.inf  # N m
    u_clamp_min: float = 0.0  # N m; 0: minus the torque limit
    u_clamp_max: float = 0.0  # N m; 0: the torque limit
    error_deadband: float = EPSILON  # rad
    # The velocity form of "ros2" (pid.Law.velocity): d_error = vref - (qvel + velocity_noise)
    # at the joints' dofs; e_last is left as it is.
    velocity: bool = False
    qvel: np.ndarray | None = None  # (j,) int qvel address of each controlled joint's dof
    vref: np.ndarray | None = None  # (R, j) rad/s, the reference's velocity, rows as qref's
    velocity_noise: np.ndarray | None = None  # (Nv, j) rad/s, added to the velocity at update n


# Filled in by _compile_kernel, where numba is imported: the loop body below refers to them.
_carray = _as_f64_pointer = None


def _control_step(
    qpos_address, qvel_address, ctrl_address, userdata_address
):  # pragma: no cover (native)
    ud = _carray(_as_f64_pointer(userdata_address), (USERDATA_SIZE,))
    if ud[MARKER] != MARKER_VALUE:
        return
    head = _carray(_as_f64_pointer(np.int64(ud[TABLE])), (HEADER,))
    n, nref = int(head[0]), int(head[1])
    dt, max_error = head[2], head[4]
    every, delay, resolution, rate_step = int(head[7]), int(head[8]), head[9], head[10]
    nnoise, control_dt = int(head[11]), head[12]
    ros2, antiwindup, t_t_set = head[13] != 0.0, int(head[14]), head[15]
    i_min, i_max, u_clamp_min, u_clamp_max = head[16], head[17], head[18], head[19]
    deadband, at_limit = head[20], head[21]
    velocity, nvnoise = head[22] != 0.0, int(head[24])
    nvref = nref if velocity else 0
    size = HEADER + 4 * n + (nref + nnoise + nvref + nvnoise) * n
    table = _carray(_as_f64_pointer(np.int64(ud[TABLE])), (size,))
    qpos = _carray(_as_f64_pointer(qpos_address), (int(head[5]),))
    qvel = _carray(_as_f64_pointer(qvel_address), (int(head[23]),))
    ctrl = _carray(_as_f64_pointer(ctrl_address), (int(head[6]),))
    if ud[DIVERGED] != 0.0:
        # Diverged at the previous step: NaN makes the engine warn, and the rollout stops it.
        ctrl[int(table[HEADER + n])] = np.nan
        return
    k = int(ud[STEP])
    row = HEADER + 3 * n + min(k, nref - 1) * n
    t = k * dt
    t_prev = (k - 1) * dt if k > 0 else 0.0
    update = k % every == 0
    m = k // every  # this (or the last) controller update
    noise_row = HEADER + 3 * n + nref * n + min(m, nnoise - 1) * n
    qvel_adr = HEADER + 3 * n + (nref + nnoise) * n
    vref_row = qvel_adr + n + min(k, nref - 1) * n
    vnoise_row = qvel_adr + n + nvref * n + min(m, nvnoise - 1) * n
    slot = PENDING + (m % delay) * MAX_JOINTS if delay > 0 else 0
    bad = False
    for j in range(n):
        q = qpos[int(table[HEADER + j])]
        error = table[row + j] - q
        abs_e = abs(error)
        if k == 0:
            ud[ABS_PREV + j] = abs_e
        ud[ITAE + j] += 0.5 * dt * (t_prev * ud[ABS_PREV + j] + t * abs_e)
        ud[ABS_PREV + j] = abs_e
        limit = table[HEADER + 2 * n + j]
        if update:  # pid.measure, pid.step and pid.actuate, in their order of operations
            y = q + table[noise_row + j] if nnoise > 0 else q
            if resolution > 0:
                y = resolution * np.floor(y / resolution + 0.5)
            measured = table[row + j] - y
            if k == 0:  # pid.init_law: no integral, no derivative; "exojax": no kick
                ud[ERROR + j] = 0.0 if ros2 else measured
                ud[INTEGRAL + j] = 0.0
                ud[DERIVATIVE + j] = 0.0
            kp, ki, kd = ud[GAINS + 3 * j], ud[GAINS + 3 * j + 1], ud[GAINS + 3 * j + 2]
            if ros2:  # pid.ros2_step, operation for operation
                if velocity:  # pid.measure_velocity: the dof's velocity plus its noise
                    v = qvel[int(table[qvel_adr + j])]
                    if nvnoise > 0:
                        v = v + table[vnoise_row + j]
                    d_error = table[vref_row + j] - v
                else:
                    d_error = (measured - ud[ERROR + j]) / control_dt
                i_term = ud[INTEGRAL + j]
                unsaturated = kp * measured + i_term + kd * d_error
                u_min = -limit if u_clamp_min == 0.0 else u_clamp_min
                u_max = limit if u_clamp_max == 0.0 else u_clamp_max
                u = unsaturated
                if u < u_min:
                    u = u_min
                if u > u_max:
                    u = u_max
                if not (abs(measured) <= deadband):
                    if antiwindup == 2:
                        if not (abs(ki) <= EPSILON):
                            t_t = t_t_set
                            if t_t == 0.0:
                                t_t = kp / ki if abs(kd) <= EPSILON else np.sqrt(kd / ki)
                            i_term = i_term + control_dt * (
                                ki * measured + 1 / t_t * (u - unsaturated)
                            )
                    elif antiwindup == 1:
                        if not ((abs(unsaturated - u) > EPSILON) and (measured * unsaturated > 0)):
                            i_term = i_term + control_dt * ki * measured
                    else:
                        i_term = i_term + control_dt * ki * measured
                if i_term < i_min:
                    i_term = i_min
                if i_term > i_max:
                    i_term = i_max
                ud[INTEGRAL + j] = i_term
                ud[DERIVATIVE + j] = d_error
            else:
                alpha = ud[ALPHA + j]  # pid.filter_tau's Tf, as init_userdata set it
                derivative = ud[DERIVATIVE + j] + alpha * (
                    (measured - ud[ERROR + j]) / control_dt - ud[DERIVATIVE + j]
                )
                integral = ud[INTEGRAL + j] + measured * control_dt
                unsaturated = kp * measured + ki * integral + kd * derivative
                u = unsaturated  # NaN passes through, as in np.clip
                if u < -limit:
                    u = -limit
                if u > limit:
                    u = limit
                if not ((unsaturated != u) and (measured * unsaturated > 0)):
                    ud[INTEGRAL + j] = integral
                ud[DERIVATIVE + j] = derivative
            if not (ros2 and velocity):  # compute_command(e, e_dot, dt) leaves e_last
                ud[ERROR + j] = measured
            if not np.isfinite(u):
                bad = True
                u = 0.0
            if delay > 0:  # the ring's slot m holds the command of update m - delay
                target = ud[slot + j]
                ud[slot + j] = u
            else:
                target = u
            if rate_step > 0:
                change = target - ud[HELD + j]
                if change < -rate_step:
                    change = -rate_step
                if change > rate_step:
                    change = rate_step
                target = ud[HELD + j] + change
            ud[HELD + j] = target
        if not (abs_e <= max_error):
            bad = True
        held = ud[HELD + j]
        ratio = held / limit
        ud[EFFORT + j] += ratio * ratio * dt
        if abs(held) >= at_limit * limit:  # metrics.at_limit
            ud[AT_LIMIT_STEPS + j] += 1.0
        ctrl[int(table[HEADER + n + j])] = held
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
    """Byte offsets in the mjData struct of the pointer members qpos, qvel, ctrl and userdata.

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
    # qvel is the member after qpos: the word the qpos pair was found with holds its address.
    offsets = {"qpos": offsets["qpos"], "qvel": offsets["qpos"] + 8, **offsets}
    if list(offsets.values()) != sorted(offsets.values()):
        raise RuntimeError(f"mjData members out of the header's order: {offsets}")
    return offsets


# Models for the offsets: two of different sizes, every array beside a sought member non-empty;
# the first is also the probe the compiled loop is checked on.
PROBE_XML = """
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


@functools.cache
def mjdata_offsets() -> dict:
    """{member: byte offset} of qpos, qvel, ctrl and userdata in the mjData struct, found on two
    probe models of different sizes (with every neighbouring array non-empty) and checked equal."""
    probe = mujoco.MjModel.from_xml_string(PROBE_XML.format(size=USERDATA_SIZE))
    offsets = _struct_offsets(mujoco.MjData(probe))
    other = mujoco.MjModel.from_xml_string(_OTHER_XML)
    if _struct_offsets(mujoco.MjData(other)) != offsets:
        raise RuntimeError("mjData member offsets differ between two models")
    return offsets


@functools.cache
def callbacks():
    """numba CFuncs, built once a process (kept alive by the cache: MuJoCo holds their
    addresses): the control callback, which bakes in the offsets, and a silent warning handler."""
    from numba import carray, cfunc, types  # noqa: PLC0415
    from numba.extending import intrinsic  # noqa: PLC0415

    kernel = _compile_kernel()
    offsets = mjdata_offsets()
    words = offsets["userdata"] // 8 + 1
    qpos_word, qvel_word, ctrl_word, userdata_word = (
        offsets[n] // 8 for n in ("qpos", "qvel", "ctrl", "userdata")
    )

    @intrinsic
    def as_i64_pointer(typingctx, address):
        sig = types.CPointer(types.int64)(types.voidptr)

        def codegen(context, builder, signature, args):
            return builder.bitcast(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    @cfunc(types.void(types.voidptr, types.voidptr))
    def control(m, d):  # pragma: no cover (native)
        struct = carray(as_i64_pointer(d), (words,))
        kernel(struct[qpos_word], struct[qvel_word], struct[ctrl_word], struct[userdata_word])

    @cfunc(types.void(types.voidptr))
    def quiet(message):  # pragma: no cover (native)
        return

    return control, quiet


def table(loop: Loop) -> np.ndarray:
    """The shared table (HEADER + 4 j + (R + N + Rv + Nv) j,) of `loop`: header, addresses,
    limits, the reference, the noise; the qvel addresses, the reference's velocity (Rv = R under
    the velocity form, else 0) and the velocity's noise.

    Raises:
        ValueError: the loop has no joint, more than MAX_JOINTS, qref is not (R, j), noise is
            not (N, j), control_every is below 1 or the delay outside [0, MAX_DELAY].
    """
    qref = np.atleast_2d(np.asarray(loop.qref, dtype=float))
    n = len(loop.qpos)
    if not 1 <= n <= MAX_JOINTS or qref.shape[1] != n:
        raise ValueError(f"a loop has 1 to {MAX_JOINTS} joints and qref (R, j), got {qref.shape}")
    noise = np.zeros((0, n)) if loop.noise is None else np.asarray(loop.noise, dtype=float)
    if noise.ndim != 2 or noise.shape[1] != n:
        raise ValueError(f"the noise must be (N, {n}), got {noise.shape}")
    if loop.control_every < 1 or not 0 <= loop.delay <= MAX_DELAY:
        raise ValueError(f"control_every >= 1 and delay within [0, {MAX_DELAY}] are required")
    velocity = loop.law == "ros2" and loop.velocity
    qvel = np.zeros(n) if loop.qvel is None else np.asarray(loop.qvel, dtype=float)
    if velocity and (loop.qvel is None or loop.vref is None or len(qvel) != n):
        raise ValueError("the velocity form needs the joints' qvel addresses and vref (R, j)")
    vref = np.zeros((0, n)) if not velocity else np.asarray(loop.vref, dtype=float)
    if vref.shape not in ((0, n), qref.shape):
        raise ValueError(f"vref must be {qref.shape}, as qref, got {vref.shape}")
    vnoise = np.zeros((0, n)) if loop.velocity_noise is None else loop.velocity_noise
    vnoise = np.asarray(vnoise, dtype=float) if velocity else np.zeros((0, n))
    if vnoise.ndim != 2 or vnoise.shape[1] != n:
        raise ValueError(f"the velocity noise must be (Nv, {n}), got {vnoise.shape}")
    control_dt = loop.control_every * loop.dt
    alpha = control_dt / (loop.derivative_tau + control_dt)
    head = [
        n,
        len(qref),
        loop.dt,
        alpha,
        loop.max_error,
        max(loop.qpos) + 1,
        max(loop.actuator) + 1,
        loop.control_every,
        loop.delay,
        loop.resolution,
        loop.torque_rate_limit * control_dt,
        len(noise),
        control_dt,
        LAW_CODES.index(loop.law),
        loop.antiwindup,
        loop.tracking_time_constant,
        loop.i_min,
        loop.i_max,
        loop.u_clamp_min,
        loop.u_clamp_max,
        loop.error_deadband,
        # Read from the table, not baked into the compiled body: numba's cache of this file
        # would not see a change of exojax.core.metrics.
        metrics.AT_LIMIT,
        float(velocity),
        int(qvel.max()) + 1 if velocity else 0,
        len(vnoise),
    ]
    parts = [head, loop.qpos, loop.actuator, loop.limit, qref.ravel(), noise.ravel()]
    parts += [qvel, vref.ravel(), vnoise.ravel()]
    return np.ascontiguousarray(np.concatenate([np.asarray(p, dtype=float) for p in parts]))


def init_userdata(userdata: np.ndarray, table, gains: np.ndarray) -> None:
    """Each simulation's userdata (n, nuserdata): marker, table, step 0, gains (n, j, 3), and
    each joint's filter alpha: the table's, or from the joint's Tf where gains are (n, j, 4)
    (`exojax.core.pid.filter_tau`), computed as `pid.step` computes it.

    `table` is one table all simulations share, or a sequence of n tables, simulation i's
    first (its scenario's reference and limits). The caller keeps the tables alive.
    """
    n, j = gains.shape[:2]
    if isinstance(table, np.ndarray):
        address = float(table.ctypes.data)
        alpha, control_dt = table[3], table[12]
    else:
        if len(table) != n:
            raise ValueError(f"one table per simulation: {len(table)} tables for {n}")
        address = np.array([t.ctypes.data for t in table], dtype=float)
        alpha = np.array([t[3] for t in table])[:, None]
        control_dt = np.array([t[12] for t in table])[:, None]
    userdata[:, :USERDATA_SIZE] = 0.0
    userdata[:, MARKER] = MARKER_VALUE
    userdata[:, TABLE] = address
    userdata[:, GAINS : GAINS + 3 * j] = gains[..., :3].reshape(n, 3 * j)
    if gains.shape[-1] == 4:
        alpha = control_dt / (gains[..., 3] + control_dt)
    userdata[:, ALPHA : ALPHA + j] = alpha
