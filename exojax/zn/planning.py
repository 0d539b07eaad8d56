"""Ziegler-Nichols plan: each joint kind's test derived from the model at hand.

`plan` derives a joint kind's rig (`exojax.control.rig`) and settings from the model (pose,
holding gains, ladder, length), so that one configuration serves every subject; `plans` does so
for every kind, with no simulation, so that the settings are checked before anything runs.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from exojax.body import addresses
from exojax.control.rig import (
    Rig,
    Simulate,
    ZNConfig,
    ZNError,
    actuator_lag,
    joint_inertia,
    joint_name,
    make_joint_loop,
    make_rig,
    zn_pose,
)
from exojax.core.joints import JOINT_KINDS


class ZNTest(NamedTuple):
    """One joint kind's Z-N test as derived for a model: its rig, its ladder and its length."""

    rig: Rig
    kp_start: float  # N m/rad
    kp_step: float  # N m/rad
    duration: float  # s


def plan(
    mj_model: mujoco.MjModel,
    kind: str,
    config: ZNConfig,
    adr: addresses.Addresses | None = None,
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
    adr = adr or addresses.addresses(mj_model)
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
                f"joint {joint_name(mj_model, j)!r} has no damping, from which Z-N derives its "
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
    adr: addresses.Addresses | None = None,
) -> Simulate:
    """`simulate` for the exoskeleton's `kind` loop as `plan` derives it: traces (n, 2, T)."""
    test = plan(mj_model, kind, config, adr)
    return make_joint_loop(mj_model, test.rig, config.step, test.duration)


def plans(
    mj_model: mujoco.MjModel,
    config: ZNConfig,
    adr: addresses.Addresses | None = None,
) -> dict[str, ZNTest]:
    """Every joint kind's test, {"hip": ZNTest, ...}: in milliseconds, with no simulation, so
    that a caller can check the settings against the model before anything runs or is written.

    Raises:
        ZNError: as `plan`.
    """
    adr = adr or addresses.addresses(mj_model)
    return {kind: plan(mj_model, kind, config, adr) for kind in JOINT_KINDS}
