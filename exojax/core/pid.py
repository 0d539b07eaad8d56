"""The discrete PID law, written once for every backend.

`u = Kp e + Ki integral(e) + Kd de/dt` with `e = q_ref - q`, a first-order filter on the
derivative, saturation at the actuator's torque limit, and anti-windup by conditional
integration (the integral holds while the output is saturated and the error pushes it further).
Plain array arithmetic with the array module passed in (`numpy` or `jax.numpy`), so the MJX and
C-engine rollouts run the very same law and a parity test compares engines, not controllers.

Around the law, the loop a robot runs (`exojax.core.loop`): `measure` is what the encoder
reads (noise, then the nearest count), `actuate` what reaches the motor (the delay line, the
torque-rate limit, the held command). The native loop (`exojax.core.pid_kernel`) runs the same
three steps in scalar code, in the same order of operations.

Two laws (`[control] law`, `Law` below): "exojax", the one above (the default, the paper's),
and "ros2", control_toolbox's `Pid` as ros2_controllers' `pid_controller` runs it (`ros2_step`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

LAWS = ("exojax", "ros2")
# pid_controller's `reference_and_state_interfaces` (ros2_controllers 6.9.0, commit
# 94e74de35f9d04f313aca8f29df66c3a76004aa7, pid_controller/src/pid_controller.yaml and .cpp): the
# angle alone, the derivative term on the difference of the error; or the angle and its velocity,
# the derivative term on the velocity error (`ros2_step`'s error_dot).
POSITION = ("position",)
POSITION_VELOCITY = ("position", "velocity")
INTERFACES = (POSITION, POSITION_VELOCITY)
# control_toolbox's anti-windup strategies, by their parameter's spelling (`antiwindup_strategy`);
# the index is the code the native loop reads.
ANTIWINDUP = ("none", "conditional_integration", "back_calculation")
# control_toolbox's `is_zero` tolerance and `error_deadband` default: double's epsilon.
EPSILON = float(np.finfo(float).eps)


class PIDState(NamedTuple):
    integral: Any  # (..., n) integral of the error, rad s
    derivative: Any  # (..., n) filtered de/dt, rad/s
    error: Any  # (..., n) the previous step's error, rad


def init(error, xp=np) -> PIDState:
    """State before the first step: no integral, no derivative (so no derivative kick)."""
    zeros = xp.zeros_like(error)
    return PIDState(integral=zeros, derivative=zeros, error=error)


def step(state: PIDState, error, gains, limit, dt: float, derivative_tau: float, xp=np):
    """One control step.

    Args:
        state: the PIDState from the previous step.
        error: (..., n) q_ref - q now.
        gains: (..., n, 3) Kp, Ki, Kd per actuator, or (..., n, 4) with each actuator's filter
            time constant Tf (s) in the fourth column (`[control] tune_derivative_tau`).
        limit: (n,) torque limit, N m.
        dt: control period, s.
        derivative_tau: time constant of the derivative filter, s, where gains have no Tf.
        xp: the array module.

    Returns:
        (u, state): the saturated command (..., n) and the new state.
    """
    kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
    alpha = dt / (filter_tau(gains, derivative_tau) + dt)
    derivative = state.derivative + alpha * ((error - state.error) / dt - state.derivative)
    integral = state.integral + error * dt
    unsaturated = kp * error + ki * integral + kd * derivative
    u = xp.clip(unsaturated, -limit, limit)
    winding_up = (unsaturated != u) & (error * unsaturated > 0)
    integral = xp.where(winding_up, state.integral, integral)
    return u, PIDState(integral=integral, derivative=derivative, error=error)


def filter_tau(gains, derivative_tau):
    """The derivative filter's time constant (s): each actuator's (..., n) where the gains carry
    it in a fourth column, else `derivative_tau` for all (the same number: a Tf column equal to
    it everywhere gives the three-column law's alpha to the bit)."""
    return gains[..., 3] if gains.shape[-1] == 4 else derivative_tau


def per_actuator(gains, xp=np):
    """Gains per actuator (..., 6, C) from gains per group (..., K, C), C = 3 (Kp, Ki, Kd) or 4
    (with the filter's Tf).

    K = 3: one gain set per joint kind (hip, knee, ankle), shared by the left and right joint.
    K = 6: one per joint, in `exojax.JOINT_NAMES` order (left and right tuned apart).
    """
    if gains.shape[-2] == 6:
        return gains
    if gains.shape[-2] != 3:
        raise ValueError(f"gains must be (..., 3, C) or (..., 6, C), got {gains.shape}")
    return xp.concatenate([gains, gains], axis=-2)


# The loop around the law (`exojax.core.loop`): what the controller reads, and what reaches
# the motor. The same functions run in the NumPy and MJX loops; the native loop's scalar code
# (`exojax.core.pid_kernel`) follows them operation for operation.


def measure(q, noise, resolution: float, xp=np):
    """The encoder's reading of the angle q (..., n): q plus noise (None: none), then the nearest
    count of `resolution` rad (0: exact), a half count rounding up."""
    y = q if noise is None else q + noise
    if resolution > 0:
        y = resolution * xp.floor(y / resolution + 0.5)
    return y


def measure_velocity(qdot, noise):
    """The velocity state interface's reading of the joint's velocity qdot (..., n) rad/s: qdot
    plus noise (None: none). Not quantised: an assumption, that the drive reports a velocity of
    its own (a filtered or observed estimate) finer than one encoder count per period, rather
    than the counts' difference (docs/hardware-loop.md)."""
    return qdot if noise is None else qdot + noise


class HoldState(NamedTuple):
    held: Any  # (..., n) the command at the motor now, N m (held between updates)
    pending: Any  # (..., d, n) commands computed and not yet applied, oldest first


def hold_init(shape, delay: int, xp=np) -> HoldState:
    """Before the first update: no command at the motor, and none in the delay line."""
    return HoldState(held=xp.zeros(shape), pending=xp.zeros((*shape[:-1], delay, shape[-1])))


def actuate(state: HoldState, u, delay: int, rate_step: float, xp=np):
    """One controller update's command u (..., n) into the delay line of `delay` updates; the one
    leaving it moves the held command by at most `rate_step` N m (0: no limit).

    Returns:
        (held, state): the command at the motor until the next update, and the new state.
    """
    if delay:
        target = state.pending[..., 0, :]
        pending = xp.concatenate([state.pending[..., 1:, :], u[..., None, :]], axis=-2)
    else:
        target, pending = u, state.pending
    if rate_step > 0:
        target = state.held + xp.clip(target - state.held, -rate_step, rate_step)
    return target, HoldState(held=target, pending=pending)


# control_toolbox's Pid, as ros2_controllers' pid_controller runs it.
#
# Read from ros-controls/control_toolbox at commit e274281b41eb1c3f4817b2226c4ddbc6863b5d66
# (2026-05-06, package version 6.3.0): doc/control_toolbox.md, include/control_toolbox/pid.hpp
# and src/pid.cpp (`Pid::compute_command(error, dt)` and `(error, error_dot, dt)`). The law,
# written here from those equations, one update of period dt with e = q_ref - y:
#
#   d_error   = (e - e_last) / dt;  e_last = e          (e_last = 0 after a reset: the first
#                                                        update kicks by Kd e / dt)
#   or, `compute_command(error, error_dot, dt)`, which pid_controller calls where its reference
#   and state interfaces are ["position", "velocity"] (`Law.velocity`):
#   d_error   = error_dot = v_ref - v                  (e_last is left as it is: not read)
#   u_unsat   = Kp e + i_term + Kd d_error              (i_term: the state BEFORE this update)
#   u         = clamp(u_unsat, u_min, u_max)            (u_clamp_min/max)
#   unless |e| <= error_deadband (then i_term holds):
#     none:                    i_term += dt Ki e
#     conditional_integration: i_term += dt Ki e unless (|u_unsat - u| > eps and e u_unsat > 0)
#     back_calculation:        i_term += dt (Ki e + (1 / T_t) (u - u_unsat))   (Ki != 0 only;
#                              T_t = tracking_time_constant, 0 -> sqrt(Kd / Ki) where Kd != 0,
#                              else Kp / Ki)
#   i_term    = clamp(i_term, i_min, i_max)             (i_clamp_min/max, every strategy)
#
# i_term is Ki-weighted (it carries units of the command), unlike the "exojax" law's integral.


class Law(NamedTuple):
    """Which law a controller update runs, and the "ros2" law's parameters (ControlConfig's)."""

    name: str = "exojax"
    derivative_tau: float = 0.005  # s, the "exojax" law's derivative filter
    antiwindup: str = "none"  # "ros2": one of ANTIWINDUP
    tracking_time_constant: float = 0.0  # s, back_calculation's; 0: control_toolbox's default
    i_clamp_min: float = -math.inf  # N m, the bounds of i_term
    i_clamp_max: float = math.inf
    u_clamp_min: float = 0.0  # N m; 0: minus the actuator's torque limit
    u_clamp_max: float = 0.0  # N m; 0: the actuator's torque limit
    error_deadband: float = EPSILON  # rad: |e| within it does not integrate
    # "ros2": the derivative term on the velocity error v_ref - v (pid_controller's interfaces
    # ["position", "velocity"]) instead of the error's difference over the period.
    velocity: bool = False

    @property
    def antiwindup_code(self) -> int:
        return ANTIWINDUP.index(self.antiwindup)


def law_of(control) -> Law:
    """The Law a ControlConfig (`[control]`) names."""
    return Law(
        name=control.law,
        derivative_tau=control.derivative_tau,
        antiwindup=control.antiwindup_strategy,
        tracking_time_constant=control.tracking_time_constant,
        # 0 in the config: unbounded, as control_toolbox's +-inf defaults.
        i_clamp_min=control.i_clamp_min if control.i_clamp_min else -math.inf,
        i_clamp_max=control.i_clamp_max if control.i_clamp_max else math.inf,
        u_clamp_min=control.u_clamp_min,
        u_clamp_max=control.u_clamp_max,
        error_deadband=control.error_deadband,
        velocity=tuple(control.reference_and_state_interfaces) == POSITION_VELOCITY,
    )


def u_bounds(law: Law, limit, xp=np):
    """(u_min, u_max) (n,) the "ros2" law clamps to: u_clamp_*, the actuator's limit where 0."""
    lo = -limit if law.u_clamp_min == 0 else xp.full_like(limit, law.u_clamp_min)
    hi = limit if law.u_clamp_max == 0 else xp.full_like(limit, law.u_clamp_max)
    return lo, hi


def tracking_time_constant(law: Law, gains, xp=np):
    """back_calculation's T_t (..., n): the law's, or where 0 control_toolbox's default from the
    gains (sqrt(Kd / Ki) where Kd is not zero, else Kp / Ki; where Ki is zero it is not read)."""
    kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
    if law.tracking_time_constant != 0:
        return xp.full_like(kp, law.tracking_time_constant)
    safe_ki = xp.where(xp.abs(ki) <= EPSILON, 1.0, ki)
    return xp.where(xp.abs(kd) <= EPSILON, kp / safe_ki, xp.sqrt(kd / safe_ki))


def init_law(law: Law, error, xp=np) -> PIDState:
    """The law's state before the first update: `init` for "exojax"; for "ros2" a reset Pid
    (no i_term, e_last = 0)."""
    if law.name == "exojax":
        return init(error, xp)
    zeros = xp.zeros_like(error)
    return PIDState(integral=zeros, derivative=zeros, error=zeros)


def update(law: Law, state: PIDState, error, gains, limit, dt: float, xp=np, error_dot=None):
    """One controller update of `law`: `step` for "exojax", `ros2_step` for "ros2" (error_dot
    (..., n) rad/s, v_ref - v, read where `law.velocity`)."""
    if law.name == "exojax":
        return step(state, error, gains, limit, dt, law.derivative_tau, xp)
    return ros2_step(law, state, error, gains, limit, dt, xp, error_dot)


def ros2_step(law: Law, state: PIDState, error, gains, limit, dt: float, xp=np, error_dot=None):
    """One update of control_toolbox's Pid (the equations above), e = q_ref - y (..., n).

    The state: `integral` is i_term (N m), `derivative` the d_error used, `error` e_last (left
    as it is where `law.velocity`: `compute_command(error, error_dot, dt)` does not set it).

    Args:
        error_dot: (..., n) rad/s, v_ref - v: the derivative term's error where `law.velocity`.

    Returns:
        (u, state): the clamped command (..., n) and the new state.
    """
    kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
    if law.velocity:
        if error_dot is None:
            raise ValueError("the velocity form of the ros2 law needs error_dot")
        d_error, error_last = error_dot, state.error
    else:
        d_error, error_last = (error - state.error) / dt, error
    unsaturated = kp * error + state.integral + kd * d_error
    u_min, u_max = u_bounds(law, limit, xp)
    u = xp.clip(unsaturated, u_min, u_max)
    i_term = state.integral
    if law.antiwindup == "back_calculation":
        t_t = tracking_time_constant(law, gains, xp)
        tracked = i_term + dt * (ki * error + 1 / t_t * (u - unsaturated))
        i_term = xp.where(xp.abs(ki) <= EPSILON, i_term, tracked)
    elif law.antiwindup == "conditional_integration":
        frozen = (xp.abs(unsaturated - u) > EPSILON) & (error * unsaturated > 0)
        i_term = xp.where(frozen, i_term, i_term + dt * ki * error)
    else:
        i_term = i_term + dt * ki * error
    i_term = xp.where(xp.abs(error) <= law.error_deadband, state.integral, i_term)
    i_term = xp.clip(i_term, law.i_clamp_min, law.i_clamp_max)
    return u, PIDState(integral=i_term, derivative=d_error, error=error_last)
