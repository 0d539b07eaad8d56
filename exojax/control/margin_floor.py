"""A floor under the stability margins, as a penalty factor on the tuner's fitness.

ITAE alone keeps falling as the gains approach the stability edge, so the best set by ITAE can
leave a loop with a few degrees of phase margin. With a floor (`[control] min_gain_margin_db`,
`min_phase_margin_deg`; the usual design floors are 6 dB and 30 deg, Franklin, Powell and
Emami-Naeini, "Feedback Control of Dynamic Systems", as `exojax.control.margins` cites) each joint
kind's fitness is its ITAE times a factor

    f = 1 + WEIGHT (s_gm + s_pm),    s_pm = clip((PM_floor - PM) / PM_floor, 0, 1),

s_gm likewise in dB, PM and GM the worst margins of the kind's loops over the poses (and both
legs where the kind's set is shared), and s = 1 for each floor where any of those loops is
unstable: f is 1 where the floors are met and grows with the shortfall. An L1 penalty like this
one keeps the optimum on the floor only where its weight exceeds what ITAE gains per unit of
margin given up; WEIGHT is a choice, not that bound (`[control] margin_floor_weight` sets
another), so a set a little below a floor can still win where its ITAE is far lower (in the
reduced methods study, 1 or 2 of each method's 10 sets ended at 27.6 to 30 deg against a 30 deg
floor). `result.json`'s `margin_floor.met` tells.

The loops are those of `exojax.control.margins`, which do not depend on the gains: each joint's
plant at each pose is linearised and sampled at the control period once
(`margins.linearise_joints`, `margins.held_plant`), and z^-delay P(z) kept on one frequency
grid. For a batch of gain sets the open loop is then three multiply-adds per point,
L = (Kp + Ki I(z) + Kd D(z)) z^-d P(z), and the crossings are read from the grid by
interpolation (log |L| linear in between points, the phase linear), where `margins.loop_margins`
refines each on the curve itself: the two agree to within 0.001 dB and 0.001 deg on stable loops
of the paper's model and 0.02 on unstable ones (`tests/test_margin_floor.py` holds them to
0.05). Stability is read from the closed loop's eigenvalues, batched: its matrix is affine in
the gains.

Where each set carries its groups' filter Tf (`[control] tune_derivative_tau`, gains (n, K, 4)),
Kd's term is computed per set, Kd D_alpha(z) z^-d P(z) with alpha = T / (Tf + T), and the closed
loop, affine in Kp, Ki, Kd, alpha and Kd alpha (`margins.closed_loop`'s entries are), is built
from those parts: each loop held by its own group's filter.

This module is pure: no files, no printing.
"""

from __future__ import annotations

import concurrent.futures
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from exojax.body.task import Task
from exojax.control import margins
from exojax.control.rig import ZNConfig
from exojax.core.joints import JOINT_NAMES

WEIGHT = 10.0  # the factor's growth per unit of relative shortfall (see the module docstring)
CHUNK = 64  # gain sets evaluated at once: bounds the (sets, joints, poses, frequencies) arrays


class Floor(NamedTuple):
    """The margins a set must keep; 0 switches a floor off."""

    min_gain_margin_db: float = 0.0
    min_phase_margin_deg: float = 0.0
    weight: float = WEIGHT  # the factor's growth per unit of shortfall (`[control]`'s)

    @property
    def on(self) -> bool:
        return self.min_gain_margin_db > 0 or self.min_phase_margin_deg > 0


class Worst(NamedTuple):
    """Each set's worst margins per gain group, (n, K) each, as `margins.margins` reads them."""

    gain_margin_db: np.ndarray  # inf: no phase crossover limits the gain
    phase_margin_deg: np.ndarray  # inf: |L| never crosses 1
    stable: np.ndarray  # bool: every loop of the group stable


class Loops(NamedTuple):
    """The plants of every joint at every pose, on one grid, ready for any gains.

    R joints (6, `JOINT_NAMES` order), Q poses, F frequencies, N the closed loop's states.
    """

    # (R, 3, Q F 2): L per unit of Kp (z^-d P(z)), of Ki (z^-d I(z) P(z), I(z) = T z / (z - 1))
    # and of Kd (z^-d D(z) P(z), D(z) = (alpha / T) (z - 1) / (z - (1 - alpha))), its real and
    # imaginary parts side by side, so that L is one matrix product per joint.
    responses: np.ndarray
    points: int  # F, the grid's
    closed_base: np.ndarray  # (R, Q, N, N) the closed loop at zero gains
    closed_per_gain: np.ndarray  # (3, R, Q, N, N) its change per unit of Kp, Ki, Kd
    integral_state: int  # the index of the error's integral in the closed loop's state
    # Where the filter's Tf is tuned (the "exojax" law; None otherwise): the grid's z (F,),
    # z^-d P(z) and z^-d I(z) P(z) (2, R, Q, F) complex, and the closed loop's parts (6, R, Q,
    # N, N), of 1, alpha, Kp, Ki, Kd and Kd alpha (`_tau_closed_loop`).
    z: np.ndarray | None = None
    plant: np.ndarray | None = None
    closed_tau: np.ndarray | None = None
    control_period: float = 0.0


def floor_of(control) -> Floor:
    """The floor a `task.ControlConfig` sets."""
    return Floor(
        float(control.min_gain_margin_db),
        float(control.min_phase_margin_deg),
        float(control.margin_floor_weight),
    )


def make_loops(
    task: Task,
    period: float,
    zn_config: ZNConfig | None = None,
    phases=margins.PHASES,
) -> Loops:
    """Each joint's loop at the gait's poses in the task's own loop (its control period and
    delay, as `margins.of_task`), linearised once.

    Args:
        task: the tracking task.
        period: the gait cycle's period, s.
        zn_config: how the other joints are held (`exojax.control.rig.ZNConfig`'s hold settings).
        phases: fractions of the cycle at which the loops are linearised.

    Returns:
        Loops.
    """
    every, delay = task.loop.control_every, task.loop.delay_periods
    plants = [
        [margins.held_plant(loop, every) for loop in row]
        for row in margins.linearise_joints(
            task, margins.gait_poses(task, period, phases), zn_config
        )
    ]
    theta = _grid([p for row in plants for p in row])
    z = np.exp(1j * theta)
    control_period = plants[0][0].dt
    tau, law = task.control.derivative_tau, margins.law_of(task)
    # Per unit of Kd, the plant's response to it: through the angle's C(z), or (the velocity
    # form) the plant's to the velocity, P_v(z).
    speed = None
    if law == margins.VELOCITY_LAW:
        integral = margins.pid_response((0.0, 1.0, 0.0), z, control_period, tau, law)
        derivative = None
        speed = np.array(
            [
                [z**-delay * margins.plant_response(margins.velocity_plant(p), z) for p in row]
                for row in plants
            ]
        )
    elif law == "ros2":  # control_toolbox's Pid: the integral a period late, a raw difference
        integral = margins.pid_response((0.0, 1.0, 0.0), z, control_period, tau, law)
        derivative = margins.pid_response((0.0, 0.0, 1.0), z, control_period, tau, law)
    else:
        alpha = control_period / (tau + control_period)
        integral = control_period * z / (z - 1)
        derivative = (alpha / control_period) * (z - 1) / (z - (1 - alpha))
    response = np.array([[z**-delay * margins.plant_response(p, z) for p in row] for row in plants])
    size = max(len(p.a) for row in plants for p in row)
    affine = np.array(
        [[_affine_closed_loop(_padded(p, size), tau, delay, law) for p in row] for row in plants]
    )
    on_kd = speed if speed is not None else response * derivative
    per_gain = np.stack([response, response * integral, on_kd], axis=1)
    tuned = {}
    if task.control.tune_derivative_tau and law == "exojax":
        tuned = {
            "z": z,
            "plant": np.stack([response, response * integral]),
            "closed_tau": np.moveaxis(
                np.array(
                    [[_tau_closed_loop(_padded(p, size), delay) for p in row] for row in plants]
                ),
                2,
                0,
            ),
            "control_period": control_period,
        }
    return Loops(
        responses=np.stack([per_gain.real, per_gain.imag], axis=-1)
        .reshape(len(plants), 3, -1)
        .astype(np.float32),
        points=len(theta),
        closed_base=affine[:, :, 0],
        closed_per_gain=np.moveaxis(affine[:, :, 1:], 2, 0),
        integral_state=size,
        **tuned,
    )


def _tau_closed_loop(plant, delay: int) -> np.ndarray:
    """(6, N, N): `margins.closed_loop` of the "exojax" law (with its integral state) as
    B0 + alpha B_alpha + Kp A_p + Ki A_i + Kd (A_d + alpha A_da), read from evaluations at two
    filters (alpha = 1/2 and about 1/4): its entries are affine in Kp, Ki, alpha and Kd alpha."""
    period = plant.dt
    taus = (period, 3.0 * period)
    alphas = [period / (t + period) for t in taus]  # as margins.closed_loop computes it

    def at(kp, ki, kd, tau):
        return margins.closed_loop(plant, [kp, ki, kd], tau, delay, "exojax")

    one = [at(0.0, 1.0, 0.0, t) for t in taus]
    base = [2 * o - at(0.0, 2.0, 0.0, t) for o, t in zip(one, taus, strict=True)]
    on_kd = [at(0.0, 1.0, 1.0, t) - o for o, t in zip(one, taus, strict=True)]
    span = alphas[0] - alphas[1]
    base_alpha, kd_alpha = (base[0] - base[1]) / span, (on_kd[0] - on_kd[1]) / span
    return np.stack(
        [
            base[0] - alphas[0] * base_alpha,
            base_alpha,
            at(1.0, 1.0, 0.0, taus[0]) - one[0],
            one[0] - base[0],
            on_kd[0] - alphas[0] * kd_alpha,
            kd_alpha,
        ]
    )


def _affine_closed_loop(plant, tau: float, delay: int, law: str = "exojax") -> np.ndarray:
    """(4, N, N): `margins.closed_loop` (with its integral state) under `law` as base, then its
    change per unit of Kp, Ki and Kd; it is affine in the gains, so three evaluations give each
    part."""
    one = margins.closed_loop(plant, [0.0, 1.0, 0.0], tau, delay, law)
    two = margins.closed_loop(plant, [0.0, 2.0, 0.0], tau, delay, law)
    kp = margins.closed_loop(plant, [1.0, 1.0, 0.0], tau, delay, law) - one
    kd = margins.closed_loop(plant, [0.0, 1.0, 1.0], tau, delay, law) - one
    return np.stack([2 * one - two, kp, two - one, kd])


def _padded(plant, size: int):
    """The plant with states added up to `size` that start at 0 and stay there (eigenvalues 0,
    neither driven nor read)."""
    n = len(plant.a)
    if n == size:
        return plant
    a = np.zeros((size, size))
    a[:n, :n] = plant.a
    b = np.zeros((size, plant.b.shape[1]))
    b[:n] = plant.b
    c = np.zeros((plant.c.shape[0], size))
    c[:, :n] = plant.c
    cv = None
    if plant.cv is not None:
        cv = np.zeros((plant.cv.shape[0], size))
        cv[:, :n] = plant.cv
    return plant._replace(a=a, b=b, c=c, cv=cv)


def _grid(plants) -> np.ndarray:
    """`exojax.control.margins`' grid of angles per control period, with every plant's pole
    angles."""
    poles = np.abs(np.angle(np.concatenate([np.linalg.eigvals(p.a) for p in plants])))
    low = margins.GRID_LOW * np.pi
    return np.unique(
        np.concatenate(
            [np.geomspace(low, np.pi, margins.GRID_POINTS), poles[(poles > low) & (poles < np.pi)]]
        )
    )


def per_joint(gains, groups: int) -> np.ndarray:
    """Gain sets (n, K, C) as each joint's (n, 6, C): a kind's set serves both legs (K = 3)."""
    gains = np.asarray(gains, dtype=float)
    if groups == len(JOINT_NAMES):
        return gains
    return np.concatenate([gains, gains], axis=1)


def joint_margins(loops: Loops, gains) -> Worst:
    """Every joint's margins at every pose for each set: (n, R, Q) each.

    Args:
        loops: `make_loops`' plants.
        gains: (n, R, 3) Kp, Ki, Kd per joint; (n, R, 4) with each joint's filter Tf, where the
            loops were made for it (`Loops.closed_tau`).

    Returns:
        Worst with (n, R, Q) arrays: a stable loop's gain margin over the crossings with
        |L| < 1, an unstable one's the crossing nearest 0 dB (signed), as `margins.loop_margins`.
    """
    gains = np.asarray(gains, dtype=float)
    if gains.shape[-1] == 4:
        re, im, stable = _tuned_tau_loops(loops, gains)
    else:
        n = len(gains)
        joints, poses = loops.closed_base.shape[:2]
        # L (R, n, Q, F), its parts: float32 on the grid (rounding moves a crossing by far less
        # than the grid's step), the crossings then interpolated in float64.
        by_joint = np.swapaxes(gains, 0, 1).astype(np.float32)[..., None]
        parts = loops.responses
        product = sum(by_joint[:, :, g] * parts[:, None, g] for g in range(3))
        product = product.reshape(joints, n, poses, loops.points, 2)
        re, im = product[..., 0], product[..., 1]
        stable = np.swapaxes(_stable(loops, gains), 0, 1)
    gm = _gain_margins(re, im, stable)
    pm = _phase_margins(re, im)
    return Worst(*(np.swapaxes(v, 0, 1) for v in (gm, pm, stable)))


def _tuned_tau_loops(loops: Loops, gains):
    """L's parts (R, n, Q, F) float32 each and the closed loops' stability (R, n, Q) of sets
    (n, R, 4) whose joints each run their own filter Tf."""
    if loops.closed_tau is None:
        raise ValueError("gains with a Tf column need loops made with tune_derivative_tau on")
    kp, ki, kd, tau = (np.swapaxes(gains[..., c], 0, 1) for c in range(4))  # (R, n)
    period = loops.control_period
    alpha = period / (tau + period)
    z = loops.z.astype(np.complex64)
    # Kd's term per set: D(z) = (alpha / T) (z - 1) / (z - (1 - alpha)), the law's filter.
    derivative = (alpha[..., None] / period) * (z - 1) / (z - (1 - alpha[..., None]))
    on_angle, on_integral = (p.astype(np.complex64)[:, None] for p in loops.plant)  # (R, 1, Q, F)
    product = (
        kp[..., None, None] * on_angle
        + ki[..., None, None] * on_integral
        + (kd[..., None] * derivative.astype(np.complex64))[:, :, None, :] * on_angle
    )
    coefficients = np.stack([np.ones_like(alpha), alpha, kp, ki, kd, kd * alpha], axis=-1)
    matrix = np.einsum("rng,grqij->nrqij", coefficients, loops.closed_tau)
    i = loops.integral_state  # without Ki, as `_stable` reads it
    matrix[..., i, i] = np.where(gains[..., 1, None] == 0.0, 0.0, matrix[..., i, i])
    stable = np.abs(np.linalg.eigvals(matrix)).max(axis=-1) < 1.0
    return (
        product.real.astype(np.float32),
        product.imag.astype(np.float32),
        np.swapaxes(stable, 0, 1),
    )


def _stable(loops: Loops, gains) -> np.ndarray:
    """(n, R, Q): the closed loop's eigenvalues all inside the unit circle."""
    matrix = loops.closed_base + np.einsum("nrg,grqij->nrqij", gains, loops.closed_per_gain)
    # Without Ki the integral is an eigenvalue 1 that nothing reads (margins.closed_loop drops
    # the state): its column is then its own diagonal, which 0 makes an eigenvalue 0 instead.
    i = loops.integral_state
    matrix[..., i, i] = np.where(gains[..., 1, None] == 0.0, 0.0, matrix[..., i, i])
    return np.abs(np.linalg.eigvals(matrix)).max(axis=-1) < 1.0


def _brackets(change: np.ndarray):
    """The grid intervals where `change` (..., F - 1) holds: each one's loop (flat index over
    the leading axes) and its left point, as flat arrays (the crossings are few)."""
    *leading, i = np.nonzero(change)
    return np.ravel_multi_index(leading, change.shape[:-1]), tuple(leading), i


def _gain_margins(re: np.ndarray, im: np.ndarray, stable: np.ndarray) -> np.ndarray:
    """(...,) from L's parts (..., F): where Im L changes sign with L on the negative real side
    (the Nyquist frequency included), -20 log10 |L| there, Im L and log |L| taken linear in
    between the grid's points."""
    left_im, right_im = im[..., :-1], im[..., 1:]
    change = (np.sign(left_im) * np.sign(right_im) < 0) & ((re[..., :-1] < 0) | (re[..., 1:] < 0))
    loop, leading, i = _brackets(change)
    at = (*leading, i)
    after = (*leading, i + 1)
    re_at, re_after = re[at].astype(float), re[after].astype(float)
    im_at, im_after = im[at].astype(float), im[after].astype(float)
    t = im_at / (im_at - im_after)
    real_there = re_at + t * (re_after - re_at)
    log_left = 0.5 * np.log10(re_at**2 + im_at**2)
    log_right = 0.5 * np.log10(re_after**2 + im_after**2)
    gm = -20 * (log_left + t * (log_right - log_left))
    keep = real_there < 0
    loop, gm = loop[keep], gm[keep]
    # At the Nyquist frequency (z = -1) L is real: a crossover wherever it is negative there.
    re_pi, im_pi = re[..., -1].ravel().astype(float), im[..., -1].ravel().astype(float)
    nyquist = np.flatnonzero(re_pi < 0)
    at_pi = -10 * np.log10(re_pi[nyquist] ** 2 + im_pi[nyquist] ** 2)
    loop, gm = np.concatenate([loop, nyquist]), np.concatenate([gm, at_pi])
    size = stable.size
    positive = np.full(size, np.inf)
    np.minimum.at(positive, loop[gm > 0], gm[gm > 0])
    # An unstable loop's: the crossing nearest 0 dB, the first of its loop by |gm|.
    nearest = np.full(size, np.inf)
    order = np.lexsort((np.abs(gm), loop))
    first = order[np.r_[True, np.diff(loop[order]) != 0]] if len(order) else order
    nearest[loop[first]] = gm[first]
    return np.where(stable.ravel(), positive, nearest).reshape(stable.shape)


def _phase_margins(re: np.ndarray, im: np.ndarray) -> np.ndarray:
    """(...,) from L's parts (..., F): where |L| crosses 1, 180 deg less |angle L| there, log |L|
    and the phase taken linear in between the grid's points."""
    above = re**2 + im**2 > 1.0
    loop, leading, i = _brackets(above[..., :-1] != above[..., 1:])
    at = (*leading, i)
    after = (*leading, i + 1)
    left = re[at].astype(float) + 1j * im[at].astype(float)
    right = re[after].astype(float) + 1j * im[after].astype(float)
    log_left, log_right = np.log(np.abs(left)), np.log(np.abs(right))
    t = log_left / (log_left - log_right)
    there = np.angle(left) + t * np.angle(right / left)  # the turn between the points, < 180 deg
    pm = 180.0 - np.degrees(np.abs(np.angle(np.exp(1j * there))))
    out = np.full(re.shape[:-1], np.inf).ravel()
    np.minimum.at(out, loop, pm)
    return out.reshape(re.shape[:-1])


def worst(loops: Loops, gains) -> Worst:
    """Each set's worst margins per gain group over its joints and poses.

    Args:
        loops: `make_loops`' plants.
        gains: (n, K, 3): K = 3 joint kinds (both legs counted) or K = 6 joints.

    Returns:
        Worst with (n, K) arrays.
    """
    gains = np.asarray(gains, dtype=float)
    n, groups = gains.shape[:2]
    parts = [
        joint_margins(loops, per_joint(gains[s : s + CHUNK], groups)) for s in range(0, n, CHUNK)
    ]
    found = Worst(*(np.concatenate(a) for a in zip(*parts, strict=True)))
    legs = len(JOINT_NAMES) // groups

    def by_group(values, reduce):  # (n, R, Q) -> (n, K): over the poses, then the legs
        per_joint_worst = reduce(values, axis=-1)
        return reduce(per_joint_worst.reshape(n, legs, groups), axis=1)

    return Worst(
        gain_margin_db=by_group(found.gain_margin_db, np.min),
        phase_margin_deg=by_group(found.phase_margin_deg, np.min),
        stable=by_group(found.stable, np.all),
    )


def shortfall_factor(floor: Floor, found: Worst) -> np.ndarray:
    """(n, K) the penalty factor of worst margins against the floor: 1 where both are met and
    the loops stable, 1 + weight (s_gm + s_pm) otherwise (see the module docstring; the weight
    is the floor's, WEIGHT unless `[control] margin_floor_weight` says otherwise)."""
    total = np.zeros(np.shape(found.stable))
    for limit, value in (
        (floor.min_gain_margin_db, found.gain_margin_db),
        (floor.min_phase_margin_deg, found.phase_margin_deg),
    ):
        if limit > 0:
            short = np.clip((limit - value) / limit, 0.0, 1.0)
            total += np.where(found.stable, short, 1.0)
    return 1.0 + floor.weight * total


class MarginFloor:
    """A task's loops, linearised once, and the floor they are held to.

    >>> floor = MarginFloor.of_task(task, period, zn_config)     # doctest: +SKIP
    >>> floor.factor(gains)  # (n, K, 3) -> (n, K), >= 1          # doctest: +SKIP
    """

    def __init__(self, loops: Loops, floor: Floor):
        self.loops = loops
        self.floor = floor

    @classmethod
    def of_task(cls, task: Task, period: float, zn_config: ZNConfig | None = None):
        """The task's own floor (`[control]`'s keys) and its loops; None where the floor is off,
        so that a run without one linearises nothing."""
        floor = floor_of(task.control)
        if not floor.on:
            return None
        return cls(make_loops(task, period, zn_config), floor)

    def worst(self, gains) -> Worst:
        """`worst` of gain sets (n, K, 3)."""
        return worst(self.loops, gains)

    def factor(self, gains) -> np.ndarray:
        """(n, K) the penalty factor of gain sets (n, K, 3): 1 where the floor is met."""
        return shortfall_factor(self.floor, self.worst(gains))

    def weighted_total(self, gains, itae) -> float:
        """One set's (K, 3) total ITAE (K,) times its factor per group: how sets are compared."""
        return float((np.asarray(itae, float) * self.factor(np.asarray(gains)[None])[0]).sum())


def factors(jobs: Sequence[tuple[MarginFloor, np.ndarray]], threads: int | None = None) -> list:
    """Each job's `floor.factor(gains)`, (n, K) for gain sets (n, K, C), in the jobs' order.

    The jobs (a robust tune's worlds, a cohort's patients: each floor its own linearisation) run
    on `threads` threads (None: one a core this process may use, at most one a job): a factor's
    time is NumPy's batched linear algebra, which runs without the interpreter's lock, so the
    floors' eigenvalues are computed side by side. Each factor is computed alone, as
    `MarginFloor.factor` computes it, so the results are the same to the bit whatever the
    threads.
    """
    workers = min(len(jobs), threads or _cores())
    if workers <= 1:
        return [floor.factor(gains) for floor, gains in jobs]
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        return list(pool.map(lambda job: job[0].factor(job[1]), jobs))


def _cores() -> int:
    """The cores this process may run on (all of the machine's where the OS cannot say)."""
    if hasattr(os, "sched_getaffinity"):  # Linux: a container's or taskset's share
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
