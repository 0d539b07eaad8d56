"""Ziegler-Nichols stage: the ultimate gain and period of each joint kind's P loop.

Ziegler, J. G. and Nichols, N. B. (1942), "Optimum settings for automatic controllers",
Trans. ASME 64, 759-768: with integral and derivative action off, raise the proportional gain
until the loop oscillates without decaying; that gain is Ku, the oscillation's period is Tu,
and a table turns them into PID gains. As in the paper's Algorithm 1, Kp climbs a ladder of
fixed steps after a small step in the reference, a batch of rungs side by side; k-section then
narrows the bracket [last decaying, first sustained] to a stated relative precision.

The search sees only `simulate(kps (n,)) -> traces (n, [c,] T)`, so it does not depend on the
model; `make_joint_loop` builds that callable on `mujoco.batch`, one simulation per gain.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import batch

from exojax import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES, model, pid

Simulate = Callable[[np.ndarray], np.ndarray]


class ZNError(RuntimeError):
    """No sustained oscillation was found within the ladder's maximum gain."""


@dataclasses.dataclass(frozen=True)
class ZNConfig:
    """What a Z-N search holds fixed. Per-kind tuples are ordered hip, knee, ankle."""

    step: float = 0.05  # rad: small, so the loop stays linear until it nears Ku
    # Mid-range, away from every joint limit (the knee's is -0.09 rad).
    pose: tuple[float, float, float] = (0.2, 0.4, 0.0)
    # N m/rad. On the exo Ku is near b/tau (damping over actuator lag: 200, 150, 50), so 32
    # rungs from these reach three times that, and a rung is 10 % of Ku or less.
    kp_start: tuple[float, float, float] = (20.0, 15.0, 5.0)
    kp_step: tuple[float, float, float] = (20.0, 15.0, 5.0)
    candidates: int = 32  # per batch call: the per-step Python work is shared, 32 cost 2x of 4
    max_rungs: int = 64
    precision: float = 0.01  # relative width of the final bracket
    duration: float = 6.0  # s: seven periods of the slowest loop (hip, Tu near 0.8 s)
    # Joints not under test are held by a lag-free PD, a joint spring-damper in the model copy
    # (damping is integrated implicitly, so it can be this stiff): about 100 rad/s and damping
    # ratio 0.7 on each joint's inertia at the pose (4.5, 0.86, 0.052 kg m^2). The leg then moves
    # as one rigid body at every test's frequency (7-31 rad/s), the single-joint loop the
    # paper's transfer functions describe; from 0.7 to 2 times this frequency Ku moves < 4 %.
    # Held through the lagged actuators, holds that stiff oscillated themselves, and with softer
    # ones the hip's Ku went from 190 to over 3000 (a knee mode) as the knee's hold halved.
    hold_kp: tuple[float, float, float] = (45000.0, 8600.0, 520.0)  # N m/rad
    hold_kd: tuple[float, float, float] = (630.0, 120.0, 7.3)  # N m s/rad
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

    def try_gains(kps):
        traces = simulate(kps)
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
            raise ZNError(f"no sustained oscillation up to Kp = {lo:g}: raise max_rungs or kp_step")
        hit, i, period = try_gains(kps)
        if hit.any():
            lo, hi, tu = (kps[i - 1] if i else lo), kps[i], period
        else:
            lo = kps[-1]
    if not np.isfinite(tu):  # the bracket closed on a simulation that blew up: no period
        raise ZNError(f"the P loop at Kp = {hi:g} diverged before its period could be measured")
    return float(hi), float(tu)


def zn_gains(ku: float, tu: float) -> tuple[float, float, float]:
    """Ziegler and Nichols' classic PID row: Kp = 0.6 Ku, Ki = 1.2 Ku/Tu, Kd = 0.075 Ku Tu."""
    return 0.6 * ku, 1.2 * ku / tu, 0.075 * ku * tu


def make_joint_loop(
    mj_model: mujoco.MjModel,
    tested: Sequence[str],
    pose: dict[str, float],
    config: ZNConfig,
    held: dict[str, tuple[float, float]] | None = None,
    qpos0: np.ndarray | None = None,
    channels: np.ndarray | None = None,
) -> Simulate:
    """`simulate` for any model whose hinge joints drive actuators of the same names.

    Contacts are off (the loop runs in the air: the ground would mask the oscillation). The
    `tested` joints run the real PID law with gains (kp, 0, 0), saturated at the ctrlrange; the
    reference of the first steps by `config.step` from `pose` and the others stay at it, so that
    every mode of the group is excited (stepping a left and right joint alike would leave their
    antisymmetric mode at rest). The `held` joints get a lag-free PD about `pose`, written into
    the model copy as a joint spring-damper.

    Args:
        mj_model: the model (left unchanged: the loop runs on a copy).
        tested: hinge joints under test, k of them.
        pose: joint name -> angle, rad, for every tested and held joint.
        config: step and duration.
        held: joint name -> (kp, kd) of its holding PD, N m/rad and N m s/rad.
        qpos0: (nq,) initial state; by default the model's qpos0 with `pose` set.
        channels: (c, k) weights of the tested joints' angles in each trace; identity if None.

    Returns:
        simulate: kps (n,) -> traces (n, c, T), rad, sampled before each physics step; nan
        for a simulation that failed.
    """
    held = held or {}
    joints = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in tested]
    acts = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, j) for j in tested]
    hold = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in held]
    if min(joints + acts + hold, default=-1) < 0:
        raise model.ModelError(f"model lacks a joint or actuator among {[*tested, *held]}")
    m = copy.copy(mj_model)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    for j, (name, (kp, kd)) in zip(hold, held.items(), strict=True):
        m.jnt_stiffness[j] = kp
        m.qpos_spring[m.jnt_qposadr[j]] = pose[name]
        m.dof_damping[m.jnt_dofadr[j]] += kd
    qadr = m.jnt_qposadr[joints]
    if qpos0 is None:
        qpos0 = m.qpos0.copy()
        qpos0[m.jnt_qposadr[joints + hold]] = [pose[j] for j in [*tested, *held]]
    qref = np.array([pose[j] for j in tested])
    qref[0] += config.step
    channels = np.eye(len(tested)) if channels is None else np.asarray(channels, dtype=float)
    limit = m.actuator_ctrlrange[acts, 1]
    dt, steps = float(m.opt.timestep), int(round(config.duration / m.opt.timestep))

    def simulate(kps: np.ndarray) -> np.ndarray:
        kps = np.asarray(kps, dtype=float)
        n = len(kps)
        gains = np.zeros((n, len(tested), 3))
        gains[..., 0] = kps[:, None]
        from exojax import native  # noqa: PLC0415

        if native.supports(m) and native.available():
            # The whole run in one native call; Kd = 0, so the filter's constant does not matter.
            loop = native.Loop(qadr, np.asarray(acts), limit, qref[None], dt, 1.0, np.inf)
            out = native.run(m, loop, gains, qpos0, np.zeros(m.nv), steps, record=("qpos",))
            # Recorded after each step; sample k is the state before step k.
            q = np.concatenate(
                [np.broadcast_to(qpos0, (n, 1, m.nq)), out.records["qpos"][:, :-1]], 1
            )
            q = q[..., qadr].swapaxes(0, 1)
            q[:, out.diverged] = np.nan  # failed, warned, or a command that was not finite
            return np.einsum("ck,tnk->nct", channels, q)
        sims = batch.Batch(m, nsim=n, nthread=0)
        qpos, qvel, act, ctrl = (sims.bind(f) for f in ("qpos", "qvel", "act", "ctrl"))
        qpos[:], qvel[:], act[:], ctrl[:] = qpos0, 0.0, 0.0, 0.0
        state = pid.init(qref - qpos[:, qadr])
        q = np.empty((steps, n, len(tested)))
        failed = np.zeros(n, dtype=bool)
        for k in range(steps):
            q[k] = qpos[:, qadr]
            # Kd = 0, so the derivative filter's time constant does not matter.
            u, state = pid.step(state, qref - q[k], gains, limit, dt, 1.0)
            ctrl[:, acts] = u
            try:
                sims.step(np.flatnonzero(~failed) if failed.any() else None)
            except batch.SimulationError as err:
                failed[err.ids] = True
        q[:, failed] = np.nan
        return np.einsum("ck,tnk->nct", channels, q)

    return simulate


def make_p_loop(mj_model: mujoco.MjModel, kind: str, config: ZNConfig) -> Simulate:
    """`simulate` for the exoskeleton: the left and right joint of `kind` ("hip", "knee" or
    "ankle") under test, the others held; traces (n, 2, T) are the two joints' symmetric and
    antisymmetric motion, (left + right)/2 and (left - right)/2, each one mode family."""
    tested = (f"{kind}_l", f"{kind}_r")
    pose = {j: config.pose[i % 3] for i, j in enumerate(JOINT_NAMES)}
    held = {
        j: (config.hold_kp[i % 3], config.hold_kd[i % 3])
        for i, j in enumerate(JOINT_NAMES)
        if j not in tested
    }
    qpos0, _ = model.initial_state(mj_model, np.array([pose[j] for j in JOINT_NAMES]))
    return make_joint_loop(
        mj_model, tested, pose, config, held, qpos0, channels=np.array([[0.5, 0.5], [0.5, -0.5]])
    )


def run_zn(mj_model: mujoco.MjModel, config: ZNConfig | None = None) -> dict:
    """Ku, Tu and Z-N gains of every joint kind: {"hip": {"ku", "tu", "kp", "ki", "kd"}, ...}."""
    config = config or default_zn_config()
    result = {}
    for i, kind in enumerate(JOINT_KINDS):
        ku, tu = ultimate_gain(
            make_p_loop(mj_model, kind, config),
            float(mj_model.opt.timestep),
            config.kp_start[i],
            config.kp_step[i],
            config,
        )
        result[kind] = {"ku": ku, "tu": tu, **dict(zip(GAIN_NAMES, zn_gains(ku, tu), strict=True))}
    return result


def zn_array(result: dict) -> np.ndarray:
    """run_zn's result as gains (3, 3): hip, knee, ankle x Kp, Ki, Kd."""
    return np.array([[result[kind][g] for g in GAIN_NAMES] for kind in JOINT_KINDS])
