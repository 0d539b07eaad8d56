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
"""

from __future__ import annotations

import copy
import pathlib

import mujoco
import numpy as np

from exojax.body import addresses, model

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
    if (message := falling_trunk(mj_model, adr)) is not None:
        raise _fail(path, message)
    return mj_model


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
