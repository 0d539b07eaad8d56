"""A Z-N rig's P loop, linearised: the sampled closed loop, its ultimate gain and its period.

`linearise` differentiates one physics step of the rig's model copy (`rig.loop_model`: contacts
off, the other joints held as in the test) by finite differences, `mujoco.mjd_transitionFD`, at
the test's start with the actuators' activations in the state. The P law the test runs,
`ctrl_k = Kp (q_ref - q_k)` from the angles sampled before step k, then closes the loop exactly:
`x_{k+1} = (A - Kp B C) x_k`. The lowest Kp at which an eigenvalue leaves the unit circle is the
linear loop's ultimate gain, and that eigenvalue's angle per step its frequency. The same
(A, B, C) serve stability margins: the open loop is `C (zI - A)^-1 B`.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from exojax.control.rig import Rig, ZNError, loop_model


class LinearLoop(NamedTuple):
    """The rig's open loop, sampled at the physics step: `x_{k+1} = a x_k + b u_k`, `y = c x`.

    The state is the tangent of qpos, qvel and act (mjd_transitionFD's order), less the
    coordinates nothing depends on (with contacts off, the trunk's position along the bars):
    each is an eigenvalue 1 of every loop and takes no part in its stability.
    """

    a: np.ndarray  # (n, n)
    b: np.ndarray  # (n, k) from the tested actuators' controls, N m
    c: np.ndarray  # (k, n) to the tested joints' angles, rad
    dt: float  # s
    # (k, n) to the tested joints' velocities, rad/s: what the ros2 law's velocity form
    # measures (`exojax.control.margins`); None where a loop was built without it.
    cv: np.ndarray | None = None


def linearise(mj_model: mujoco.MjModel, rig: Rig, eps: float = 1e-6) -> LinearLoop:
    """The rig's P loop open, linearised at its start (rig.qpos0, at rest, no activation).

    Args:
        mj_model: the model (left unchanged: the rig runs on a copy).
        rig: the tested and held joints, the holding gains and the start.
        eps: the finite differences' perturbation (centred).

    Returns:
        LinearLoop.
    """
    return linearise_model(loop_model(mj_model, rig), rig, rig.qpos0, eps)


def linearise_model(m: mujoco.MjModel, rig: Rig, qpos: np.ndarray, eps: float = 1e-6) -> LinearLoop:
    """The P loop of `rig`'s tested joints on the prepared model copy `m` (holds and bias in
    place, as `loop_model` or `exojax.control.stance` writes them), linearised at rest at
    `qpos`."""
    mj_data = mujoco.MjData(m)
    mj_data.qpos[:] = qpos
    mujoco.mj_forward(m, mj_data)
    nx = 2 * m.nv + m.na
    a, b = np.zeros((nx, nx)), np.zeros((nx, m.nu))
    mujoco.mjd_transitionFD(m, mj_data, eps, True, a, b, None, None)
    c = np.zeros((len(rig.tested), nx))
    c[np.arange(len(rig.tested)), m.jnt_dofadr[rig.tested]] = 1.0
    # The velocities: the tangent's qvel block follows its nv position coordinates.
    cv = np.zeros((len(rig.tested), nx))
    cv[np.arange(len(rig.tested)), m.nv + m.jnt_dofadr[rig.tested]] = 1.0
    # A coordinate nothing depends on: its column of a is its own unit vector, and no output
    # reads it. With it last, a is block-triangular and it adds the eigenvalue 1 alone.
    inert = (
        np.isclose(a, np.eye(nx), rtol=0.0, atol=1e-9).all(axis=0)
        & (c == 0).all(axis=0)
        & (cv == 0).all(axis=0)
    )
    keep = np.flatnonzero(~inert)
    return LinearLoop(
        a=a[np.ix_(keep, keep)],
        b=b[np.ix_(keep, rig.actuators)],
        c=c[:, keep],
        dt=float(m.opt.timestep),
        cv=cv[:, keep],
    )


def closed_loop(loop: LinearLoop, kp: float) -> np.ndarray:
    """The state transition (n, n) with every tested joint under the P law of gain `kp`."""
    return loop.a - kp * loop.b @ loop.c


def spectral_radius(loop: LinearLoop, kp: float) -> float:
    """The largest eigenvalue modulus of the closed loop: the loop is stable below 1."""
    return float(np.abs(np.linalg.eigvals(closed_loop(loop, kp))).max())


def ultimate_gain(
    loop: LinearLoop, kp_max: float, grid: int = 400, precision: float = 1e-6
) -> tuple[float, float]:
    """Ku and Tu of the linear loop: the lowest gain at which it loses stability, and the period
    of the eigenvalue that leaves the unit circle there.

    A grid over (0, kp_max] finds the first unstable gain (an unstable band narrower than a
    grid step would be missed), bisection then closes on the boundary.

    Args:
        loop: the linearised rig.
        kp_max: the largest gain searched, N m/rad.
        grid: number of gains on the grid.
        precision: relative width of the final bracket.

    Returns:
        (ku, tu): N m/rad and s; tu is inf where the crossing eigenvalue is real.

    Raises:
        ZNError: the loop is unstable at the grid's smallest gain, or stable up to kp_max.
    """
    kps = np.linspace(0.0, kp_max, grid + 1)
    unstable = np.array([spectral_radius(loop, k) >= 1.0 for k in kps[1:]])
    if not unstable.any():
        raise ZNError(f"the linearised loop is stable up to Kp = {kp_max:g}")
    first = int(np.argmax(unstable))
    if first == 0:  # without feedback a joint may be neutral (no gravity), never unstable
        raise ZNError(f"the linearised loop is unstable from Kp = {kps[1]:g} down")
    lo, hi = kps[first], kps[first + 1]
    while hi - lo > precision * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if spectral_radius(loop, mid) >= 1.0 else (mid, hi)
    eig = np.linalg.eigvals(closed_loop(loop, hi))
    angle = abs(np.angle(eig[np.argmax(np.abs(eig))]))
    return float(hi), float(2 * np.pi * loop.dt / angle) if angle > 0 else float("inf")
