"""What a rollout needs, prepared once on the host: the model, its addresses, the reference and
the initial state. Both backends take a `Task` and obey one contract:

    evaluate(task, gains (P, K, 3)) -> ITAE (P, K), +inf for a diverged particle
    traces(task, gains (K, 3)) -> t, qref, q, ctrl, tau, ... for one gain set

K is 3 (a gain set per joint kind, shared by both legs, ITAE summed over the legs) or 6 (one per
joint, `exojax.JOINT_NAMES` order).

Sample k is taken at t_k = k dt, before physics step k; the command computed from it is held
over that step. ITAE integrates the T samples by the trapezoidal rule.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from exojax import gait_file, metrics, model, trajectory


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    derivative_tau: float = 0.005  # s, derivative filter time constant (assumption)
    max_error: float = metrics.DIVERGED_ERROR  # rad: beyond it a rollout has diverged


def default_control_config() -> ControlConfig:
    return ControlConfig()


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    mj_model: mujoco.MjModel
    adr: model.Addresses
    qref: np.ndarray  # (T, 6) rad
    qpos0: np.ndarray  # (nq,)
    qvel0: np.ndarray  # (nv,)
    control: ControlConfig

    @property
    def dt(self) -> float:
        return float(self.mj_model.opt.timestep)

    @property
    def steps(self) -> int:
        return len(self.qref)

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps) * self.dt


def make_task(
    mj_model: mujoco.MjModel,
    gait: trajectory.GaitConfig | None = None,
    control: ControlConfig | None = None,
    steps: int | None = None,
    cycle: trajectory.GaitCycle | None = None,
) -> Task:
    """Prepare a tracking task on `mj_model` (its six joints follow the gait reference).

    Args:
        cycle: the walking cycle; None reads the one `gait` names (its file, or the built-in
            normative cycle). Either way it is checked against the model's joint ranges.

    Raises:
        gait_file.GaitError: a gait file that cannot be read, or a cycle outside the ranges.
        ModelError: at the reference's first pose a foot starts inside the floor (a model
            without the built-in support starts where its file puts it, so nothing lifts it).
    """
    gait = gait or trajectory.default_gait_config()
    adr = model.addresses(mj_model)
    # A joint without limits has range (0, 0) in MuJoCo: it bounds nothing.
    limited = mj_model.jnt_limited[adr.joint].astype(bool)[:, None]
    ranges = np.where(limited, mj_model.jnt_range[adr.joint], [-np.inf, np.inf])
    if cycle is None:
        cycle = gait_file.cycle_for(gait, ranges)
    else:
        gait_file.check_ranges(cycle, ranges, "the gait cycle")
    qref = trajectory.reference_table(gait, cycle, mj_model.opt.timestep, steps)
    qpos0, qvel0 = model.initial_state(mj_model, qref[0])
    _check_clear_of_floor(mj_model, adr, qpos0)
    return Task(mj_model, adr, qref, qpos0, qvel0, control or default_control_config())


def _check_clear_of_floor(mj_model: mujoco.MjModel, adr: model.Addresses, qpos0) -> None:
    if not len(adr.floor_pairs):
        return
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = qpos0
    mujoco.mj_kinematics(mj_model, mj_data)
    dist, geom = model.floor_clearance(mj_model, mj_data, adr)
    if dist < 0:
        name = model.name_of(mj_model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        raise model.ModelError(
            f"at the gait's first pose geom {name!r} starts {-dist * 1e3:.1f} mm inside the "
            "floor: place the model higher in its file"
        )
