"""Stability margins of a gain set: each joint's loop, linearised at poses of the gait.

Each joint is linearised alone (`exojax.control.linear_loop.linearise`) on a rig of
`exojax.control.rig`: contacts off, the other five joints held by stiff spring-dampers about the
pose, gravity at the pose carried by a constant feedforward, the actuator's first-order lag in
the plant's state. The poses are the reference at a few phases of the gait cycle (`PHASES`). The
loop is closed by the controller the rollouts run (`exojax.core.pid`), in discrete time:

    C(z) = Kp + Ki T z / (z - 1) + Kd (alpha / T) (z - 1) / (z - (1 - alpha)),
    alpha = T / (tau + T),

T the control period (`control_every` physics steps, the command held between updates) and tau
the derivative filter's constant. Under the "ros2" law, C(z) = Kp + Ki T / (z - 1) + Kd (z - 1) /
(T z) (`pid_response`); under its velocity form (`[control] reference_and_state_interfaces =
["position", "velocity"]`, `VELOCITY_LAW`) the derivative term acts on the sampled velocity, not
on the difference of sampled angles: u = (Kp + Ki T / (z - 1)) e + Kd e_v with e_v = -v about
the pose (the reference held), so the loop broken at the command is

    L(z) = z^-delay ((Kp + Ki T / (z - 1)) P(z) + Kd P_v(z)),    P_v(z) = c_v (zI - A)^-1 b,

c_v reading the joint's velocity from the plant's state (`LinearLoop.cv`), at the same samples.
MuJoCo integrates the angle with the step's new velocity, q_{k+1} = q_k + dt v_{k+1}, so at
control_every = 1 P_v(z) = (z - 1) / (T z) P(z) and the two forms' loops coincide; over a longer
period the angle's difference is the period's mean velocity, the sampled velocity its last.
A transport delay of `delay` control periods is `z^-delay`.
The plant is sampled at the control period with the command held (zero-order hold over
`control_every` physics steps: `A^N`, `sum_i A^i B`), so the open loop

    L(z) = z^-delay C(z) P(z),    P(z) = c (zI - A)^-1 b,

evaluated on the unit circle z = exp(j w T), holds the sampling, the hold and the delay
exactly. Saturation and anti-windup are nonlinear and left out: the margins are those of small
motions about the pose.

Margins as in any control text (e.g. Franklin, Powell and Emami-Naeini, "Feedback Control of
Dynamic Systems", the Nyquist criterion and stability margins): the gain margin is the factor
by which all three gains can be raised before the closed loop loses stability, 1/|L| where L
crosses the negative real axis (a phase crossover, the Nyquist frequency included); the phase
margin is 180 deg less |angle L| where |L| = 1 (a gain crossover), the phase that the loop can
lose (or gain) there before L reaches -1. Where a loop has no such crossing its margin is
infinite (`None` in `margins`' dicts, `null` in JSON). Whether the closed loop is stable at
all is read from its eigenvalues, not from the curve, and reported beside the margins.

This module is pure: no files, no printing.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import optimize

from exojax.body import addresses
from exojax.body.task import Task
from exojax.control import linear_loop, stance
from exojax.control.rig import ZNConfig, default_zn_config, make_rig
from exojax.core import gainset
from exojax.core.joints import JOINT_NAMES

PHASES = (0.0, 0.25, 0.5, 0.75)  # fractions of the gait cycle at which each loop is linearised
# The ros2 law's velocity form, as the margins' functions name their `law` (`law_of`).
VELOCITY_LAW = "ros2_velocity"
MIN_GAIN_MARGIN_DB = 6.0  # the usual design floors (Franklin et al.): below them a set is flagged
MIN_PHASE_MARGIN_DEG = 30.0
# Frequency grid on which crossings are first bracketed, as angles per control period: log-spaced
# from GRID_LOW * pi to pi, with each plant pole's angle added so that a sharp resonance is seen.
GRID_POINTS = 2000
GRID_LOW = 1e-5


class LoopMargins(NamedTuple):
    """One loop's margins at one pose."""

    gain_margin_db: float  # inf: no phase crossover limits the gain
    phase_crossover_hz: float  # where the gain margin is measured; nan without one
    phase_margin_deg: float  # inf: |L| never crosses 1
    gain_crossover_hz: float  # where the phase margin is measured; nan without one
    stable: bool  # the closed loop's eigenvalues all inside the unit circle


def held_plant(loop: linear_loop.LinearLoop, control_every: int) -> linear_loop.LinearLoop:
    """The plant sampled every `control_every` physics steps with the command held between.

    Args:
        loop: the plant at the physics step.
        control_every: physics steps per control update (1: the controller runs every step).

    Returns:
        LinearLoop at the control period: `A^N`, `(I + A + ... + A^(N-1)) B`, the same `c`.
    """
    if control_every < 1:
        raise ValueError(f"control_every must be at least 1, got {control_every}")
    a, b = loop.a, loop.b
    a_n, b_n = np.eye(len(a)), np.zeros_like(b)
    for _ in range(control_every):
        b_n = a @ b_n + b
        a_n = a @ a_n
    return linear_loop.LinearLoop(a=a_n, b=b_n, c=loop.c, dt=loop.dt * control_every, cv=loop.cv)


def law_of(task: Task) -> str:
    """The law as the margins' functions name it: `[control] law`, or `VELOCITY_LAW` for the
    ros2 law's velocity form."""
    return VELOCITY_LAW if task.control.pid_law.velocity else task.control.law


def filter_of(gains, derivative_tau: float) -> tuple[tuple, float]:
    """(Kp, Ki, Kd) of one joint's gains (3,) or (4,), and its filter Tf: the fourth entry's
    (its group's tuned Tf, `[control] tune_derivative_tau`), else `derivative_tau`: each loop
    linearised with the filter it runs (`exojax.core.pid.filter_tau`)."""
    if len(gains) == 4:
        return tuple(gains[:3]), float(gains[3])
    return tuple(gains), derivative_tau


def pid_response(gains, z, period: float, derivative_tau: float, law: str = "exojax"):
    """C(z) of the law at the complex points `z` (...,), for gains (3,) Kp, Ki, Kd, unsaturated
    (or (4,) with the joint's own filter Tf, `filter_of`).

    "exojax" (`exojax.core.pid.step`): the integral includes this period's error and the
    derivative passes a first-order filter, Kp + Ki T z / (z - 1) + Kd (a / T) (z - 1) /
    (z - (1 - a)), a = T / (tau + T).
    "ros2" (`exojax.core.pid.ros2_step`, control_toolbox's Pid): the command reads i_term before
    this period's error is added, and the derivative is the raw difference,
    Kp + Ki T / (z - 1) + Kd (z - 1) / (T z); `derivative_tau` is not read.
    `VELOCITY_LAW`: the part that acts on the angle's error, Kp + Ki T / (z - 1); Kd acts on
    the velocity (`loop_response`), not through C(z).
    """
    (kp, ki, kd), derivative_tau = filter_of(gains, derivative_tau)
    if law == VELOCITY_LAW:
        return kp + ki * period / (z - 1)
    if law == "ros2":
        return kp + ki * period / (z - 1) + kd * (z - 1) / (period * z)
    alpha = period / (derivative_tau + period)
    return kp + ki * period * z / (z - 1) + kd * (alpha / period) * (z - 1) / (z - (1 - alpha))


def plant_response(loop: linear_loop.LinearLoop, z) -> np.ndarray:
    """P(z) = c (zI - A)^-1 b of a single-input single-output loop at the points `z` (F,)."""
    return _plant_evaluator(loop)(z)


def _plant_evaluator(loop: linear_loop.LinearLoop):
    """`z (F,) -> P(z) (F,)`. In modal form, P(z) = sum_i r_i / (z - p_i), each point costs
    O(n) instead of a solve, which the crossings' refinement calls many times; a plant whose
    eigenvectors are close to dependent (the modal form then loses digits) is solved directly.
    """
    a, b, c = loop.a, loop.b[:, :1], loop.c[:1]
    poles, vectors = np.linalg.eig(a)
    if np.linalg.cond(vectors) < 1e6:
        residues = (c @ vectors)[0] * np.linalg.solve(vectors, b)[:, 0]

        def modal(z):
            z = np.atleast_1d(np.asarray(z, dtype=complex))
            return (residues / (z[:, None] - poles)).sum(axis=1)

        return modal

    def solved(z):
        z = np.atleast_1d(np.asarray(z, dtype=complex))
        n = len(a)
        x = np.linalg.solve(z[:, None, None] * np.eye(n) - a, np.broadcast_to(b, (len(z), n, 1)))
        return (c @ x)[:, 0, 0]

    return solved


def open_loop(
    loop: linear_loop.LinearLoop,
    gains,
    derivative_tau: float,
    delay: int,
    theta,
    law: str = "exojax",
) -> np.ndarray:
    """L at the angles `theta` (F,) per control period; `loop` already at the control period."""
    return _open_loop_evaluator(loop, gains, derivative_tau, delay, law)(theta)


def velocity_plant(loop: linear_loop.LinearLoop) -> linear_loop.LinearLoop:
    """The plant to the joint's velocity: `loop` with `cv` as its output.

    Raises:
        ValueError: the loop was built without its velocity output.
    """
    if loop.cv is None:
        raise ValueError("the loop has no velocity output (cv): linearise it again")
    return loop._replace(c=loop.cv)


def loop_response(
    loop: linear_loop.LinearLoop, gains, derivative_tau: float, delay: int, z, law: str = "exojax"
) -> np.ndarray:
    """L(z) (F,) at the complex points `z` (F,), the loop broken at the command; `loop` at the
    control period."""
    return _response_evaluator(loop, gains, derivative_tau, delay, law)(z)


def _response_evaluator(
    loop: linear_loop.LinearLoop, gains, derivative_tau: float, delay: int, law: str = "exojax"
):
    plant = _plant_evaluator(loop)
    speed = _plant_evaluator(velocity_plant(loop)) if law == VELOCITY_LAW else None

    def response(z):
        z = np.atleast_1d(np.asarray(z, dtype=complex))
        if speed is None:
            return z**-delay * pid_response(gains, z, loop.dt, derivative_tau, law) * plant(z)
        on_angle = pid_response(gains, z, loop.dt, derivative_tau, law) * plant(z)
        return z**-delay * (on_angle + float(gains[2]) * speed(z))

    return response


def _open_loop_evaluator(
    loop: linear_loop.LinearLoop, gains, derivative_tau: float, delay: int, law: str = "exojax"
):
    at = _response_evaluator(loop, gains, derivative_tau, delay, law)

    def response(theta):
        return at(np.exp(1j * np.atleast_1d(np.asarray(theta, dtype=float))))

    return response


def closed_loop(
    loop: linear_loop.LinearLoop, gains, derivative_tau: float, delay: int, law: str = "exojax"
) -> np.ndarray:
    """The state transition of the loop closed by the PID, at the control period.

    The state is the plant's, then the controller's (the error's integral where Ki is not 0,
    the filtered derivative, the previous error), then the `delay` commands not yet applied.
    Under the "ros2" law the controller's state is i_term (where Ki is not 0) and the previous
    error (`_ros2_closed_loop`).
    """
    if law in ("ros2", VELOCITY_LAW):
        return _ros2_closed_loop(loop, gains, delay, law == VELOCITY_LAW)
    gains, derivative_tau = filter_of(gains, derivative_tau)
    kp, ki, kd = (float(g) for g in gains)
    a, b, c, period = loop.a, loop.b[:, :1], loop.c[:1], loop.dt
    n = len(a)
    alpha = period / (derivative_tau + period)
    with_integral = ki != 0.0  # without, the integral is an eigenvalue 1 that nothing reads
    ni = int(with_integral)
    nx = n + ni + 2 + delay
    i_int, i_der, i_err, i_buf = n, n + ni, n + ni + 1, n + ni + 2
    error = np.zeros(nx)
    error[:n] = -c[0]  # e = q_ref - q, the reference held at the pose
    command = (kp + ki * period + kd * alpha / period) * error
    if with_integral:
        command[i_int] += ki
    command[i_der] += kd * (1 - alpha)
    command[i_err] -= kd * alpha / period
    m = _plant_and_delay(a, b, command, delay, i_buf)
    if with_integral:
        m[i_int] = np.eye(nx)[i_int] + period * error
    m[i_der] = (1 - alpha) * np.eye(nx)[i_der] + (alpha / period) * (error - np.eye(nx)[i_err])
    m[i_err] = error
    return m


def _plant_and_delay(a, b, command, delay: int, i_buf: int) -> np.ndarray:
    """A closed loop's transition with the plant's rows (driven by the command, or by the delay
    line's oldest slot) and the delay line's rows filled; the controller's rows are left 0.
    `command` (nx,) is the command as a row over the whole state."""
    nx, n = len(command), len(a)
    m = np.zeros((nx, nx))
    m[:n, :n] = a
    applied = command if delay == 0 else np.eye(nx)[i_buf + delay - 1]
    m[:n] += b @ applied[None]
    if delay:
        m[i_buf] = command
        for k in range(1, delay):
            m[i_buf + k, i_buf + k - 1] = 1.0
    return m


def _ros2_closed_loop(
    loop: linear_loop.LinearLoop, gains, delay: int, velocity: bool = False
) -> np.ndarray:
    """`closed_loop` under control_toolbox's Pid: u = Kp e + I + Kd (e - e_last) / T, then
    I += T Ki e and e_last = e (unsaturated; the state: plant, I where Ki is not 0, e_last,
    the delay line). `velocity`: u = Kp e + I + Kd e_v, e_v = -c_v x, and no e_last."""
    kp, ki, kd = (float(g) for g in gains)
    a, b, c, period = loop.a, loop.b[:, :1], loop.c[:1], loop.dt
    n = len(a)
    with_integral = ki != 0.0
    ni = int(with_integral)
    ne = 0 if velocity else 1
    nx = n + ni + ne + delay
    i_int, i_err, i_buf = n, n + ni, n + ni + ne
    error = np.zeros(nx)
    error[:n] = -c[0]  # e = q_ref - q, the reference held at the pose
    if velocity:
        error_dot = np.zeros(nx)
        error_dot[:n] = -velocity_plant(loop).c[0]  # v_ref - v, the reference at rest
        command = kp * error + kd * error_dot
    else:
        command = (kp + kd / period) * error
    if with_integral:
        command[i_int] += 1.0
    if not velocity:
        command[i_err] -= kd / period
    m = _plant_and_delay(a, b, command, delay, i_buf)
    if with_integral:
        m[i_int] = np.eye(nx)[i_int] + period * ki * error
    if not velocity:
        m[i_err] = error
    return m


def _crossings(f, theta: np.ndarray, values: np.ndarray, where=None) -> list[float]:
    """The angles where the real function `f` changes sign between grid points (only in the
    brackets `where` (F - 1,) allows, if given), refined."""
    sign = np.sign(values)
    change = sign[:-1] * sign[1:] < 0
    at = np.flatnonzero(change if where is None else change & where)
    exact = theta[sign == 0].tolist()
    return exact + [optimize.brentq(f, theta[i], theta[i + 1], xtol=1e-12) for i in at]


def loop_margins(
    loop: linear_loop.LinearLoop,
    gains,
    derivative_tau: float,
    control_every: int = 1,
    delay: int = 0,
    law: str = "exojax",
) -> LoopMargins:
    """The gain and phase margins of one joint's loop under the PID with `gains` (3,).

    Args:
        loop: the joint's plant at the physics step (single input, single output).
        gains: (3,) Kp, Ki, Kd.
        derivative_tau: the derivative filter's time constant, s.
        control_every: physics steps per control update, the command held between.
        delay: transport delay, whole control periods.
        law: the controller's law (`[control] law`): "exojax" or "ros2" (`pid_response`).

    Returns:
        LoopMargins; a stable closed loop's gain margin counts only crossings with |L| < 1 (the
        gain that can be added), an unstable one's the crossing nearest 0 dB (signed).
    """
    if delay < 0:
        raise ValueError(f"delay must not be negative, got {delay}")
    plant = held_plant(loop, control_every)
    gains = np.asarray(gains, dtype=float)
    stable = bool(
        np.abs(np.linalg.eigvals(closed_loop(plant, gains, derivative_tau, delay, law))).max() < 1.0
    )
    poles = np.abs(np.angle(np.linalg.eigvals(plant.a)))
    theta = np.unique(
        np.concatenate(
            [
                np.geomspace(GRID_LOW * np.pi, np.pi, GRID_POINTS),
                poles[(poles > GRID_LOW * np.pi) & (poles < np.pi)],
            ]
        )
    )

    response = _open_loop_evaluator(plant, gains, derivative_tau, delay, law)
    l_grid = response(theta)
    hz = 1.0 / (2 * np.pi * plant.dt)
    # Phase crossovers: L real and negative (the Nyquist frequency, where L is real, included).
    # Only brackets on the negative side are refined: most sign changes of Im L are elsewhere.
    negative = l_grid.real < 0
    phase_x = [
        t
        for t in _crossings(
            lambda t: response(t)[0].imag, theta, l_grid.imag, negative[:-1] | negative[1:]
        )
        if response(t)[0].real < 0
    ]
    if l_grid[-1].real < 0 and not any(np.isclose(phase_x, np.pi)):
        phase_x.append(np.pi)
    gm = [(-20 * math.log10(abs(response(t)[0])), t) for t in phase_x]
    if stable:
        gm = [g for g in gm if g[0] > 0]
        gain_margin = min(gm, default=(math.inf, math.nan))
    else:
        gain_margin = min(gm, key=lambda g: abs(g[0]), default=(math.inf, math.nan))
    gain_x = _crossings(lambda t: abs(response(t)[0]) - 1.0, theta, np.abs(l_grid) - 1.0)
    pm = [(180.0 - abs(math.degrees(np.angle(response(t)[0]))), t) for t in gain_x]
    phase_margin = min(pm, default=(math.inf, math.nan))
    return LoopMargins(
        gain_margin_db=float(gain_margin[0]),
        phase_crossover_hz=float(gain_margin[1] * hz),
        phase_margin_deg=float(phase_margin[0]),
        gain_crossover_hz=float(phase_margin[1] * hz),
        stable=stable,
    )


def gait_poses(task: Task, period: float, phases=PHASES) -> np.ndarray:
    """The reference's six angles (n, 6) at `phases` of the first gait cycle of `period` s (of
    the horizon, where it is shorter than a cycle)."""
    cycle = min(period, task.steps * task.dt)
    index = np.rint(np.asarray(phases, dtype=float) * cycle / task.dt).astype(int)
    return task.qref[np.clip(index, 0, task.steps - 1)]


def linearise_joints(
    task: Task, poses: np.ndarray, zn_config: ZNConfig | None = None
) -> list[list[linear_loop.LinearLoop]]:
    """Each joint's loop at each pose, [role][pose]: the joint alone under test, the other five
    held as `make_rig` holds them (`zn_config`'s hold settings). Where the legs bear the weight
    (`addresses.legs_bear_weight`), each loop is the body's at rest on its feet at that pose
    (`exojax.control.stance`), otherwise the leg's in the air (the Z-N rig's)."""
    zn_config = zn_config or default_zn_config()
    m, adr = task.mj_model, task.adr

    def rig(role, pose):
        return make_rig(m, adr, [role], pose, zn_config, np.ones((1, 1)))

    if not addresses.legs_bear_weight(m):
        return [[linear_loop.linearise(m, rig(role, pose)) for pose in poses] for role in range(6)]
    rests = stance.stands_at_rest(m, adr, poses, zn_config)
    return [
        [
            stance.linearise(m, rig(role, pose), stand, qpos)
            for pose, (stand, qpos) in zip(poses, rests, strict=True)
        ]
        for role in range(len(JOINT_NAMES))
    ]


def margins(
    task: Task,
    gains,
    period: float,
    phases=PHASES,
    control_every: int = 1,
    delay: int = 0,
    zn_config: ZNConfig | None = None,
) -> dict:
    """The worst margins over poses and sides of each gain group of a set.

    Args:
        task: the tracking task (its model, reference, derivative filter).
        gains: a `GainSet` or (K, 3) array: K = 3 joint kinds (each kind's two joints, the
            worse counted) or K = 6 joints; (K, 4) with each group's filter Tf, each loop
            linearised with its own.
        period: the gait cycle's period, s (the reference does not say where a cycle ends).
        phases: fractions of the cycle at which the loops are linearised.
        control_every: physics steps per control update, the command held between.
        delay: transport delay, whole control periods.
        zn_config: how the other joints are held (`exojax.control.rig.ZNConfig`'s hold settings).

    Returns:
        {group: {"gain_margin_db", "phase_crossover_hz", "gain_margin_pose",
        "gain_margin_joint", "phase_margin_deg", "gain_crossover_hz", "phase_margin_pose",
        "phase_margin_joint", "stable"}}: the poses as fractions of the gait cycle, the joints by
        role name; a margin (and its frequency) None where no crossing limits it (infinite).
    """
    gain_set = gainset.coerce(gains)
    per_joint = gain_set.per_joint()
    loops = linearise_joints(task, gait_poses(task, period, phases), zn_config)
    tau, law = task.control.derivative_tau, law_of(task)
    found = {
        (role, phase): loop_margins(loop, per_joint[role], tau, control_every, delay, law)
        for role, row in enumerate(loops)
        for phase, loop in zip(phases, row, strict=True)
    }
    out = {}
    for g, name in enumerate(gain_set.names):
        roles = [g] if gain_set.groups == 6 else [g, g + 3]
        here = {key: m for key, m in found.items() if key[0] in roles}
        gm_key = min(here, key=lambda k: here[k].gain_margin_db)
        pm_key = min(here, key=lambda k: here[k].phase_margin_deg)
        gm, pm = here[gm_key], here[pm_key]
        out[name] = {
            "gain_margin_db": _finite_or_none(gm.gain_margin_db),
            "phase_crossover_hz": _finite_or_none(gm.phase_crossover_hz),
            "gain_margin_pose": float(gm_key[1]),
            "gain_margin_joint": JOINT_NAMES[gm_key[0]],
            "phase_margin_deg": _finite_or_none(pm.phase_margin_deg),
            "gain_crossover_hz": _finite_or_none(pm.gain_crossover_hz),
            "phase_margin_pose": float(pm_key[1]),
            "phase_margin_joint": JOINT_NAMES[pm_key[0]],
            "stable": all(m.stable for m in here.values()),
        }
    return out


def flags(
    by_group: dict,
    min_gain_margin_db: float = MIN_GAIN_MARGIN_DB,
    min_phase_margin_deg: float = MIN_PHASE_MARGIN_DEG,
) -> list[str]:
    """One line per group whose loop is unstable or whose margin is below its floor."""
    out = []
    for name, m in by_group.items():
        if not m["stable"]:
            out.append(f"{name}: the linearised closed loop is unstable")
        gm, pm = m["gain_margin_db"], m["phase_margin_deg"]
        if gm is not None and gm < min_gain_margin_db:
            out.append(
                f"{name}: gain margin {gm:.1f} dB < {min_gain_margin_db:g} dB "
                f"({m['gain_margin_joint']} at {m['gain_margin_pose']:.0%} of the cycle)"
            )
        if pm is not None and pm < min_phase_margin_deg:
            out.append(
                f"{name}: phase margin {pm:.1f} deg < {min_phase_margin_deg:g} deg "
                f"({m['phase_margin_joint']} at {m['phase_margin_pose']:.0%} of the cycle)"
            )
    return out


def worst(by_group: dict) -> tuple[float | None, float | None]:
    """The smallest gain margin (dB) and phase margin (deg) of all groups; None: infinite."""
    gms = [m["gain_margin_db"] for m in by_group.values() if m["gain_margin_db"] is not None]
    pms = [m["phase_margin_deg"] for m in by_group.values() if m["phase_margin_deg"] is not None]
    return min(gms, default=None), min(pms, default=None)


def summary(by_group: dict) -> str:
    """The margins in a few words for a run's summary line: `margins GM 9.1 dB PM 41 deg`, the
    worst over the groups ("inf" where no crossing limits a margin); `margins: unstable (hip,
    knee) ...` where a group's linearised closed loop is unstable, whose margins, measured on a
    loop that is not stable, would read as numbers to trust (GM -157.9 dB PM inf deg)."""
    unstable = [name for name, m in by_group.items() if not m.get("stable", True)]
    if unstable:
        return (
            f"margins: unstable ({', '.join(unstable)}: the linearised closed loop has a pole "
            "outside the unit circle; lower the gains)"
        )
    gm, pm = worst(by_group)
    gm_text = "inf" if gm is None else f"{gm:.1f}"
    pm_text = "inf" if pm is None else f"{pm:.0f}"
    return f"margins GM {gm_text} dB PM {pm_text} deg"


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def of_task(task, gains, period: float, zn_config=None) -> dict:
    """`margins` of `gains` in the task's own loop: its controller's rate (the hold) and its
    transport delay as `[loop]` sets them (`exojax.core.loop`)."""
    loop = task.loop
    return margins(
        task,
        gains,
        period,
        control_every=loop.control_every,
        delay=loop.delay_periods,
        zn_config=zn_config,
    )
