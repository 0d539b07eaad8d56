"""Ziegler-Nichols stage: the ultimate gain and period of each joint kind's P loop.

Ziegler, J. G. and Nichols, N. B. (1942), "Optimum settings for automatic controllers",
Trans. ASME 64, 759-768: with integral and derivative action off, raise the proportional gain
until the loop oscillates without decaying; that gain is Ku, the oscillation's period is Tu,
and a table turns them into PID gains. As in the paper's Algorithm 1, Kp climbs a ladder of
fixed steps after a small step in the reference, a batch of rungs side by side; k-section then
narrows the bracket [last decaying, first sustained] to a stated relative precision.

The search sees only `simulate(kps (n,)) -> traces (n, [c,] T)`, so it does not depend on the
model; `make_joint_loop` builds that callable on `mujoco.batch`, one simulation per gain, for a
`Rig` (the joints under test and those held, by id). `plan` derives each joint kind's rig and
settings from the model at hand (pose, holding gains, ladder, length), so that one
configuration serves every subject; `exojax.control.linear_loop` linearises the same rig to check it.

The search itself is written once, as a generator (`gain_search`: it yields each call's gains
and is sent their traces). `ultimate_gain` drives one search through `simulate`; `run_zn_many`
drives every (model x joint kind) search of a cohort in lockstep, each round's gains of all of
them in one native call, with each model's result that of `run_zn`. Without the native loop it
runs the searches one at a time, on NumPy's loop.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Generator, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import batch

from exojax.body import model
from exojax.core import gainset, pid
from exojax.core.joints import GAIN_NAMES, JOINT_KINDS

Simulate = Callable[[np.ndarray], np.ndarray]


class ZNError(RuntimeError):
    """No sustained oscillation was found within the ladder's maximum gain."""


@dataclasses.dataclass(frozen=True)
class ZNConfig:
    """What a Z-N search holds fixed.

    Nothing here is tuned to one subject: the pose, the ladder, each test's length and the
    holding gains are derived from the model at hand (`plan`). The per-kind tuples (hip, knee,
    ankle) override a derivation when given; empty, the default, means derived.
    """

    step: float = 0.05  # rad: small, so the loop stays linear until it nears Ku
    # The test pose: each joint this fraction of the way from its lower to its upper limit.
    # Mid-range is the farthest from both stops whatever the model's ranges, so neither the step
    # nor the oscillation reaches a limit (limits are not disabled with the contacts).
    pose_fraction: float = 0.5
    pose: tuple[float, ...] = ()  # rad per kind, inside the joints' ranges
    # The ladder climbs in rungs of `rung` times b/tau (the tested joint's damping over its
    # actuator's lag). These loops are damping-dominated: Ku = b/tau + b^2/J + b k tau/J for a
    # continuous lagged pendulum (J inertia, k gravity stiffness), and the sampled loop is a few
    # percent lower, so b/tau is Ku's scale for every subject. A rung is then under 10 % of Ku,
    # and max_rungs reach five times b/tau.
    rung: float = 0.08
    kp_start: tuple[float, ...] = ()  # N m/rad per kind
    kp_step: tuple[float, ...] = ()  # N m/rad per kind
    candidates: int = 32  # per batch call: the per-step Python work is shared, 32 cost 2x of 4
    max_rungs: int = 64
    precision: float = 0.01  # relative width of the final bracket
    # Each test runs this many periods of its loop as estimated by 2 pi sqrt(J tau / b), the
    # lagged pendulum's without gravity, which is longer than the true one (gravity stiffens).
    periods: float = 8.0
    duration: float = 0.0  # s; 0 derives it from `periods`
    # Joints not under test are held by a lag-free PD, a joint spring-damper in the model copy
    # (damping is integrated implicitly, so it can be this stiff): natural frequency
    # `hold_frequency` and damping ratio `hold_damping_ratio` on each joint's own inertia at the
    # pose (its mass-matrix diagonal, the others locked, armature included), the joint's damping
    # counted in. The leg then moves as one rigid body at every test's frequency (about 7 to
    # 35 rad/s over the supported subjects), the single-joint loop the paper's transfer functions
    # describe: on the largest subject, halving the frequency moves the hip's linearised Ku 2 %,
    # doubling it 0.3 %. Held through the lagged actuators, holds that stiff oscillated
    # themselves, and with much softer ones a knee mode set the hip's Ku.
    hold_frequency: float = 100.0  # rad/s
    hold_damping_ratio: float = 0.7
    hold_kp: tuple[float, ...] = ()  # N m/rad per kind
    hold_kd: tuple[float, ...] = ()  # N m s/rad per kind, added to the joint's own damping
    # Amplitude ratio over one period below which an oscillation decays. Not 1: a limit
    # cycle's fitted ratio scatters about 1 by a few 1e-4. Close to 1 because these loops are
    # damping-dominated (Ku near b/tau) and their decay changes slowly with Kp: on the test
    # pendulum a criterion of 0.99 put Ku 2.5 % low, 0.998 puts it 0.5 % low.
    decay_ratio: float = 0.998
    settle: float = 0.25  # fraction of each trace left out: the step's fast transient


def default_zn_config() -> ZNConfig:
    return ZNConfig()


class Oscillation(NamedTuple):
    sustained: np.ndarray  # (...,) bool
    ratio: np.ndarray  # (...,) fitted amplitude ratio over one period; 0 without oscillation
    period: np.ndarray  # (...,) s, mean time between successive peaks; nan without two


def analyse(
    y: np.ndarray,
    dt: float,
    decay_ratio: float = 0.998,
    settle: float = 0.25,
    floor: float = 1e-3,
) -> Oscillation:
    """Whether the oscillation in each trace decays, and its period.

    Extrema are where the slope changes sign (a flat stretch, as in a clipped trace, keeps the
    sign before it). A half-cycle's amplitude is the rise or fall between successive extrema,
    which needs no estimate of the offset and cancels a slow trend over a cycle. A line fitted
    to log(amplitude) against time gives the ratio over one period. Half-cycles under `floor`
    times the whole trace's range are numerical ripple; with fewer than three others left (no
    oscillation) the trace decays. A trace that is not finite has diverged: sustained.

    Args:
        y: (..., T) responses.
        dt: sample period, s.
        decay_ratio: ratio over one period below which an oscillation decays.
        settle: fraction of the trace, from its start, left out.
        floor: relative amplitude below which a half-cycle is ignored.

    Returns:
        Oscillation, each field (...,).
    """
    y = np.asarray(y, dtype=float)
    finite = np.isfinite(y).all(axis=-1)
    y = np.where(finite[..., None], y, 0.0)
    scale = np.ptp(y, axis=-1, keepdims=True)
    y = y[..., int(settle * y.shape[-1]) :]
    n = y.shape[-1]
    t = np.arange(n) * dt
    sign = np.sign(np.diff(y, axis=-1))
    before = np.maximum.accumulate(np.where(sign != 0, np.arange(n - 1), 0), axis=-1)
    sign = np.take_along_axis(sign, before, axis=-1)
    turn = np.zeros(y.shape, dtype=bool)
    turn[..., 1:-1] = sign[..., :-1] * sign[..., 1:] < 0
    last = np.maximum.accumulate(np.where(turn, np.arange(n), -1), axis=-1)
    prev = np.concatenate([np.full(y.shape[:-1] + (1,), -1), last[..., :-1]], axis=-1)
    y_prev = np.take_along_axis(y, np.maximum(prev, 0), axis=-1)
    valid = turn & (prev >= 0) & (np.abs(y - y_prev) > floor * scale)
    count = valid.sum(axis=-1)
    # Least squares of log(amplitude) on t over the valid half-cycles.
    w = valid / np.maximum(count, 1)[..., None]
    log_amp = np.log(np.where(valid, np.abs(y - y_prev), 1.0))
    tc = t - (w * t).sum(axis=-1, keepdims=True)
    slope = (w * tc * log_amp).sum(axis=-1) / np.maximum((w * tc**2).sum(axis=-1), 1e-300)
    peaks = valid & (y > y_prev)
    n_peaks = peaks.sum(axis=-1)
    first = np.argmax(peaks, axis=-1)
    final = n - 1 - np.argmax(peaks[..., ::-1], axis=-1)
    period = np.where(n_peaks >= 2, (final - first) * dt / np.maximum(n_peaks - 1, 1), np.nan)
    oscillates = (count >= 3) & (n_peaks >= 2)
    ratio = np.where(oscillates, np.exp(slope * np.nan_to_num(period)), 0.0)
    return Oscillation(sustained=(ratio >= decay_ratio) | ~finite, ratio=ratio, period=period)


# A search as a generator: it yields the gains of its next call, (n,), is sent their traces,
# (n, T) or (n, c, T), and returns (ku, tu). `ultimate_gain` drives one through `simulate`;
# `run_zn_many` drives many in lockstep, every search's call of a round in one engine call.
Search = Generator[np.ndarray, np.ndarray, tuple[float, float]]


def gain_search(dt: float, kp_start: float, kp_step: float, config: ZNConfig) -> Search:
    """The search of `ultimate_gain`, one call's gains at a time: see there.

    Yields:
        kps (n,): the gains of the next call; send their traces back.

    Returns:
        (ku, tu), as `ultimate_gain`.

    Raises:
        ZNError: as `ultimate_gain`.
    """

    def verdict(kps, traces):
        traces = np.asarray(traces)
        osc = analyse(
            traces.reshape(len(kps), -1, traces.shape[-1]), dt, config.decay_ratio, config.settle
        )
        hit = osc.sustained.any(axis=-1)
        i = int(np.argmax(hit))
        # The period of the least damped channel: the mode that went unstable.
        return hit, i, osc.period[i, np.argmax(osc.ratio[i])]

    n, lo, hi, tu, rung = config.candidates, 0.0, None, None, 0
    while hi is None or hi - lo > config.precision * hi:
        if hi is not None:  # k-section of the bracket
            kps = np.linspace(lo, hi, n + 2)[1:-1]
        elif rung < config.max_rungs:  # the next rungs of the ladder
            kps = kp_start + kp_step * np.arange(rung, min(rung + n, config.max_rungs))
            rung += n
        else:
            raise ZNError(
                f"no sustained oscillation up to Kp = {lo:g}: "
                "raise zn.max_rungs, zn.rung or zn.kp_step"
            )
        hit, i, period = verdict(kps, (yield kps))
        if hit.any():
            lo, hi, tu = (kps[i - 1] if i else lo), kps[i], period
        else:
            lo = kps[-1]
    if not np.isfinite(tu):  # the bracket closed on a simulation that blew up: no period
        raise ZNError(f"the P loop at Kp = {hi:g} diverged before its period could be measured")
    return float(hi), float(tu)


def ultimate_gain(
    simulate: Simulate, dt: float, kp_start: float, kp_step: float, config: ZNConfig
) -> tuple[float, float]:
    """Ku and Tu of a P loop: the paper's Algorithm 1, then k-section of the bracket.

    Args:
        simulate: kps (n,) -> responses (n, T), or (n, c, T) for c channels (modes) of which
            any one sustaining counts.
        dt: the responses' sample period, s.
        kp_start: the ladder's first gain.
        kp_step: the ladder's fixed step.
        config: candidates per call, ladder length, precision, decay criterion.

    Returns:
        (ku, tu): the lowest gain seen to sustain oscillation, within `precision` of the
        highest seen to decay, and the period there, s.

    Raises:
        ZNError: no rung up to the ladder's maximum sustains oscillation.
    """
    search = gain_search(dt, kp_start, kp_step, config)
    kps = next(search)
    while True:
        try:
            kps = search.send(simulate(kps))
        except StopIteration as done:
            return done.value


def zn_gains(ku: float, tu: float) -> tuple[float, float, float]:
    """Ziegler and Nichols' classic PID row: Kp = 0.6 Ku, Ki = 1.2 Ku/Tu, Kd = 0.075 Ku Tu."""
    return 0.6 * ku, 1.2 * ku / tu, 0.075 * ku * tu


def _joint_name(mj_model: mujoco.MjModel, j: int) -> str:
    return mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, int(j)) or f"joint {j}"


class Rig(NamedTuple):
    """One Z-N test on a model: the joints under the P loop, the joints held, and the start.

    Ids index the model's joints and actuators (as `model.Addresses` holds them), so that the
    test does not depend on what a model calls its joints.
    """

    tested: np.ndarray  # (k,) joint ids under the P loop
    actuators: np.ndarray  # (k,) the actuator driving each tested joint
    held: np.ndarray  # (h,) joint ids held by a lag-free PD about their start angle
    hold_kp: np.ndarray  # (h,) N m/rad
    hold_kd: np.ndarray  # (h,) N m s/rad, added to each held joint's own damping
    qpos0: np.ndarray  # (nq,) the start, every tested and held joint at its test angle
    channels: np.ndarray  # (c, k) weights of the tested joints' angles in each trace


def loop_model(mj_model: mujoco.MjModel, rig: Rig) -> mujoco.MjModel:
    """A copy of the model as the test runs it.

    Contacts are off (the loop runs in the air: the ground would mask the oscillation). Each
    held joint's PD is written in as its spring (about its start angle) and extra damping. Each
    tested actuator gets a constant bias force that holds the start against gravity, a
    feedforward without lag, so that the loop oscillates about the start, where it is
    linearised. Without it the leg first falls until Kp times the error carries its weight
    (0.1 to 0.25 rad at the hip for the largest subject), and that large swing, decaying slowly,
    set the hip's antisymmetric mode oscillating at a Kp 14 % below the linear loop's.

    Raises:
        ZNError: a tested actuator is not a joint's torque source without bias (or affine bias).
    """
    m = copy.copy(mj_model)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    for j, kp, kd in zip(rig.held, rig.hold_kp, rig.hold_kd, strict=True):
        m.jnt_stiffness[j] = kp
        m.qpos_spring[m.jnt_qposadr[j]] = rig.qpos0[m.jnt_qposadr[j]]
        m.dof_damping[m.jnt_dofadr[j]] += kd
    mj_data = mujoco.MjData(m)
    mj_data.qpos[:] = rig.qpos0
    mujoco.mj_forward(m, mj_data)
    for j, a in zip(rig.tested, rig.actuators, strict=True):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a)) or f"{a}"
        if m.actuator_trntype[a] != int(mujoco.mjtTrn.mjTRN_JOINT) or m.actuator_trnid[a, 0] != j:
            raise ZNError(f"actuator {name!r} does not drive joint {_joint_name(m, j)!r}")
        if m.actuator_biastype[a] == int(mujoco.mjtBias.mjBIAS_NONE):
            m.actuator_biastype[a] = int(mujoco.mjtBias.mjBIAS_AFFINE)
            m.actuator_biasprm[a] = 0.0
        elif m.actuator_biastype[a] != int(mujoco.mjtBias.mjBIAS_AFFINE):
            raise ZNError(f"actuator {name!r} has a bias other than affine: not a torque source")
        # At rest qfrc_bias is gravity alone, and the held springs are at their rest angles.
        gear = m.actuator_gear[a, 0]
        m.actuator_biasprm[a, 0] += mj_data.qfrc_bias[m.jnt_dofadr[j]] / gear
    return m


class JointLoop(NamedTuple):
    """A rig's P loop as it runs: its model (`loop_model`), the tested joints' addresses, limits
    and references, the start, the channels, and the length in steps."""

    mj_model: mujoco.MjModel  # the loop model
    qadr: np.ndarray  # (k,) the tested joints' qpos addresses
    actuators: np.ndarray  # (k,) their actuators
    limit: np.ndarray  # (k,) their torque limits
    qref: np.ndarray  # (k,) the references: the first stepped, the others at their start
    qpos0: np.ndarray  # (nq,) the start
    channels: np.ndarray  # (c, k) weights of the tested joints' angles in each trace
    dt: float  # s
    steps: int

    def gains(self, kps: np.ndarray) -> np.ndarray:
        """(n, k, 3) PID gains (kp, 0, 0) for the gains kps (n,)."""
        gains = np.zeros((len(kps), len(self.qadr), 3))
        gains[..., 0] = np.asarray(kps, dtype=float)[:, None]
        return gains

    def native_loop(self):
        """The native engine's loop table; Kd = 0, so the filter's constant does not matter."""
        from exojax.engines.mujoco import native  # noqa: PLC0415

        return native.Loop(
            self.qadr, self.actuators, self.limit, self.qref[None], self.dt, 1.0, np.inf
        )

    def traces(self, qpos: np.ndarray, diverged: np.ndarray) -> np.ndarray:
        """Traces (n, c, T) from the native engine's qpos records (n, >= T, nq), recorded after
        each step, and which diverged (n,): sample k is the state before step k, NaN where the
        simulation diverged (failed, warned, or a command that was not finite)."""
        n = len(qpos)
        q = np.concatenate(
            [
                np.broadcast_to(self.qpos0, (n, 1, len(self.qpos0))),
                qpos[:, : max(self.steps - 1, 0)],
            ],
            1,
        )
        q = q[..., self.qadr].swapaxes(0, 1)
        q[:, diverged] = np.nan
        return np.einsum("ck,tnk->nct", self.channels, q)


def joint_loop(mj_model: mujoco.MjModel, rig: Rig, step: float, duration: float) -> JointLoop:
    """The rig's P loop on `loop_model` of `mj_model` (left unchanged): the reference of the
    first tested joint steps by `step` from its start, for `duration` s."""
    m = loop_model(mj_model, rig)
    qadr = m.jnt_qposadr[rig.tested]
    qref = rig.qpos0[qadr].copy()
    qref[0] += step
    return JointLoop(
        mj_model=m,
        qadr=qadr,
        actuators=np.asarray(rig.actuators),
        limit=np.array([model.torque_limit(m, a) for a in rig.actuators]),
        qref=qref,
        qpos0=rig.qpos0,
        channels=rig.channels,
        dt=float(m.opt.timestep),
        steps=int(round(duration / m.opt.timestep)),
    )


def _runs_native(loop: JointLoop) -> bool:
    from exojax.engines.mujoco import native  # noqa: PLC0415

    return native.supports(loop.mj_model) and native.available()


def make_joint_loop(mj_model: mujoco.MjModel, rig: Rig, step: float, duration: float) -> Simulate:
    """`simulate` for a rig on any model whose tested hinge joints each drive an actuator.

    The tested joints run the real PID law with gains (kp, 0, 0), saturated at the torque limit,
    on `loop_model`; the reference of the first steps by `step` from its start and the others
    stay at theirs, so that every mode of the group is excited (stepping a left and right joint
    alike would leave their antisymmetric mode at rest).

    Args:
        mj_model: the model (left unchanged: the loop runs on a copy).
        rig: the tested and held joints, the holding gains and the start.
        step: the first tested joint's reference step, rad.
        duration: length of each simulation, s.

    Returns:
        simulate: kps (n,) -> traces (n, c, T), rad, sampled before each physics step; nan
        for a simulation that failed.
    """
    return loop_simulate(joint_loop(mj_model, rig, step, duration))


def loop_simulate(loop: JointLoop) -> Simulate:
    """`simulate` for a joint loop: on the native loop where it runs, else on NumPy's."""
    m, qadr, acts, qpos0 = loop.mj_model, loop.qadr, loop.actuators, loop.qpos0

    def simulate(kps: np.ndarray) -> np.ndarray:
        gains = loop.gains(kps)
        n = len(gains)
        if _runs_native(loop):
            from exojax.engines.mujoco import native  # noqa: PLC0415

            # The whole run in one native call.
            out = native.run(
                m, loop.native_loop(), gains, qpos0, np.zeros(m.nv), loop.steps, record=("qpos",)
            )
            return loop.traces(out.records["qpos"], out.diverged)
        sims = batch.Batch(m, nsim=n, nthread=0)
        qpos, qvel, act, ctrl = (sims.bind(f) for f in ("qpos", "qvel", "act", "ctrl"))
        qpos[:], qvel[:], act[:], ctrl[:] = qpos0, 0.0, 0.0, 0.0
        state = pid.init(loop.qref - qpos[:, qadr])
        q = np.empty((loop.steps, n, len(qadr)))
        failed = np.zeros(n, dtype=bool)
        for k in range(loop.steps):
            q[k] = qpos[:, qadr]
            # Kd = 0, so the derivative filter's time constant does not matter.
            u, state = pid.step(state, loop.qref - q[k], gains, loop.limit, loop.dt, 1.0)
            ctrl[:, acts] = u
            try:
                sims.step(np.flatnonzero(~failed) if failed.any() else None)
            except batch.SimulationError as err:
                failed[err.ids] = True
        q[:, failed] = np.nan
        return np.einsum("ck,tnk->nct", loop.channels, q)

    return simulate


class ZNTest(NamedTuple):
    """One joint kind's Z-N test as derived for a model: its rig, its ladder and its length."""

    rig: Rig
    kp_start: float  # N m/rad
    kp_step: float  # N m/rad
    duration: float  # s


def zn_pose(mj_model: mujoco.MjModel, adr: model.Addresses, config: ZNConfig) -> np.ndarray:
    """The six joints' angles (6,), rad, during the test: `config.pose` per kind, or each
    joint `config.pose_fraction` of the way through its range (its qpos0 if it has none).

    Raises:
        ZNError: a given pose lies outside a joint's range.
    """
    lo, hi = mj_model.jnt_range[adr.joint].T
    limited = mj_model.jnt_limited[adr.joint].astype(bool)
    if not config.pose:
        return np.where(limited, lo + config.pose_fraction * (hi - lo), mj_model.qpos0[adr.qpos])
    pose = np.tile(np.asarray(config.pose, dtype=float), 2)
    outside = limited & ((pose < lo) | (pose > hi))
    if outside.any():
        i = int(np.argmax(outside))
        raise ZNError(
            f"zn.pose {JOINT_KINDS[i % 3]} {pose[i]:g} rad is outside the range "
            f"{lo[i]:g}..{hi[i]:g} rad of joint {_joint_name(mj_model, adr.joint[i])!r}"
        )
    return pose


def joint_inertia(mj_model: mujoco.MjModel, qpos: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """Each dof's inertia with every other dof locked (k,), kg m^2: the diagonal of the joint-space
    mass matrix at `qpos` (nq,), armature included."""
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = qpos
    mujoco.mj_forward(mj_model, mj_data)
    mass = np.zeros((mj_model.nv, mj_model.nv))
    mujoco.mj_fullM(mj_model, mj_data, mass)
    return np.diag(mass)[dofs]


def holding_pd(
    inertia: np.ndarray, damping: np.ndarray, frequency: float, damping_ratio: float
) -> tuple[np.ndarray, np.ndarray]:
    """The PD that gives each joint natural frequency `frequency` (rad/s) and damping ratio
    `damping_ratio` on its inertia (k,), kg m^2, its own damping (k,), N m s/rad, counted in.

    Returns:
        (kp (k,) N m/rad, kd (k,) N m s/rad), kd added to the joint's damping (never negative).
    """
    kp = inertia * frequency**2
    kd = np.maximum(2 * damping_ratio * inertia * frequency - damping, 0.0)
    return kp, kd


def actuator_lag(mj_model: mujoco.MjModel, actuators: np.ndarray) -> np.ndarray:
    """Each actuator's first-order time constant (k,), s.

    Raises:
        ZNError: an actuator has no first-order lag (dyntype filter or filterexact).
    """
    lagged = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))
    for a in actuators:
        if mj_model.actuator_dyntype[a] not in lagged or mj_model.actuator_dynprm[a, 0] <= 0:
            name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(a))
            raise ZNError(
                f"actuator {name or a!r} has no first-order lag (dyntype filter or filterexact)"
                ", from which Z-N derives its ladder: set zn.kp_start, zn.kp_step, zn.duration"
            )
    return mj_model.actuator_dynprm[actuators, 0].copy()


def make_rig(
    mj_model: mujoco.MjModel,
    adr: model.Addresses,
    tested: np.ndarray,
    pose: np.ndarray,
    config: ZNConfig,
    channels: np.ndarray,
) -> Rig:
    """A rig at `pose` with the roles `tested` under test and the other roles held.

    The holds follow `holding_pd` on each joint's inertia at the pose (or `config.hold_kp`,
    `config.hold_kd` where given), the start is the model at rest in the pose.

    Args:
        mj_model: the exoskeleton model.
        adr: the six joints' addresses in role order.
        tested: (k,) role indices (`exojax.JOINT_NAMES` order) under test.
        pose: (6,) the joints' angles, rad.
        config: the holding settings.
        channels: (c, k) weights of the tested joints' angles in each trace.
    """
    tested = np.asarray(tested)
    held = np.array([r for r in range(6) if r not in set(tested.tolist())])
    qpos0, _ = model.initial_state(mj_model, pose)
    inertia = joint_inertia(mj_model, qpos0, adr.qvel)
    damping = mj_model.dof_damping[adr.qvel]
    hold_kp, hold_kd = holding_pd(
        inertia, damping, config.hold_frequency, config.hold_damping_ratio
    )
    hold_kp = np.tile(config.hold_kp, 2) if config.hold_kp else hold_kp
    hold_kd = np.tile(config.hold_kd, 2) if config.hold_kd else hold_kd
    return Rig(
        tested=adr.joint[tested],
        actuators=adr.actuator[tested],
        held=adr.joint[held],
        hold_kp=hold_kp[held],
        hold_kd=hold_kd[held],
        qpos0=qpos0,
        channels=np.asarray(channels, dtype=float),
    )


def plan(
    mj_model: mujoco.MjModel,
    kind: str,
    config: ZNConfig,
    adr: model.Addresses | None = None,
) -> ZNTest:
    """The Z-N test of one joint kind on the exoskeleton, every setting derived from the model.

    The left and right joint of `kind` ("hip", "knee" or "ankle") are under test and the other
    four held, all at `zn_pose`; the traces are the two joints' symmetric and antisymmetric
    motion, (left + right)/2 and (left - right)/2, each one mode family. The holds follow
    `holding_pd` on each joint's inertia at the pose, the ladder's start and step are
    `config.rung` times the lowest b/tau of the two tested joints (damping over actuator lag,
    Ku's scale), and the duration `config.periods` times the longer estimated period; each
    given in `config` is taken as it is.

    Args:
        mj_model: the exoskeleton model.
        kind: the joint kind under test.
        config: the Z-N settings.
        adr: the six joints' addresses in role order; looked up in `mj_model` if None.

    Returns:
        ZNTest.

    Raises:
        ZNError: a given pose outside a joint's range, or a ladder or duration to derive for a
            joint without damping or an actuator without a lag.
    """
    adr = adr or model.addresses(mj_model)
    i = JOINT_KINDS.index(kind)
    tested = np.array([i, i + 3])
    pose = zn_pose(mj_model, adr, config)
    # The traces: the two joints' symmetric and antisymmetric motion.
    rig = make_rig(mj_model, adr, tested, pose, config, np.array([[0.5, 0.5], [0.5, -0.5]]))
    qpos0 = rig.qpos0
    inertia = joint_inertia(mj_model, qpos0, adr.qvel)
    damping = mj_model.dof_damping[adr.qvel]
    kp_start = config.kp_start[i] if config.kp_start else None
    kp_step = config.kp_step[i] if config.kp_step else None
    duration = config.duration or None
    if None in (kp_start, kp_step, duration):
        b, tau = damping[tested], actuator_lag(mj_model, adr.actuator[tested])
        if (b <= 0).any():
            j = adr.joint[tested][np.argmax(b <= 0)]
            raise ZNError(
                f"joint {_joint_name(mj_model, j)!r} has no damping, from which Z-N derives its "
                "ladder: set zn.kp_start, zn.kp_step, zn.duration"
            )
        scale = float(np.min(b / tau))
        kp_start = kp_start or config.rung * scale
        kp_step = kp_step or config.rung * scale
        period = 2 * np.pi * np.sqrt(inertia[tested] * tau / b)
        duration = duration or config.periods * float(period.max())
    return ZNTest(rig, float(kp_start), float(kp_step), float(duration))


def make_p_loop(
    mj_model: mujoco.MjModel,
    kind: str,
    config: ZNConfig,
    adr: model.Addresses | None = None,
) -> Simulate:
    """`simulate` for the exoskeleton's `kind` loop as `plan` derives it: traces (n, 2, T)."""
    test = plan(mj_model, kind, config, adr)
    return make_joint_loop(mj_model, test.rig, config.step, test.duration)


def plans(
    mj_model: mujoco.MjModel,
    config: ZNConfig,
    adr: model.Addresses | None = None,
) -> dict[str, ZNTest]:
    """Every joint kind's test, {"hip": ZNTest, ...}: in milliseconds, with no simulation, so
    that a caller can check the settings against the model before anything runs or is written.

    Raises:
        ZNError: as `plan`.
    """
    adr = adr or model.addresses(mj_model)
    return {kind: plan(mj_model, kind, config, adr) for kind in JOINT_KINDS}


def _kind_result(ku: float, tu: float) -> dict:
    return {"ku": ku, "tu": tu, **dict(zip(GAIN_NAMES, zn_gains(ku, tu), strict=True))}


def run_zn(
    mj_model: mujoco.MjModel,
    config: ZNConfig | None = None,
    adr: model.Addresses | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Ku, Tu and Z-N gains of every joint kind: {"hip": {"ku", "tu", "kp", "ki", "kd"}, ...}.

    Args:
        mj_model: the exoskeleton model, for any supported subject.
        config: the Z-N settings; the defaults derive everything from the model.
        adr: the six joints' addresses in role order; looked up in `mj_model` if None.
        progress: called after each joint kind with (kinds done, kinds, {kind: Ku}).
    """
    config = config or default_zn_config()
    result = {}
    tests = plans(mj_model, config, adr)
    for kind, test in tests.items():
        simulate = make_joint_loop(mj_model, test.rig, config.step, test.duration)
        ku, tu = ultimate_gain(
            simulate, float(mj_model.opt.timestep), test.kp_start, test.kp_step, config
        )
        result[kind] = _kind_result(ku, tu)
        if progress is not None:
            progress(len(result), len(tests), {f"Ku {k}": r["ku"] for k, r in result.items()})
    return result


# Simulations a native call of the lockstep takes at most: 16 a thread on a 16-core host, while
# the call's MjData (about 14 MB each on the exoskeleton, mostly its arena, which stays largely
# untouched) and its qpos records (steps x nq doubles each, about 0.2 MB for the longest test)
# stay small. Each search's gains go whole into one call.
CALL_SIMULATIONS = 256


@dataclasses.dataclass(eq=False)
class _Slot:
    """One (model, joint kind) search of `run_zn_many`, in run_zn's order."""

    model: int
    kind: str
    loop: JointLoop | None = None
    search: Search | None = None
    kps: np.ndarray | None = None  # the gains it waits to be simulated
    result: tuple[float, float] | None = None
    error: ZNError | None = None

    def advance(self, traces: np.ndarray | None) -> None:
        """Send the traces of its gains (None: start it); keep its next gains, result or error."""
        try:
            self.kps = next(self.search) if traces is None else self.search.send(traces)
        except StopIteration as done:
            self.kps, self.result = None, done.value
        except ZNError as err:
            self.kps, self.error = None, err


def _layout(mj_model: mujoco.MjModel) -> tuple[int, ...]:
    """The sizes of what MjData holds, which the models of one native batch share."""
    sizes = ("nq", "nv", "nu", "na", "nbody", "ngeom", "npair", "nuserdata", "nsensordata")
    return tuple(getattr(mj_model, size) for size in sizes)


def _calls(slots: list[_Slot]) -> list[list[_Slot]]:
    """The round's native calls: the slots grouped by layout, packed up to CALL_SIMULATIONS."""
    groups: dict[tuple[int, ...], list[list[_Slot]]] = {}
    for slot in slots:
        calls = groups.setdefault(_layout(slot.loop.mj_model), [[]])
        if calls[-1] and sum(len(s.kps) for s in calls[-1]) + len(slot.kps) > CALL_SIMULATIONS:
            calls.append([])
        calls[-1].append(slot)
    return [call for calls in groups.values() for call in calls]


def _simulate_together(call: list[_Slot]) -> None:
    """One native call for every slot's gains, each on its loop model for its own length;
    each slot is sent its traces, as its own call would have made them."""
    from exojax.engines.mujoco import native  # noqa: PLC0415

    counts = [len(slot.kps) for slot in call]
    loops = [slot.loop for slot in call]
    out = native.run(
        [loop.mj_model for loop in loops],
        [loop.native_loop() for loop in loops],
        np.concatenate([loop.gains(slot.kps) for loop, slot in zip(loops, call, strict=True)]),
        np.stack([loop.qpos0 for loop in loops]),
        np.zeros((len(loops), loops[0].mj_model.nv)),
        np.repeat([loop.steps for loop in loops], counts),
        record=("qpos",),
        scenario=np.repeat(np.arange(len(call)), counts),
    )
    ends = np.cumsum(counts)
    for slot, end, count in zip(call, ends, counts, strict=True):
        rows = slice(end - count, end)
        slot.advance(slot.loop.traces(out.records["qpos"][rows], out.diverged[rows]))


def run_zn_many(
    mj_models: Sequence[mujoco.MjModel],
    config: ZNConfig | None = None,
    adrs: Sequence[model.Addresses | None] | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> list[dict]:
    """`run_zn` of every model, its results to the bit, with every (model x joint kind) search
    in lockstep.

    Each round, every unfinished search proposes its gains (`gain_search`) and one native call
    steps them all (one call per `CALL_SIMULATIONS` simulations and per layout of the models'
    data), each simulation on its search's loop model and for its search's own length
    (`native.run`'s steps per simulation): the C engine is deterministic per simulation, so
    each search is sent the traces its own call would have made. A search whose loop the native
    engine does not run (the native loop unavailable, or a model it does not support) runs on
    its own, as in `run_zn`.

    Args:
        mj_models: the exoskeleton models, any supported subjects.
        config: the Z-N settings, shared by every model; the defaults derive everything.
        adrs: each model's six joints' addresses in role order; None looks them up.
        progress: called as each model's last search ends, in model order within a round, with
            (models done, models, {"model": its index, "result": its result}).

    Returns:
        run_zn's result of each model, in order.

    Raises:
        ZNError: the error `[run_zn(m, config) for m in mj_models]` would raise first.
    """
    config = config or default_zn_config()
    mj_models = list(mj_models)
    adrs = [None] * len(mj_models) if adrs is None else list(adrs)
    if len(adrs) != len(mj_models):
        raise ValueError(f"one adr per model: got {len(adrs)} for {len(mj_models)} models")
    slots: list[_Slot] = []
    for i, (mj_model, adr) in enumerate(zip(mj_models, adrs, strict=True)):
        try:
            tests = plans(mj_model, config, adr)
        except ZNError as err:
            slots.append(_Slot(i, JOINT_KINDS[0], error=err))
            break
        for kind, test in tests.items():
            slot = _Slot(i, kind)
            slots.append(slot)
            try:
                slot.loop = joint_loop(mj_model, test.rig, config.step, test.duration)
            except ZNError as err:
                slot.error = err
                break
            slot.search = gain_search(slot.loop.dt, test.kp_start, test.kp_step, config)
            if _runs_native(slot.loop):
                slot.advance(None)
            else:  # one search at a time, as run_zn
                simulate, slot.search = loop_simulate(slot.loop), None
                try:
                    slot.result = ultimate_gain(
                        simulate, slot.loop.dt, test.kp_start, test.kp_step, config
                    )
                except ZNError as err:
                    slot.error = err
            if slot.error is not None:
                break
        if slots[-1].error is not None:
            break
    results: list[dict | None] = [None] * len(mj_models)
    done = 0
    while True:
        # Nothing after the first error in run_zn's order would have run.
        cut = next((k for k, slot in enumerate(slots) if slot.error is not None), len(slots))
        finished = []
        for i in range(len(mj_models)):
            own = [s for s in slots[:cut] if s.model == i]
            if results[i] is None and len(own) == len(JOINT_KINDS):
                finished += [i] if all(s.result is not None for s in own) else []
        for i in finished:
            results[i] = {s.kind: _kind_result(*s.result) for s in slots if s.model == i}
            done += 1
            if progress is not None:
                progress(done, len(mj_models), {"model": i, "result": results[i]})
        waiting = [slot for slot in slots[:cut] if slot.kps is not None]
        if not waiting:
            break
        for call in _calls(waiting):
            _simulate_together(call)
    if cut < len(slots):
        raise slots[cut].error
    return results


def zn_array(result: dict) -> np.ndarray:
    """run_zn's result as gains (3, 3): hip, knee, ankle x Kp, Ki, Kd."""
    return gainset.from_table(result, where="zn").values
