"""The robot's gains file: gains.yaml for ros2_controllers' `pid_controller`, written from a
tune's result and read back into a gain set.

gains.yaml is a ROS 2 parameter file: every top-level key is a node, its parameters under
`ros__parameters`. `controller_manager` holds the update rate and pid_controller's plugin;
`pid_controller` the gains and the clamps the simulation used, in the keys of the release's
parameter definition (`PID_CONTROLLER_RELEASE`), keyed by the robot's joint names;
`joint_trajectory_controller` the same p, i, d in the form earlier exojax versions wrote (still
read); `exojax_tuning` exojax's own keys (sides, law, joint_names, subject, the loop it was
tuned in), which earlier versions wrote as a top-level `exojax:` block (still read). Everything
here is pure: writing a file is `exojax.runs.gains_files`', reading one too.
"""

from __future__ import annotations

import math
import pathlib
import sys

import numpy as np

from exojax.core import gainset
from exojax.core.gainset import GainsError
from exojax.core.joints import JOINT_NAMES

# ros2_control's names for Kp, Ki, Kd.
ROS2_GAIN_NAMES = ("p", "i", "d")


def to_ros2(gain_set: gainset.GainSet) -> dict:
    """{joint: {"p", "i", "d"}} for the six joints (a shared set on both sides)."""
    return {
        joint: dict(zip(ROS2_GAIN_NAMES, map(float, row[:3]), strict=True))
        for joint, row in zip(JOINT_NAMES, gain_set.per_joint(), strict=True)
    }


# The release whose parameter definition the pid_controller block follows: ros2_controllers
# 6.9.0 (commit 94e74de35f9d04f313aca8f29df66c3a76004aa7), pid_controller/src/pid_controller.yaml
# (generate_parameter_library). The block holds no key that file does not define.
PID_CONTROLLER_RELEASE = "ros2_controllers 6.9.0 (94e74de35f9d04f313aca8f29df66c3a76004aa7)"
PID_CONTROLLER_PLUGIN = "pid_controller/PidController"
# The node that holds what only exojax reads (rcl's format: a node's parameters sit under
# ros__parameters; no node of the robot is named so, so the robot ignores it).
EXOJAX_NODE = "exojax_tuning"
# The law a result was tuned with where it names none: exojax's own (`exojax.core.pid`).
EXOJAX_LAW = "exojax"
# The exojax block's key of each joint's tuned filter Tf, by role.
TAU_PER_JOINT = "derivative_filter_tau_per_joint_s"

GAINS_YAML_HEADER = """\
# PID gains {origin} and the controller they were tuned in.
{warnings}#
# A ROS 2 parameter file (rcl_yaml_param_parser's format: each top-level key a node, its
# parameters under ros__parameters), for the controller manager to load.
# pid_controller: ros2_controllers' PidController, its keys those of pid_controller/src/
#   pid_controller.yaml in {release}:
#   gains.<joint>.p, i, d: Kp (N m/rad), Ki (N m/(rad s)), Kd (N m s/rad) on e = q_ref - q (rad);
#   u_clamp_max/min: the torque limit the gains were simulated with (N m); antiwindup_strategy:
#   conditional_integration; i_clamp_max/min: unbounded (exojax's law has no integral clamp).
#   With law "ros2" (control_toolbox's Pid, the law pid_controller runs: exojax.core.pid.
#   ros2_step) the strategy, tracking_time_constant, error_deadband, u_clamp and i_clamp are
#   the ones simulated.
#   reference_and_state_interfaces: the interfaces simulated: [position] (the derivative of the
#   position error, its difference over the period) or, law "ros2" only, [position, velocity]
#   (the derivative term on the velocity error, reference velocity less the measured velocity).
#   `exojax evaluate --gains` simulates u_clamp as written (at most the model's limit) and
#   refuses an update_rate, antiwindup_strategy or i_clamp it cannot simulate.
# controller_manager: update_rate = 1 / control period (Hz); pid_controller's plugin type.
# joint_trajectory_controller.gains: the same p, i, d (by the robot's joint names) in the form
#   earlier exojax versions wrote; the controller manager loads no such controller from here.
# {node} (exojax's own keys, which no controller reads):
#   sides: "shared" (left and right of a joint kind tuned as one) or "separate";
#   law: the PID law simulated ("exojax": exojax.core.pid.step, a filtered derivative;
#     "ros2": control_toolbox's Pid as pid_controller runs it, exojax.core.pid.ros2_step);
#   control_period_s: the period the loop was tuned at (the controller's: [loop] control_every
#     physics steps), s;
#   derivative_filter_tau_s: first-order low-pass on de/dt, alpha = dt / (tau + dt), s (where
#     each joint's was tuned, [control] tune_derivative_tau, the search's centre);
#   derivative_filter_tau_per_joint_s: each joint's tuned tau (by role), s, the one simulated
#     (present only where tuned);
#   antiwindup: conditional_integration = the integral holds while the output is saturated and
#     the error drives it further into saturation;
#   torque_limit_nm: the model's actuator limits (by role), N m;
#   joint_names: exojax's role (hip_l ... ankle_r) -> the robot's joint, as pid_controller names
#     it in dof_names and gains;
#   subject: whom the gains were tuned for: height (m) and mass (kg) (absent for a model file,
#     used as written), gait period (s), sides, model ("built-in", or the MJCF's path and its
#     model_sha256); `exojax evaluate` simulates this subject.
"""


def law_warning(result: dict) -> str | None:
    """Why pid_controller cannot run the law the gains were tuned with (one line), or None.

    exojax's law filters the derivative (`derivative_tau_s` > 0); pid_controller has no filter
    on its derivative term: on the robot the same gains act on an unfiltered derivative.
    """
    control = result["controller"]
    tau = float(control.get("derivative_tau_s", 0.0))
    tuned = result.get(gainset.TAU_KEY)
    if control.get("law", EXOJAX_LAW) != EXOJAX_LAW:
        return None
    if isinstance(tuned, dict):  # each group's own Tf, tuned with the gains
        taus = ", ".join(f"{group} {float(t):g}" for group, t in tuned.items())
        return (
            f"pid_controller cannot run the law these gains were tuned with: exojax's derivative "
            f"is low-pass filtered (tau tuned per group, s: {taus}), pid_controller's is not"
        )
    if tau > 0:
        return (
            f"pid_controller cannot run the law these gains were tuned with: exojax's derivative "
            f"is low-pass filtered (tau {tau:g} s), pid_controller's is not"
        )
    return None


def warning_line(path, warning: str) -> str:
    """The stderr line that tells a written gains file's warning."""
    return f"exojax: warning: {path}: {warning}"


def margin_warning(result: dict) -> str | None:
    """One line where result.json says the set misses its stability-margin floor, else None."""
    check = result.get("margin_check") or result.get("margin_floor")
    if not isinstance(check, dict) or check.get("met", True):
        return None
    found = result.get("margins") or {}
    gms = [m.get("gain_margin_db") for m in found.values() if isinstance(m, dict)]
    pms = [m.get("phase_margin_deg") for m in found.values() if isinstance(m, dict)]
    gm = min((g for g in gms if g is not None), default=None)
    pm = min((p for p in pms if p is not None), default=None)
    unstable = [k for k, m in found.items() if isinstance(m, dict) and m.get("stable") is False]
    has = ", ".join(
        [
            f"gain margin {'inf' if gm is None else f'{gm:.1f}'} dB",
            f"phase margin {'inf' if pm is None else f'{pm:.1f}'} deg",
            *([f"unstable: {', '.join(unstable)}"] if unstable else []),
        ]
    )
    return (
        f"the set misses the stability-margin floor (gain margin >= "
        f"{check.get('min_gain_margin_db', 0):g} dB, phase margin >= "
        f"{check.get('min_phase_margin_deg', 0):g} deg): its worst are {has}"
    )


def divergence_warning(result: dict) -> str | None:
    """One line where result.json's chosen set diverged on the evaluation stream (an ITAE of
    inf, null in the file: the rollout left the reference past `[control] max_error`), naming
    the groups."""
    itae = result.get("itae") or {}
    diverged = [g for g, v in itae.items() if g != "total" and (v is None or not math.isfinite(v))]
    if not diverged:
        return None
    return (
        f"the set diverged when re-simulated on the evaluation stream ({', '.join(diverged)}): "
        "do not load these gains; tune longer, with more particles, or under "
        "[control] max_limit_fraction"
    )


def _robot_names(control: dict) -> dict:
    """role -> the robot's joint name (the roles themselves where the result names none)."""
    return control.get("joint_names") or {role: role for role in JOINT_NAMES}


def _law_parameters(control: dict, joint: str, clamp: float) -> dict:
    """pid_controller's per-joint keys beyond p, i, d, as the simulated law ran: exojax's law
    clamps to the torque limit and integrates conditionally, with no integral clamp; the ros2
    law (`exojax.core.pid.ros2_step`) with its own strategy, clamps and deadband."""
    ros2 = control.get("ros2") if control.get("law") == "ros2" else None
    if ros2 is None:
        return {
            "u_clamp_max": clamp,
            "u_clamp_min": -clamp,
            "antiwindup_strategy": "conditional_integration",
            "i_clamp_max": math.inf,
            "i_clamp_min": -math.inf,
        }
    i_max, i_min = ros2["i_clamp_max"], ros2["i_clamp_min"]
    return {
        "u_clamp_max": min(clamp, float(ros2["u_clamp_max"][joint])),
        "u_clamp_min": max(-clamp, float(ros2["u_clamp_min"][joint])),
        "antiwindup_strategy": ros2["antiwindup_strategy"],
        "tracking_time_constant": float(ros2["tracking_time_constant"]),
        "error_deadband": float(ros2["error_deadband"]),
        "i_clamp_max": math.inf if i_max is None else float(i_max),
        "i_clamp_min": -math.inf if i_min is None else float(i_min),
    }


def interfaces_of(control: dict) -> list[str]:
    """pid_controller's reference_and_state_interfaces as the result's law ran: the ros2 law's
    (`[control] reference_and_state_interfaces`), ["position"] for any other or an older result."""
    ros2 = control.get("ros2") if control.get("law") == "ros2" else None
    return list((ros2 or {}).get("reference_and_state_interfaces") or ["position"])


def ros2_parameters(result: dict) -> dict:
    """gains.yaml's content: the controller manager's rate and plugin, pid_controller's
    parameters for the six joints, the former joint_trajectory_controller gains, and exojax's
    own keys in the `exojax_tuning` node; every value one rcl reads (no null, no empty list)."""
    gain_set = gainset.from_json(result)
    control = result["controller"]
    limits = control["torque_limit_nm"]
    # The torque limit the simulation clamped to: the model's, or the one a file lowered it to.
    clamp = control.get("u_clamp_nm") or limits
    names = _robot_names(control)
    by_role = to_ros2(gain_set)
    pid = {
        names[joint]: {**gains, **_law_parameters(control, joint, float(clamp[joint]))}
        for joint, gains in by_role.items()
    }
    subject = {k: v for k, v in dict(result.get("subject") or {}).items() if v is not None}
    own = {
        "sides": gain_set.sides,
        "law": control.get("law", EXOJAX_LAW),
        "control_period_s": float(control["control_period_s"]),
        "derivative_filter_tau_s": float(control["derivative_tau_s"]),
        # Each joint's tuned Tf, the one simulated ([control] tune_derivative_tau).
        **(
            {
                TAU_PER_JOINT: dict(
                    zip(JOINT_NAMES, map(float, gain_set.per_joint()[:, 3]), strict=True)
                )
            }
            if gain_set.derivative_tau is not None
            else {}
        ),
        "antiwindup": control["antiwindup"],
        "torque_limit_nm": {k: float(v) for k, v in limits.items()},
        "joint_names": dict(names),
        # Whom the gains were tuned for (result.json's block); absent in an older result.
        **({"subject": subject} if subject else {}),
        **({"predicted_from": result["predicted_from"]} if "predicted_from" in result else {}),
    }
    return {
        "controller_manager": {
            "ros__parameters": {
                "update_rate": round(1.0 / control["control_period_s"]),
                "pid_controller": {"type": PID_CONTROLLER_PLUGIN},
            }
        },
        "pid_controller": {
            "ros__parameters": {
                "dof_names": [names[role] for role in JOINT_NAMES],
                "command_interface": "effort",
                "reference_and_state_interfaces": interfaces_of(control),
                "gains": pid,
            }
        },
        "joint_trajectory_controller": {
            "ros__parameters": {"gains": {names[r]: dict(g) for r, g in by_role.items()}}
        },
        EXOJAX_NODE: {"ros__parameters": own},
    }


def warnings_of(result: dict) -> list[str]:
    """The lines gains.yaml's header warns with: a set that diverged, the law pid_controller
    cannot run, the stability-margin floor missed."""
    found = (divergence_warning(result), law_warning(result), margin_warning(result))
    return [w for w in found if w]


def gains_yaml(result: dict, origin: str | None = None) -> str:
    """gains.yaml's text: the header that documents it (and warns), then `ros2_parameters`.

    Args:
        origin: how the gains came to be, for the header's first line; None: the tune's
            method, iterations, particles, seed and sides from `result`.
    """
    if origin is None:
        origin = (
            "tuned by exojax ({method}, {iterations} iterations x {particles} particles, seed "
            "{seed}, sides {sides})"
        ).format(sides=result.get("sides", "shared"), **{k: result[k] for k in _HEADER_KEYS})
    warnings = "".join(f"# WARNING: {w}\n" for w in warnings_of(result))
    header = GAINS_YAML_HEADER.format(
        origin=origin, warnings=warnings, release=PID_CONTROLLER_RELEASE, node=EXOJAX_NODE
    )
    return header + _dump(ros2_parameters(result))


def _dump(content: dict) -> str:
    """YAML as safe_dump writes it, without anchors and aliases (rcl's parser refuses one)."""
    import yaml  # noqa: PLC0415  (only a written gains.yaml pays for it)

    class Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data) -> bool:
            return True

    return yaml.dump(content, Dumper=Dumper, sort_keys=False)


_HEADER_KEYS = ("method", "iterations", "particles", "seed")


def exojax_keys(raw) -> tuple[dict | None, str]:
    """gains.yaml's exojax keys and where they are: the `exojax_tuning` node's parameters, or
    the top-level `exojax:` block earlier versions wrote; (None, where) where neither."""
    if isinstance(raw, dict):
        node = raw.get(EXOJAX_NODE)
        if isinstance(node, dict) and isinstance(node.get("ros__parameters"), dict):
            return node["ros__parameters"], f"{EXOJAX_NODE}.ros__parameters"
        if isinstance(raw.get("exojax"), dict):
            return raw["exojax"], "exojax"
    return None, f"{EXOJAX_NODE}.ros__parameters"


def _check_joint_names(names, where: str) -> None:
    """gains.yaml's `joint_names` (absent, or role -> the robot's joint name), checked before
    the gains are looked up by its names (a list would be no dictionary key)."""
    if names is None:
        return
    if not isinstance(names, dict):
        raise GainsError(f"{where}.joint_names must map each joint to its name, got {names!r}")
    for role, name in names.items():
        if not isinstance(role, str) or not isinstance(name, str):
            raise GainsError(
                f"{where}.joint_names must map names to names (strings), got {role!r}: {name!r}"
            )


def _controller_gains(raw) -> tuple[str, dict | None, dict | None]:
    """(controller, its gains keyed by role, the names) of gains.yaml's content: the
    `pid_controller` block, else the older `joint_trajectory_controller` one."""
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
    info, where = exojax_keys(raw)
    names = info.get("joint_names") if info is not None else None
    _check_joint_names(names, where)
    if names and isinstance(gains, dict) and not any(role in gains for role in JOINT_NAMES):
        # Gains keyed by the robot's joint names: back to exojax's roles.
        gains = {role: gains.get(name) for role, name in names.items()}
    return controller, gains, names


def from_yaml(raw) -> gainset.GainSet:
    """A gain set from gains.yaml's content: the `pid_controller` block, else the older
    `joint_trajectory_controller` one; six joints, collapsed to a shared set where the file's
    `sides` says "shared" (or, in the older form, where both sides are equal)."""
    controller, gains, _ = _controller_gains(raw)
    where = f"{controller}.ros__parameters.gains"
    if not isinstance(gains, dict) or not any(name in gains for name in JOINT_NAMES):
        raise GainsError(f"gains.yaml has no {where} per joint ({', '.join(JOINT_NAMES)})")
    gain_set = gainset.from_table(gains, ROS2_GAIN_NAMES, where)
    info, block = exojax_keys(raw)
    if info is not None and TAU_PER_JOINT in info:  # each joint's tuned Tf, simulated as such
        taus = gainset.tau_values(info[TAU_PER_JOINT], JOINT_NAMES, f"{block}.{TAU_PER_JOINT}")
        gain_set = gain_set.with_tau(taus)
    sides = info.get("sides") if info is not None else None
    if sides == "separate":
        return gain_set
    left, right = gain_set.values[:3], gain_set.values[3:]
    return gain_set.as_groups(3) if sides == "shared" or np.array_equal(left, right) else gain_set


# pid_controller's keys per joint that set how the law runs, beside p, i, d (the definition's
# defaults where a file leaves them out).
LOOP_KEYS = (
    "u_clamp_max",
    "u_clamp_min",
    "i_clamp_max",
    "i_clamp_min",
    "antiwindup_strategy",
    "tracking_time_constant",
    "error_deadband",
)


def robot_settings(raw) -> dict:
    """What of gains.yaml sets how the controller runs, beyond the gains, as the file says it.

    Returns:
        {"update_rate": Hz or None, "joints": {role: {key: value}} of `LOOP_KEYS` and
        "feedforward_gain" the pid_controller block holds, "interfaces": its
        reference_and_state_interfaces (None where absent), "derivative_filter_tau_s" and
        "law" (exojax's keys; None where absent), "names": role -> the joint's name in the file}.
        An older file (joint_trajectory_controller only) gives no joint keys.
    """
    controller, gains, names = _controller_gains(raw)
    joints, interfaces = {}, None
    if controller == "pid_controller":
        params = raw["pid_controller"].get("ros__parameters")
        interfaces = (params or {}).get("reference_and_state_interfaces")
    if controller == "pid_controller" and isinstance(gains, dict):
        keys = (*LOOP_KEYS, "feedforward_gain")
        for role, entry in gains.items():
            if isinstance(entry, dict):
                joints[role] = {k: entry[k] for k in keys if k in entry}
    manager = raw.get("controller_manager")
    params = manager.get("ros__parameters") if isinstance(manager, dict) else None
    rate = params.get("update_rate") if isinstance(params, dict) else None
    info, _ = exojax_keys(raw)
    info = info or {}
    return {
        "update_rate": rate,
        "joints": joints,
        "interfaces": interfaces,
        "derivative_filter_tau_s": info.get("derivative_filter_tau_s"),
        "law": info.get("law"),
        "names": dict(names or {role: role for role in JOINT_NAMES}),
    }


def write_robot_file(path: str | pathlib.Path, result: dict, origin: str | None = None) -> list:
    """gains.yaml (`export.gains_yaml`) at `path`; the line for stderr (`warn`) where
    pid_controller cannot run the law the gains were tuned with (its header says so too)."""
    pathlib.Path(path).write_text(gains_yaml(result, origin))
    return [w for w in (law_warning(result),) if w]


def warn(path, warnings: list, file=None) -> None:
    """One stderr line per warning of a written gains.yaml."""
    for line in warnings:
        print(warning_line(path, line), file=file or sys.stderr)
