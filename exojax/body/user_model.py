"""A user's own exoskeleton MJCF (`[model] file`), checked before anything runs on it.

The file is used as written: `[subject]` and `[exo]` scale only the built-in model. Its joints
and actuators are mapped to exojax's six roles (`model.ModelSource`); the mapping is recorded in
the compiled model, so `addresses.addresses` finds them wherever the model goes. Each check below
ends in one `model.ModelError` line that names the file and the key at fault:

- the file is missing, does not parse or does not compile (MuJoCo's message, one line);
- a role is not mapped, its joint is missing or not a hinge; its actuator is missing, does not
  drive that joint, is not a torque motor (gear 1, gain 1, no bias, at most a first-order lag)
  or has no symmetric torque limit (`addresses.addresses`);
- a free-floating trunk falls: a free joint on the root body that carries the legs, and that
  body dropping more than `FALL_M` in `DROP_S` of passive simulation from the file's initial
  pose, with no torque and with contacts off. A weld or connect to the world, a tendon, a
  spring: anything that holds the trunk passes, and the test asks the physics rather than
  guessing from the structure. Contacts are off because a trunk carried by its own feet stands
  only in balance: on straight legs it can stand still through any short passive test, yet a
  joint-space PID has no balance to keep it up once the gait lifts a foot. (A support built of
  contacts, such as a harness geom, is refused too: hold it by an equality or a tendon.)
- a joint that moves the wrong way (`wrong_way`), by forward kinematics from the straight pose
  (every role at 0): exojax's frame is the built-in model's (`models/exo_human.xml`) and
  MuJoCo's usual one, x forward, y left, z up (up against gravity). Each _l joint must lie left
  of its _r joint (along y, where the hips are apart along y: a model turned to face another way
  takes its lateral axis from the hips, and can then not be told from one with its sides
  swapped); +`PROBE_RAD` of hip flexion must move the knee forward, of knee flexion the ankle
  behind the knee, of ankle dorsiflexion the toe (a point ahead of the ankle, on the foot) up. A
  joint that moves its point less than `MIN_MOVE_M` either way does not flex in the sagittal
  plane. The fix is named: flip the joint's axis in the MJCF (or map the other leg's joint).
"""

from __future__ import annotations

import copy
import pathlib

import mujoco
import numpy as np

from exojax.body import addresses, model
from exojax.core.joints import JOINT_NAMES

PROBE_RAD = 0.2  # rad of each joint's flexion in the direction check
MIN_MOVE_M = 1e-3  # m: a joint moving its point less than this does not flex its leg
TOE_M = 0.1  # m ahead of the ankle: the point ankle dorsiflexion must lift
DROP_S = 0.5  # s of passive simulation; free fall covers 1.2 m in it
FALL_M = 0.05  # m: a held trunk sags millimetres (soft constraints), a falling one far more


def _one_line(err: Exception) -> str:
    return " ".join(str(err).split())


def _fail(path: str, message: str) -> model.ModelError:
    return model.ModelError(f"{path}: {message}")


def load_source(source: model.ModelSource) -> mujoco.MjModel:
    """The user's model, checked, with its role mapping recorded in it.

    Args:
        source: the `[model]` section; `file` resolved (absolute, or relative to the working
            directory).

    Returns:
        The compiled model (through `model.compile_spec`).

    Raises:
        ModelError: one line naming the file and the key (see the module docstring).
    """
    path = source.file
    if pathlib.Path(path).is_dir():
        raise _fail(path, "model.file is a directory; name an MJCF file")
    if not pathlib.Path(path).is_file():
        raise _fail(path, "model.file: no such file")
    try:
        spec = mujoco.MjSpec.from_file(path)
    except ValueError as err:
        raise _fail(path, f"model.file does not parse: {_one_line(err)}") from None
    addresses.record_roles(spec, source)
    try:
        mj_model = model.compile_spec(spec)
    except ValueError as err:
        raise _fail(path, f"model.file does not compile: {_one_line(err)}") from None
    try:
        adr = addresses.addresses(mj_model)
    except model.ModelError as err:
        raise _fail(path, str(err)) from None
    if (message := wrong_way(mj_model, adr)) is not None:
        raise _fail(path, message)
    if (message := falling_trunk(mj_model, adr)) is not None:
        raise _fail(path, message)
    return mj_model


def _frame(mj_model: mujoco.MjModel, mj_data: mujoco.MjData, adr: addresses.Addresses):
    """(forward, left, up) unit vectors of the model at `mj_data`'s kinematics, and whether its
    hips are apart along the world's y (so that its left side can be checked)."""
    gravity = np.asarray(mj_model.opt.gravity, dtype=float)
    up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0 else np.eye(3)[2]
    lateral = mj_data.xanchor[adr.joint[0]] - mj_data.xanchor[adr.joint[3]]
    lateral = lateral - lateral.dot(up) * up
    x_ahead = np.eye(3)[0] - np.eye(3)[0].dot(up) * up
    if np.linalg.norm(x_ahead) < 1e-9:  # gravity along x: no convention to lean on
        x_ahead = np.cross(up, np.eye(3)[1])
    x_ahead = x_ahead / np.linalg.norm(x_ahead)
    convention_left = np.cross(up, x_ahead)  # y where gravity is along -z
    width = np.linalg.norm(lateral)
    if width < MIN_MOVE_M:  # the hips on one axis: the convention's frame
        return x_ahead, convention_left, up, False
    along_y = abs(lateral.dot(convention_left)) >= 0.5 * width
    left = convention_left if along_y else lateral / width
    return np.cross(left, up), left, up, along_y


def wrong_way(mj_model: mujoco.MjModel, adr: addresses.Addresses) -> str | None:
    """Why a role's joint moves its leg the wrong way (the module docstring's check), or None.

    From qpos0 with every role at 0, each joint in turn at +`PROBE_RAD`: the hip must move the
    knee forward, the knee the ankle back, the ankle the toe up; each _l joint must be left of
    its _r joint.
    """
    mj_data = mujoco.MjData(mj_model)
    straight = mj_model.qpos0.copy()
    straight[adr.qpos] = 0.0
    mj_data.qpos[:] = straight
    mujoco.mj_kinematics(mj_model, mj_data)
    forward, left, up, check_sides = _frame(mj_model, mj_data, adr)
    anchors = mj_data.xanchor[adr.joint].copy()
    roles = addresses.recorded_roles(mj_model)
    names = dict(roles.joints) or {role: role for role in JOINT_NAMES}
    frame = "exojax's frame, as the built-in model's: x forward, y left, z up"
    if check_sides:
        for k in range(3):
            side = (anchors[k] - anchors[k + 3]).dot(left)
            if side < 0:
                role_l, role_r = JOINT_NAMES[k], JOINT_NAMES[k + 3]
                return (
                    f"model.joints.{role_l} = {names[role_l]!r} is {-side * 100:.3g} cm right of "
                    f"model.joints.{role_r} = {names[role_r]!r} ({frame}): map the left leg's "
                    "joints to the _l roles and the right leg's to the _r roles"
                )
    for i, role in enumerate(JOINT_NAMES):
        kind = role.split("_")[0]
        j = adr.joint[i]
        foot = mj_model.jnt_bodyid[adr.joint[i - i % 3 + 2]]
        toe_local = mj_data.xmat[foot].reshape(3, 3).T @ (
            anchors[i - i % 3 + 2] + TOE_M * forward - mj_data.xpos[foot]
        )

        def point(data, i=i, kind=kind, toe_local=toe_local, foot=foot):
            if kind != "ankle":  # the hip's knee, the knee's ankle (its own anchor stays)
                return data.xanchor[adr.joint[i + 1]].dot(forward)
            toe = data.xpos[foot] + data.xmat[foot].reshape(3, 3) @ toe_local
            return toe.dot(up)

        before = point(mj_data)
        mj_data.qpos[:] = straight
        mj_data.qpos[adr.qpos[i]] = PROBE_RAD
        mujoco.mj_kinematics(mj_model, mj_data)
        move = point(mj_data) - before
        mj_data.qpos[:] = straight
        mujoco.mj_kinematics(mj_model, mj_data)
        want, what, motion = {
            "hip": (1.0, "hip flexion", ("moves the knee", "back", "forward")),
            "knee": (-1.0, "knee flexion", ("moves the ankle", "forward", "behind the knee")),
            "ankle": (1.0, "ankle dorsiflexion", ("moves the toe", "down", "up")),
        }[kind]
        verb, wrong, right = motion
        where = f"model.joints.{role} = {names[role]!r}: +{PROBE_RAD:g} rad of {what}"
        if abs(move) < MIN_MOVE_M:
            return (
                f"{where} {verb} {abs(move) * 1000:.2g} mm, neither {right} nor {wrong} "
                f"({frame}): its axis must be lateral (the left-right one)"
            )
        if move * want < 0:
            axis = -mj_model.jnt_axis[j]
            flipped = " ".join(f"{v:g}" for v in axis + 0.0)
            return (
                f"{where} {verb} {abs(move) * 100:.3g} cm {wrong}, not {right} ({frame}): flip "
                f'the joint\'s axis in the MJCF (axis="{flipped}")'
            )
    return None


def root_bodies(mj_model: mujoco.MjModel, adr: addresses.Addresses) -> list[int]:
    """The bodies, children of the world, whose subtrees hold the six joints."""
    roots = set()
    for j in adr.joint:
        b = mj_model.jnt_bodyid[j]
        while mj_model.body_parentid[b] != 0:
            b = mj_model.body_parentid[b]
        roots.add(int(b))
    return sorted(roots)


def falling_trunk(mj_model: mujoco.MjModel, adr: addresses.Addresses) -> str | None:
    """Why the model's free-floating trunk will fall, or None where nothing floats or it is held.

    A root body with a free joint is simulated for `DROP_S` from qpos0 with every ctrl at 0
    and contacts off; it falls if its origin drops more than `FALL_M`, or the simulation fails.
    """
    free = [
        b
        for b in root_bodies(mj_model, adr)
        for j in range(mj_model.body_jntadr[b], mj_model.body_jntadr[b] + mj_model.body_jntnum[b])
        if mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    ]
    if not free:
        return None
    mj_model = copy.copy(mj_model)
    mj_model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    mj_data = mujoco.MjData(mj_model)
    mujoco.mj_forward(mj_model, mj_data)
    start = mj_data.xpos[free, 2].copy()
    for _ in range(int(round(DROP_S / mj_model.opt.timestep))):
        mujoco.mj_step(mj_model, mj_data)
    drop = start - mj_data.xpos[free, 2]
    # MuJoCo resets a simulation that blows up to qpos0, which would read as no drop at all.
    if mj_data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
        drop[:] = np.nan
    if np.all(np.isfinite(drop)) and drop.max() <= FALL_M:
        return None
    i = int(np.nanargmax(np.where(np.isfinite(drop), drop, np.inf)))
    name = addresses.name_of(mj_model, mujoco.mjtObj.mjOBJ_BODY, free[i])
    fell = f"falls {drop[i]:.2f} m" if np.isfinite(drop[i]) else "blows up"
    return (
        f"the trunk {name!r} floats on a free joint and {fell} in {DROP_S:g} s with no torque "
        "and no floor: hold it (a weld or connect to the world) or mount it without a free joint"
    )
