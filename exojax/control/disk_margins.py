"""Disk margins of the coupled six-joint loop, and of each joint's loop with the others closed.

The six joints are linearised together (`exojax.control.linear_loop.linearise` on a rig of
`exojax.control.rig.make_rig` with every joint under test and none held: contacts off, gravity
at the pose fed forward, the actuators' lags in the state; under the harness on the feet,
`exojax.control.stance`) at the poses of `exojax.control.margins`, sampled at the control
period with the command held (`margins.held_plant`), and closed by the diagonal PID of the run's
law with its transport delay (`margins.pid_response`, z^-delay per channel). The loop broken at
the joints' angles is

    L(z) = P(z) diag(z^-delay C_i(z)),    S = (I + L)^-1,    z = exp(j w T),

P the 6 x 6 plant from the motors' torques to the joints' angles. Under the ros2 law's velocity
form (`margins.VELOCITY_LAW`) each channel's derivative term acts on its joint's sampled velocity,
u = diag(C_i) e + diag(Kd_i) e_v, C_i = Kp + Ki T / (z - 1), e_v = -P_v u (P_v to the joints'
velocities); the loop broken at the angles, the velocity feedback closed, is then

    L(z) = z^-delay P(z) (I + z^-delay diag(Kd_i) P_v(z))^-1 diag(C_i(z)),

exact in the same framework: the perturbations still multiply the angles the controller reads.

Disk margins (Seiler, Packard and Gahinet, "An Introduction to Disk Margins", IEEE Control
Systems Magazine 40(5), 2020): a perturbation f_i = (1 + delta_i (1 - s)/2) / (1 - delta_i
(1 + s)/2), |delta_i| <= alpha, multiplying each channel (skew s; s = 0, the symmetric disk,
is what MATLAB's `diskmargin` and `TuningGoal.Margins` report) keeps the loop stable for every
alpha below

    alpha_max = 1 / max_w mu(S + (s - 1)/2 I),

mu the structured singular value for the uncertainty's structure. The coupled ("multiloop")
margin lets all six channels vary at once and independently (delta = diag(delta_1..delta_6),
complex scalars), so mu is bounded above by D-scaling, min over positive diagonal D of
sigma_max(D M D^-1), as MATLAB's `mussv` and SLICOT's AB13MD (which python-control's
`disk_margins` calls) bound it: a convex problem in log D (Sezginer and Overton, "The largest
singular value of e^X A e^-X is convex on convex sets of commuting matrices", IEEE TAC 35(2),
1990), started from Osborne's balancing of |M| and finished by BFGS. The loop-at-a-time margin of
joint i lets delta_i alone vary, the other loops closed: its mu is |S_ii + (s - 1)/2|. One
perturbation in every channel at once can destabilise a loop that no channel alone can, so the
coupled margin is never larger than the smallest loop-at-a-time one (and can be much smaller).

An alpha maps to a disk gain margin and a disk phase margin (Seiler et al., the disk's real axis
intercepts gamma_min, gamma_max and where it meets the unit circle): for s = 0,
DGM = 20 log10((2 + alpha) / (2 - alpha)) dB (the gain may move by that factor up or down,
infinite from alpha = 2), DPM = 2 atan(alpha / 2). Both hold together, not only each alone, and
are never larger than the classical margins of the same loop.

This module is pure: no files, no printing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import optimize

from exojax.body import addresses
from exojax.body.task import Task
from exojax.control import linear_loop, margins, stance
from exojax.control.rig import ZNConfig, default_zn_config, make_rig
from exojax.core import gainset
from exojax.core.joints import JOINT_NAMES

SKEW = 0.0  # the symmetric disk, MATLAB's default
OSBORNE_SWEEPS = 8  # balancing sweeps before BFGS: each is cheap and starts it near the optimum
MAX_OSBORNE_STEP = 5.0  # in log D per sweep


class DiskMargin(NamedTuple):
    """One disk margin: its alpha, what it allows in gain and phase, and where it is set."""

    disk_margin: float  # alpha_max; inf where no perturbation of this kind destabilises
    gain_margin_db: float  # the gain may move by this factor up or down; inf from alpha 2 (s 0)
    phase_margin_deg: float  # and the phase by this much, at the same time
    frequency_hz: float  # where mu peaks; nan where it is 0 everywhere


class LoopDiskMargins(NamedTuple):
    """The disk margins of one linearised multi-joint loop."""

    coupled: DiskMargin  # every channel perturbed at once, independently
    loop_at_a_time: tuple[DiskMargin, ...]  # (k,): channel i alone, the others closed
    stable: bool  # the nominal closed loop's eigenvalues all inside the unit circle


def disk_gain_phase(alpha: float, skew: float = SKEW) -> tuple[float, float]:
    """The disk gain margin (dB) and disk phase margin (deg) of a disk margin `alpha`.

    The disk of f = (1 + delta (1 - s)/2) / (1 - delta (1 + s)/2), |delta| <= alpha, meets the
    real axis at gamma_min = (2 - alpha (1 - s)) / (2 + alpha (1 + s)) and gamma_max = (2 +
    alpha (1 - s)) / (2 - alpha (1 + s)) (Seiler et al. 2020): the gain margin is the smaller of
    1 / gamma_min and gamma_max (infinite where the disk reaches 0 or infinity). It holds
    e^{j phi} up to cos phi = (4 - alpha^2 (1 + s^2)) / (4 + alpha^2 (1 - s^2)), the phase
    margin (for s = 0, 2 atan(alpha / 2)).

    >>> [round(v, 6) for v in disk_gain_phase(1.0)]  # DGM 20 log10 3, DPM 2 atan(1/2)
    [9.542425, 53.130102]
    """
    if alpha <= 0.0:
        return 0.0, 0.0
    if not math.isfinite(alpha):
        return math.inf, math.inf
    g_min = (2 - alpha * (1 - skew)) / (2 + alpha * (1 + skew))
    below = 2 - alpha * (1 + skew)
    up = (2 + alpha * (1 - skew)) / below if below > 0 else math.inf
    down = 1 / g_min if g_min > 0 else math.inf
    gain = min(up, down)
    gm_db = 20 * math.log10(gain) if math.isfinite(gain) else math.inf
    cos_pm = (4 - alpha**2 * (1 + skew**2)) / (4 + alpha**2 * (1 - skew**2))
    return gm_db, math.degrees(math.acos(max(min(cos_pm, 1.0), -1.0)))


def _scaled_sigma(log_d: np.ndarray, m: np.ndarray) -> tuple[float, np.ndarray]:
    """sigma_max(D M D^-1), D = diag(exp(log_d)), and its gradient in log_d: sigma (|u|^2 -
    |v|^2), u and v the top singular pair (where sigma_max is simple)."""
    d = np.exp(log_d - log_d.mean())
    u, s, vh = np.linalg.svd(d[:, None] * m / d[None, :])
    return float(s[0]), s[0] * (np.abs(u[:, 0]) ** 2 - np.abs(vh[0]) ** 2)


def osborne(m: np.ndarray, sweeps: int = OSBORNE_SWEEPS) -> np.ndarray:
    """log D (..., k) balancing M (..., k, k): each off-diagonal row and column of D |M| D^-1 of
    equal 2-norm, Osborne's iteration, which minimises its Frobenius norm; a start for the
    D-scaling of `mu_upper_bound`, and a bound of mu already (sigma_max of the balanced M)."""
    a = np.abs(m) ** 2
    k = m.shape[-1]
    a = a * (1 - np.eye(k))
    log_d = np.zeros(m.shape[:-1])
    tiny = np.finfo(float).tiny
    for _ in range(sweeps):
        for i in range(k):
            scale = np.exp(2 * (log_d[..., i : i + 1] - log_d))  # d_i^2 / d_j^2
            row = (a[..., i, :] * scale).sum(-1)
            col = (a[..., :, i] / scale).sum(-1)
            # A row or column of zeros (a triangular M) wants D unbounded; the steps are kept
            # finite, BFGS goes on from there.
            step = 0.25 * (np.log(col + tiny) - np.log(row + tiny))
            log_d[..., i] += np.clip(step, -MAX_OSBORNE_STEP, MAX_OSBORNE_STEP)
    return log_d


def mu_upper_bound(m: np.ndarray, log_d: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """An upper bound of mu(M) for k complex scalar uncertainties: min over positive diagonal D of
    sigma_max(D M D^-1), by BFGS in log D from `log_d` (Osborne's balancing where not given).

    Args:
        m: (k, k) complex.
        log_d: (k,) a start.

    Returns:
        (the bound, log D (k,) where it was reached).

    A diagonal M has mu = its largest |m_ii|, which D-scaling reaches:

    >>> round(mu_upper_bound(np.diag([0.5, 2.0j]))[0], 12)
    2.0
    """
    m = np.asarray(m, dtype=complex)
    start = osborne(m) if log_d is None else np.asarray(log_d, dtype=float)
    best = _scaled_sigma(start, m)[0], start
    if len(m) == 1:
        return abs(complex(m[0, 0])), start
    found = optimize.minimize(
        _scaled_sigma, start, args=(m,), jac=True, method="BFGS", options={"gtol": 1e-10}
    )
    # sigma_max is not smooth where its top singular value repeats, which BFGS may stop short
    # of; the line search never raises it above the start, so the best of the two is kept.
    value = _scaled_sigma(found.x, m)[0]
    return (value, found.x) if value < best[0] else best


def frequency_grid(plant: linear_loop.LinearLoop) -> np.ndarray:
    """Angles per control period (F,): `margins`' grid, log-spaced up to pi (Nyquist), with the
    plant's pole angles added so that a sharp resonance is on it."""
    poles = np.abs(np.angle(np.linalg.eigvals(plant.a)))
    low = margins.GRID_LOW * np.pi
    return np.unique(
        np.concatenate(
            [np.geomspace(low, np.pi, margins.GRID_POINTS), poles[(poles > low) & (poles < np.pi)]]
        )
    )


def plant_matrix(plant: linear_loop.LinearLoop, theta) -> np.ndarray:
    """P(z) = c (zI - a)^-1 b (F, k, k) at z = exp(j theta), theta (F,) per control period."""
    z = np.exp(1j * np.atleast_1d(np.asarray(theta, dtype=float)))
    a, b, c = plant.a, plant.b, plant.c
    poles, vectors = np.linalg.eig(a)
    if np.linalg.cond(vectors) < 1e6:  # modal form: O(n) per point and entry
        left, right = c @ vectors, np.linalg.solve(vectors, b)
        return np.einsum("in,fn,nj->fij", left, 1 / (z[:, None] - poles), right)
    n = len(a)
    return c @ np.linalg.solve(
        z[:, None, None] * np.eye(n) - a, np.broadcast_to(b, (len(z), n, b.shape[1]))
    )


def open_loop(
    plant: linear_loop.LinearLoop,
    gains: np.ndarray,
    derivative_tau: float,
    delay: int,
    theta,
    law: str = "exojax",
) -> np.ndarray:
    """L(z) = P(z) diag(z^-delay C_i(z)) (F, k, k); `plant` already at the control period,
    `gains` (k, 3) Kp, Ki, Kd per channel."""
    z = np.exp(1j * np.atleast_1d(np.asarray(theta, dtype=float)))
    controller = np.stack(
        [
            z**-delay * margins.pid_response(g, z, plant.dt, derivative_tau, law)
            for g in np.asarray(gains, dtype=float)
        ],
        axis=-1,
    )
    if law != margins.VELOCITY_LAW:
        return plant_matrix(plant, theta) * controller[:, None, :]
    k = len(controller[0])
    kd = np.asarray(gains, dtype=float)[:, 2]
    inner = np.eye(k) + (z**-delay)[:, None, None] * kd[:, None] * plant_matrix(
        margins.velocity_plant(plant), theta
    )
    return plant_matrix(plant, theta) @ np.linalg.solve(inner, controller[:, :, None] * np.eye(k))


def sensitivity(loop_response: np.ndarray) -> np.ndarray:
    """S = (I + L)^-1 (F, k, k) of L (F, k, k)."""
    k = loop_response.shape[-1]
    return np.linalg.inv(np.eye(k) + loop_response)


def controller_realisation(
    gains, period: float, derivative_tau: float, delay: int, law: str = "exojax"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c, d) of one channel's z^-delay C(z) from the error to the applied command: the
    integral where Ki is not 0, the derivative where Kd is not 0, then the delay line.

    "exojax": Ki T z / (z - 1) = Ki T (1 + 1 / (z - 1)) and Kd (a / T) (z - 1) / (z - (1 - a))
    = Kd (a / T) (1 - a / (z - (1 - a))); "ros2": Ki T / (z - 1) and Kd (z - 1) / (T z) =
    (Kd / T) (1 - 1 / z) (`margins.pid_response`); `margins.VELOCITY_LAW`: Ki T / (z - 1), its
    Kd acting on the velocity (`closed_loop`'s), not here.
    """
    gains, derivative_tau = margins.filter_of(gains, derivative_tau)  # the channel's own Tf
    kp, ki, kd = (float(g) for g in gains)
    if law == margins.VELOCITY_LAW:
        kd, law = 0.0, "ros2"
    poles, outs, direct = [], [], kp
    if ki != 0.0:
        poles.append(1.0)
        outs.append(ki * period)
        direct += ki * period if law != "ros2" else 0.0
    if kd != 0.0:
        if law == "ros2":
            poles.append(0.0)
            outs.append(-kd / period)
            direct += kd / period
        else:
            alpha = period / (derivative_tau + period)
            poles.append(1.0 - alpha)
            outs.append(-kd * alpha**2 / period)
            direct += kd * alpha / period
    nc = len(poles)
    a = np.zeros((nc + delay, nc + delay))
    b = np.zeros((nc + delay, 1))
    a[:nc, :nc] = np.diag(poles)
    b[:nc, 0] = 1.0
    c_pid, d_pid = np.array(outs)[None], np.array([[direct]])
    if delay == 0:
        return a, b, c_pid.reshape(1, nc), d_pid
    # The delay line: slot 0 takes the PID's output, each update moves it one slot on.
    a[nc, :nc], b[nc, 0] = c_pid, direct
    for k in range(1, delay):
        a[nc + k, nc + k - 1] = 1.0
    c = np.zeros((1, nc + delay))
    c[0, -1] = 1.0
    return a, b, c, np.zeros((1, 1))


def closed_loop(
    plant: linear_loop.LinearLoop,
    gains: np.ndarray,
    derivative_tau: float,
    delay: int,
    law: str = "exojax",
) -> np.ndarray:
    """The state transition of the multi-joint loop closed by the diagonal PID (e = -y about the
    pose): the plant's state, then each channel's controller and delay line."""
    blocks = [
        controller_realisation(g, plant.dt, derivative_tau, delay, law)
        for g in np.asarray(gains, dtype=float)
    ]
    sizes = [len(blk[0]) for blk in blocks]
    n, k, nk = len(plant.a), len(blocks), sum(sizes)
    ak, bk = np.zeros((nk, nk)), np.zeros((nk, k))
    ck, dk = np.zeros((k, nk)), np.zeros((k, k))
    # The velocity form: Kd e_v enters each channel beside its PID's output, before the delay.
    bv, dv = np.zeros((nk, k)), np.zeros((k, k))
    at = 0
    for i, (a, b, c, d) in enumerate(blocks):
        span = slice(at, at + sizes[i])
        ak[span, span], bk[span, i], ck[i, span], dk[i, i] = a, b[:, 0], c[0], d[0, 0]
        if law == margins.VELOCITY_LAW:
            kd = float(np.asarray(gains, dtype=float)[i, 2])
            if delay:  # slot 0 of the channel's delay line, after its PID's states
                bv[at + sizes[i] - delay, i] = kd
            else:
                dv[i, i] = kd
        at += sizes[i]
    m = np.zeros((n + nk, n + nk))
    m[:n, :n] = plant.a - plant.b @ dk @ plant.c
    m[:n, n:] = plant.b @ ck
    m[n:, :n] = -bk @ plant.c
    m[n:, n:] = ak
    if law == margins.VELOCITY_LAW:
        cv = margins.velocity_plant(plant).c
        m[:n, :n] -= plant.b @ dv @ cv
        m[n:, :n] -= bv @ cv
    return m


def _peak(f, theta: np.ndarray, i: int, value: float, refine: bool) -> tuple[float, float]:
    """The peak `value` of `f` on the grid `theta` at index `i`, and its angle; with `refine`,
    the maximum of `f` between the grid's neighbours of that point (bounded scalar search)."""
    best = float(value), float(theta[i])
    lo, hi = theta[max(i - 1, 0)], theta[min(i + 1, len(theta) - 1)]
    if not refine or value == 0.0 or hi <= lo:
        return best
    found = optimize.minimize_scalar(
        lambda t: -f(t), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * hi}
    )
    return max(best, (float(-found.fun), float(found.x)))


def _margin(peak: float, theta: float, period: float, skew: float) -> DiskMargin:
    alpha = 1.0 / peak if peak > 0 else math.inf
    gm, pm = disk_gain_phase(alpha, skew)
    hz = theta / (2 * np.pi * period) if peak > 0 else math.nan
    return DiskMargin(alpha, gm, pm, hz)


def coupled_peak(balanced: np.ndarray) -> tuple[int, float, np.ndarray]:
    """The grid point where the D-scaled bound of mu over M (F, k, k) peaks: (its index, the
    bound, its log D). Osborne's bound, cheap for the whole grid, is refined by BFGS from the
    largest down until it falls below the best refined one: a refined bound never exceeds
    Osborne's, so no point left unrefined can be the peak."""
    log_d = osborne(balanced)
    d = np.exp(log_d)
    cheap = np.linalg.svd(d[..., :, None] * balanced / d[..., None, :], compute_uv=False)[:, 0]
    best = (-1, -math.inf, log_d[0])
    for i in np.argsort(cheap)[::-1]:
        if cheap[i] <= best[1]:
            break
        value, at = mu_upper_bound(balanced[i], log_d[i])
        if value > best[1]:
            best = (int(i), value, at)
    return best


def loop_disk_margins(
    loop: linear_loop.LinearLoop,
    gains,
    derivative_tau: float,
    control_every: int = 1,
    delay: int = 0,
    law: str = "exojax",
    skew: float = SKEW,
    refine: bool = True,
    theta: np.ndarray | None = None,
) -> LoopDiskMargins:
    """The coupled and loop-at-a-time disk margins of a multi-joint loop under a diagonal PID.

    Args:
        loop: the joints' plant at the physics step (k inputs, k outputs, in pairs).
        gains: (k, 3) Kp, Ki, Kd per channel.
        derivative_tau: the derivative filter's time constant, s ("exojax" law).
        control_every: physics steps per control update, the command held between.
        delay: transport delay, whole control periods.
        law: the controller's law, "exojax" or "ros2" (`margins.pid_response`).
        skew: the disk's skew s (0: symmetric).
        refine: search between grid points for each peak of mu; without, the grid's largest
            (as python-control's `disk_margins` reads its frequencies).
        theta: the grid, angles per control period in (0, pi]; `frequency_grid`'s by default.

    Returns:
        LoopDiskMargins; an unstable nominal loop has every margin 0.
    """
    if delay < 0:
        raise ValueError(f"delay must not be negative, got {delay}")
    plant = margins.held_plant(loop, control_every)
    gains = np.asarray(gains, dtype=float)
    k = len(gains)
    stable = bool(
        np.abs(np.linalg.eigvals(closed_loop(plant, gains, derivative_tau, delay, law))).max() < 1.0
    )
    if not stable:
        none = DiskMargin(0.0, 0.0, 0.0, math.nan)
        return LoopDiskMargins(none, (none,) * k, False)
    shift = 0.5 * (skew - 1.0) * np.eye(k)

    def balanced(theta):
        return sensitivity(open_loop(plant, gains, derivative_tau, delay, theta, law)) + shift

    theta = frequency_grid(plant) if theta is None else np.asarray(theta, dtype=float)
    grid = balanced(theta)
    i, value, log_d = coupled_peak(grid)
    peak = _peak(lambda t: mu_upper_bound(balanced(t)[0], log_d)[0], theta, i, value, refine)
    coupled = _margin(*peak, plant.dt, skew)
    each = []
    for ch in range(k):
        values = np.abs(grid[:, ch, ch])
        at = int(np.argmax(values))
        peak = _peak(lambda t, ch=ch: abs(balanced(t)[0, ch, ch]), theta, at, values[at], refine)
        each.append(_margin(*peak, plant.dt, skew))
    return LoopDiskMargins(coupled, tuple(each), True)


def linearise_coupled(
    task: Task, poses: np.ndarray, zn_config: ZNConfig | None = None
) -> list[linear_loop.LinearLoop]:
    """The six joints' loop at each pose (6 inputs, 6 outputs in role order), none held: the legs
    in the air (the Z-N rig's), or, where they bear the weight (`addresses.legs_bear_weight`),
    the body at rest on its feet with all six holds swapped for the torques they carried
    (`exojax.control.stance`), as `margins.linearise_joints` linearises each joint alone."""
    zn_config = zn_config or default_zn_config()
    m, adr = task.mj_model, task.adr
    every = np.arange(len(JOINT_NAMES))

    def rig(pose):
        return make_rig(m, adr, every, pose, zn_config, np.eye(len(every)))

    if not addresses.legs_bear_weight(m):
        return [linear_loop.linearise(m, rig(pose)) for pose in poses]
    rests = stance.stands_at_rest(m, adr, poses, zn_config)
    return [
        stance.linearise(m, rig(pose), stand, qpos)
        for pose, (stand, qpos) in zip(poses, rests, strict=True)
    ]


def disk_margins(
    task: Task,
    gains,
    period: float,
    phases=margins.PHASES,
    control_every: int = 1,
    delay: int = 0,
    zn_config: ZNConfig | None = None,
) -> dict:
    """The coupled and loop-at-a-time disk margins of a gain set, the worst over the poses.

    Args:
        task: the tracking task (its model, reference, law and derivative filter).
        gains: a `GainSet` or (K, 3) array (K = 3 joint kinds or 6 joints); (K, 4) with each
            group's filter Tf, each channel linearised with its own (`margins.filter_of`).
        period: the gait cycle's period, s.
        phases: fractions of the cycle at which the six-joint loop is linearised.
        control_every: physics steps per control update, the command held between.
        delay: transport delay, whole control periods.
        zn_config: the rig's settings (`exojax.control.rig.ZNConfig`).

    Returns:
        {"skew", "coupled": {"disk_margin", "gain_margin_db", "phase_margin_deg",
        "frequency_hz", "pose"}, "loop_at_a_time": {joint: the same}, "stable"}: the poses as
        fractions of the gait cycle; a margin (and its frequency) None where infinite.
    """
    per_joint = gainset.coerce(gains).per_joint()
    loops = linearise_coupled(task, margins.gait_poses(task, period, phases), zn_config)
    tau, law = task.control.derivative_tau, margins.law_of(task)
    found = [loop_disk_margins(loop, per_joint, tau, control_every, delay, law) for loop in loops]
    worst = int(np.argmin([f.coupled.disk_margin for f in found]))
    each = {}
    for j, name in enumerate(JOINT_NAMES):
        at = int(np.argmin([f.loop_at_a_time[j].disk_margin for f in found]))
        each[name] = _entry(found[at].loop_at_a_time[j], phases[at])
    return {
        "skew": SKEW,
        "coupled": _entry(found[worst].coupled, phases[worst]),
        "loop_at_a_time": each,
        "stable": all(f.stable for f in found),
    }


def _entry(margin: DiskMargin, pose: float) -> dict:
    return {
        "disk_margin": _finite_or_none(margin.disk_margin),
        "gain_margin_db": _finite_or_none(margin.gain_margin_db),
        "phase_margin_deg": _finite_or_none(margin.phase_margin_deg),
        "frequency_hz": _finite_or_none(margin.frequency_hz),
        "pose": float(pose),
    }


def of_task(task: Task, gains, period: float, zn_config: ZNConfig | None = None) -> dict:
    """`disk_margins` of `gains` in the task's own loop: its rate and delay (`margins.of_task`)."""
    return disk_margins(
        task,
        gains,
        period,
        control_every=task.loop.control_every,
        delay=task.loop.delay_periods,
        zn_config=zn_config,
    )


def worst_loop_at_a_time(report: dict) -> dict:
    """The loop-at-a-time entry with the smallest disk margin, with its "joint"."""
    name = min(
        report["loop_at_a_time"],
        key=lambda j: _or_inf(report["loop_at_a_time"][j]["disk_margin"]),
    )
    return dict(report["loop_at_a_time"][name], joint=name)


def summary(report: dict) -> str:
    """`disk DGM/DPM 5.1 dB 32 deg coupled, 7.4 dB 42 deg loop-at-a-time (knee_l)`, or
    `disk: unstable (...)` where the six-joint loop's nominal closed loop is."""
    if not report["stable"]:
        return "disk: unstable (the coupled linearised loop has a pole outside the unit circle)"
    one = worst_loop_at_a_time(report)

    def text(entry):
        gm, pm = entry["gain_margin_db"], entry["phase_margin_deg"]
        return (
            f"{'inf' if gm is None else f'{gm:.1f}'} dB {'inf' if pm is None else f'{pm:.0f}'} deg"
        )

    return (
        f"disk DGM/DPM {text(report['coupled'])} coupled, {text(one)} loop-at-a-time "
        f"({one['joint']})"
    )


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def _or_inf(value):
    return math.inf if value is None else value
