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
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np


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
        gains: (..., n, 3) Kp, Ki, Kd per actuator.
        limit: (n,) torque limit, N m.
        dt: control period, s.
        derivative_tau: time constant of the derivative filter, s.
        xp: the array module.

    Returns:
        (u, state): the saturated command (..., n) and the new state.
    """
    kp, ki, kd = gains[..., 0], gains[..., 1], gains[..., 2]
    alpha = dt / (derivative_tau + dt)
    derivative = state.derivative + alpha * ((error - state.error) / dt - state.derivative)
    integral = state.integral + error * dt
    unsaturated = kp * error + ki * integral + kd * derivative
    u = xp.clip(unsaturated, -limit, limit)
    winding_up = (unsaturated != u) & (error * unsaturated > 0)
    integral = xp.where(winding_up, state.integral, integral)
    return u, PIDState(integral=integral, derivative=derivative, error=error)


def per_actuator(gains, xp=np):
    """Gains per actuator (..., 6, 3) from gains per group (..., K, 3).

    K = 3: one gain set per joint kind (hip, knee, ankle), shared by the left and right joint.
    K = 6: one per joint, in `exojax.JOINT_NAMES` order (left and right tuned apart).
    """
    if gains.shape[-2] == 6:
        return gains
    if gains.shape[-2] != 3:
        raise ValueError(f"gains must be (..., 3, 3) or (..., 6, 3), got {gains.shape}")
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
