"""The robot's gains file: gains.yaml for ros2_controllers' `pid_controller`, written from a
tune's result and read back into a gain set.

gains.yaml holds the gains in pid_controller's names (`{p, i, d}` per joint, keyed by the robot's
joint names), the controller manager's rate, the same gains in the `joint_trajectory_controller`
block earlier exojax versions wrote (still read), and exojax's own keys (`exojax.sides`,
`exojax.joint_names`, `exojax.subject`, the loop it was tuned in). Everything here is pure:
writing a file is `exojax.runs.run_dir`'s, reading one `exojax.runs.gains_files`'.
"""

from __future__ import annotations

import math

import numpy as np

from exojax.core import gainset
from exojax.core.gainset import GainsError
from exojax.core.joints import JOINT_NAMES

# ros2_control's names for Kp, Ki, Kd.
ROS2_GAIN_NAMES = ("p", "i", "d")


def to_ros2(gain_set: gainset.GainSet) -> dict:
    """{joint: {"p", "i", "d"}} for the six joints (a shared set on both sides)."""
    return {
        joint: dict(zip(ROS2_GAIN_NAMES, map(float, row), strict=True))
        for joint, row in zip(JOINT_NAMES, gain_set.per_joint(), strict=True)
    }


# ros2_controllers' pid_controller and control_toolbox's PID parameters, as named in
# https://control.ros.org/rolling/doc/ros2_controllers/pid_controller/doc/userdoc.html and
# https://control.ros.org/rolling/doc/api/structcontrol__toolbox_1_1AntiWindupStrategy.html
GAINS_YAML_HEADER = """\
# PID gains tuned by exojax ({method}, {iterations} iterations x {particles} particles, seed {seed},
# sides {sides}) and the controller they were tuned in.
#
# pid_controller (ros2_controllers; control_toolbox's PID), parameter names from
#   https://control.ros.org/rolling/doc/ros2_controllers/pid_controller/doc/userdoc.html
#   gains.<joint>.p, i, d: Kp (N m/rad), Ki (N m/(rad s)), Kd (N m s/rad) on e = q_ref - q (rad);
#   u_clamp_max/min: the torque limit (N m); antiwindup_strategy: conditional_integration;
#   i_clamp_max/min: unbounded (exojax's law has no integral clamp).
#   The derivative is of the position error (reference_and_state_interfaces: [position]).
# controller_manager.update_rate: 1 / control period (Hz).
# joint_trajectory_controller.gains: the same p, i, d in the form earlier exojax versions wrote.
# exojax (keys pid_controller has no name for):
#   sides: "shared" (left and right of a joint kind tuned as one) or "separate";
#   control_period_s: the period the loop was tuned at (the controller's: [loop] control_every
#     physics steps), s;
#   derivative_filter_tau_s: first-order low-pass on de/dt, alpha = dt / (tau + dt), s;
#   antiwindup: conditional_integration = the integral holds while the output is saturated and
#     the error drives it further into saturation;
#   torque_limit_nm: the actuators' limits, the clamp applied to the PID's output, N m;
#   joint_names: exojax's role (hip_l ... ankle_r) -> the robot's joint, as pid_controller names
#     it in dof_names and gains (the joint_trajectory_controller block keeps the roles);
#   subject: whom the gains were tuned for: height (m) and mass (kg) (null for a model file,
#     used as written), gait period (s), sides, model ("built-in", or the MJCF's path and its
#     model_sha256); `exojax evaluate` simulates this subject.
"""


def ros2_parameters(result: dict) -> dict:
    """gains.yaml's content: pid_controller's parameters for the six joints, the controller
    manager's rate, the former joint_trajectory_controller gains, and exojax's own keys."""
    gain_set = gainset.from_table(result["gains"])
    control = result["controller"]
    limits = control["torque_limit_nm"]
    # The robot's joint names where its model names them otherwise than exojax's roles.
    names = control.get("joint_names") or {role: role for role in JOINT_NAMES}
    pid = {
        names[joint]: {
            **gains,
            "u_clamp_max": limits[joint],
            "u_clamp_min": -limits[joint],
            "antiwindup_strategy": "conditional_integration",
            "i_clamp_max": math.inf,
            "i_clamp_min": -math.inf,
        }
        for joint, gains in to_ros2(gain_set).items()
    }
    return {
        "controller_manager": {
            "ros__parameters": {"update_rate": round(1.0 / control["control_period_s"])}
        },
        "pid_controller": {
            "ros__parameters": {
                "dof_names": [names[role] for role in JOINT_NAMES],
                "command_interface": "effort",
                "reference_and_state_interfaces": ["position"],
                "gains": pid,
            }
        },
        "joint_trajectory_controller": {"ros__parameters": {"gains": to_ros2(gain_set)}},
        "exojax": {
            "sides": gain_set.sides,
            "control_period_s": control["control_period_s"],
            "derivative_filter_tau_s": control["derivative_tau_s"],
            "antiwindup": control["antiwindup"],
            "torque_limit_nm": dict(limits),
            "joint_names": dict(names),
            # Whom the gains were tuned for (result.json's block); absent in an older result.
            **({"subject": dict(result["subject"])} if "subject" in result else {}),
        },
    }


def gains_yaml(result: dict) -> str:
    """gains.yaml's text: the header that documents it, then `ros2_parameters`."""
    import yaml  # noqa: PLC0415

    header = GAINS_YAML_HEADER.format(
        sides=result.get("sides", "shared"), **{k: result[k] for k in _HEADER_KEYS}
    )
    return header + yaml.safe_dump(ros2_parameters(result), sort_keys=False)


_HEADER_KEYS = ("method", "iterations", "particles", "seed")


def _check_joint_names(names) -> None:
    """gains.yaml's `exojax.joint_names` (absent, or role -> the robot's joint name), checked
    before the gains are looked up by its names (a list would be no dictionary key)."""
    if names is None:
        return
    if not isinstance(names, dict):
        raise GainsError(f"exojax.joint_names must map each joint to its name, got {names!r}")
    for role, name in names.items():
        if not isinstance(role, str) or not isinstance(name, str):
            raise GainsError(
                f"exojax.joint_names must map names to names (strings), got {role!r}: {name!r}"
            )


def from_yaml(raw) -> gainset.GainSet:
    """A gain set from gains.yaml's content: the `pid_controller` block, else the older
    `joint_trajectory_controller` one; six joints, collapsed to a shared set where the file's
    `exojax.sides` says "shared" (or, in the older form, where both sides are equal)."""
    if not isinstance(raw, dict):
        raise GainsError("gains.yaml must hold a pid_controller block")
    for controller in ("pid_controller", "joint_trajectory_controller"):
        block = raw.get(controller)
        if isinstance(block, dict):
            break
    else:
        raise GainsError("gains.yaml must hold a pid_controller block")
    params = block.get("ros__parameters")
    gains = params.get("gains") if isinstance(params, dict) else None
    info = raw.get("exojax")
    names = info.get("joint_names") if isinstance(info, dict) else None
    _check_joint_names(names)
    if controller == "pid_controller" and names and isinstance(gains, dict):
        # pid_controller's gains are keyed by the robot's joint names: back to exojax's roles.
        gains = {role: gains.get(name) for role, name in names.items()}
    where = f"{controller}.ros__parameters.gains"
    if not isinstance(gains, dict) or not any(name in gains for name in JOINT_NAMES):
        raise GainsError(f"gains.yaml has no {where} per joint ({', '.join(JOINT_NAMES)})")
    gain_set = gainset.from_table(gains, ROS2_GAIN_NAMES, where)
    sides = info.get("sides") if isinstance(info, dict) else None
    if sides == "separate":
        return gain_set
    left, right = gain_set.values[:3], gain_set.values[3:]
    return gain_set.as_groups(3) if sides == "shared" or np.array_equal(left, right) else gain_set
