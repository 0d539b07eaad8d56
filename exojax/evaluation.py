"""Re-simulate one gain set and report its metrics and traces (`python -m exojax evaluate`).

A shared gain set (3 joint kinds) is reported per kind, left and right pooled as the objective
pools them; a separate one (6 joints) per joint. Gains are read and checked by
`exojax.runs.gains_files` and `exojax.core.gainset`.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from exojax.config import Config, ConfigError, build_task
from exojax.control import disk_margins, margins
from exojax.core import gainset, loading, metrics, pid
from exojax.core.gainset import GainsError
from exojax.core.joints import JOINT_NAMES
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs import gains_files, jsonio

# The engines one gain set is re-simulated on ("auto" chooses for a tune's many rollouts, not here).
EVALUATION_BACKENDS = ("mujoco", "mjx")


def simulate(config: Config, gains, backend: str = "mujoco") -> tuple[dict, dict]:
    """(metrics, traces) of one gain set over the configured horizon.

    Args:
        config: the run's configuration (model, gait, horizon, controller).
        gains: a `GainSet`, or an array (3, 3) or (6, 3).
        backend: "mujoco" (the C engine) or "mjx".

    Returns:
        metrics.json's content (per joint kind, or per joint for a separate set, ITAE with its
        "total", "diverged": true where the rollout diverged, the "subject" simulated
        (`gains_files.subject_block`) and the user's "model_file" where one, the stability
        "margins" per group and their "margin_flags", see `exojax.control.margins`, the
        "disk_margins" of the six-joint loop, `exojax.control.disk_margins`, and the "loading"
        block, `exojax.core.loading`) and the traces.

    Raises:
        ConfigError: a backend other than "mujoco" or "mjx" (before anything runs).
    """
    if not isinstance(backend, str) or backend not in EVALUATION_BACKENDS:
        raise ConfigError(
            f"backend must be one of {', '.join(map(repr, EVALUATION_BACKENDS))}, got {backend!r}"
        )
    gain_set = gains_files.coerce(gains)
    task = build_task(config)
    if gain_set.derivative_tau is not None and task.control.law != "exojax":
        # Each group's tuned Tf is the exojax law's filter: no other law would read it.
        raise GainsError(
            f"these gains carry each group's tuned derivative filter Tf, which only "
            f'control.law = "exojax" runs; the config\'s law is "{task.control.law}"'
        )
    robot = getattr(gain_set, "robot", None)
    lowered = None
    if robot is not None:  # a gains.yaml: its controller as the file says it, or refused
        task, lowered = robot_task(task, robot, getattr(gain_set, "source", "") or "gains.yaml")
    if backend == "mjx":
        from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

        tr = rollout_mjx.traces(task, gain_set.values)
    else:
        tr = rollout_mujoco.traces(task, gain_set.values)
    point = rollout_mujoco.ankle_point_error(task, tr["q"])
    separate = gain_set.sides == "separate"
    report = metrics.trace_metrics(tr["t"], tr["qref"], tr["q"], tr["tau"], point, separate)
    report["itae"]["total"] = float(sum(report["itae"][k] for k in gain_set.names))
    # The integral of (u / u_max)^2 dt, what objective "itae+effort" weighs (legs summed per kind).
    effort = tr["effort"] if separate else metrics.per_kind(tr["effort"])
    report["effort_s"] = gainset.named(effort, total=True)
    if not np.all(np.isfinite(tr["itae"])):
        report["diverged"] = True
    if separate:
        report["sides"] = "separate"
    # Which model was simulated: --height and --mass may replace the run's own subject. The
    # "subject" block (`gains_files.subject_block`) names it for the user's model file too.
    if config.model.file:
        report["model_file"] = config.model.file
    report["subject"] = gains_files.subject_block(config, gain_set.sides)
    # The set's stability margins: each joint's loop linearised at poses of the gait.
    report["margins"] = margins.of_task(task, gain_set, config.gait.period, config.zn)
    report["margin_flags"] = margins.flags(report["margins"])
    # and the six joints' loop's disk margins, as result.json holds them
    report["disk_margins"] = disk_margins.of_task(task, gain_set, config.gait.period, config.zn)
    if lowered:
        # The torque limits the gains file's u_clamp lowered the model's to, N m by joint.
        report["torque_limit_nm"] = dict(
            zip(JOINT_NAMES, map(float, task.adr.torque_limit), strict=True)
        )
    # What the feet carry and how the command chatters, over the cycles after the first: the
    # feet where the engine recorded their forces (the C engine), the command always.
    report["loading"] = loading.block(tr, config.gait.period, task.adr.torque_limit, JOINT_NAMES)
    report["backend"] = backend
    report["steps"] = int(task.steps)
    report["dt"] = task.dt
    return report, tr


def write_grf(out: pathlib.Path, tr: dict, period: float) -> None:
    """grf.png into `out`: the feet's and the support's vertical force over the gait cycle
    (`exojax.runs.plots.grf`); nothing where the traces hold no forces (MJX's)."""
    if "foot_force" not in tr:
        return
    from exojax.runs import plots  # noqa: PLC0415 (a figure only where one is drawn)

    plots.grf({"gains": tr}, period, out / "grf.png", "Vertical force, cycles after the first")


# traces.npz's loading keys (`exojax.engines.mujoco.feet.replay`), beside the joint traces.
LOADING_TRACES = (
    "foot_force",
    "foot_sides",
    "support_force",
    "contact_geom_height",
    "contact_geom_x",
    "contact_geom_names",
    "contact_geom_side",
    "body_weight_n",
)

# What exojax's law (`exojax.core.pid`) runs, in pid_controller's terms.
ANTIWINDUP = "conditional_integration"
_TOLERANCE = 1e-9  # relative, for N m and s read back from a file


def robot_task(task, robot: dict, source: str):
    """The task with a gains file's controller (`export.robot_settings`): its u_clamp as the
    torque limits where below the model's; refused where the file says what the simulation
    cannot run or the config contradicts.

    Returns:
        (task, lowered): the task to simulate, and {role: N m} of the limits the file lowered.

    Raises:
        GainsError: one line naming the file's value and the config's (or the law's).
    """
    at = f"{source}: "
    rate = robot.get("update_rate")
    ours = 1.0 / task.control_dt
    if rate is not None:
        if isinstance(rate, bool) or not isinstance(rate, int | float) or rate <= 0:
            raise GainsError(f"{at}controller_manager update_rate must be a positive number")
        if round(ours) != rate:
            raise GainsError(
                f"{at}controller_manager update_rate is {rate:g} Hz but the config's controller "
                f"runs at {ours:g} Hz (loop.control_every {task.loop.control_every} x physics "
                f"step {task.dt:g} s): pass the config the gains were tuned with, or write "
                f"update_rate: {round(ours)}"
            )
    tau = robot.get("derivative_filter_tau_s")
    if tau is not None:
        tau = _number(tau, f"{at}derivative_filter_tau_s")
    if tau is not None and not _close(tau, task.control.derivative_tau):
        raise GainsError(
            f"{at}derivative_filter_tau_s is {tau:g} s but the config's control.derivative_tau "
            f"is {task.control.derivative_tau:g} s: pass the config the gains were tuned with"
        )
    law, config_law = robot.get("law"), getattr(task.control, "law", "exojax")
    if law is not None and law != config_law:
        raise GainsError(
            f"{at}the gains were tuned with law {law!r} but the config's is {config_law!r}: "
            "pass the config the gains were tuned with"
        )
    _check_interfaces(task, robot.get("interfaces"), at)
    names = robot.get("names", {})
    if config_law == "ros2":
        _check_ros2_joints(task, robot, names, at)
        return task, {}
    limits = np.array(task.adr.torque_limit, dtype=float)
    lowered = {}
    expected, law_name, i_clamps = _law_of(task)
    for k, role in enumerate(JOINT_NAMES):
        entry = robot.get("joints", {}).get(role) or {}
        key = f"{at}pid_controller gains.{names.get(role, role)}"
        strategy = entry.get("antiwindup_strategy", expected)
        if strategy != expected:
            raise GainsError(
                f"{key}.antiwindup_strategy is {strategy!r} but {law_name} (the config's) "
                f"runs {expected!r}: write antiwindup_strategy: {expected}, or pass the config "
                "the gains were tuned with"
            )
        for name, bound in i_clamps:
            value = _number(entry.get(name, bound), f"{key}.{name}")
            if value != bound:
                written = ".inf" if bound == math.inf else "-.inf" if bound == -math.inf else bound
                raise GainsError(
                    f"{key}.{name} is {value:g} but {law_name} (the config's) clamps the "
                    f"integral at {bound:g}: write {name}: {written}, or pass the config the "
                    "gains were tuned with"
                )
        ff = _number(entry.get("feedforward_gain", 0.0), f"{key}.feedforward_gain")
        if ff != 0:
            raise GainsError(f"{key}.feedforward_gain is {ff:g}: exojax's law has no feed-forward")
        if "u_clamp_max" not in entry and "u_clamp_min" not in entry:
            continue  # an older file: the model's limit, as it was tuned
        top = _number(entry.get("u_clamp_max", math.inf), f"{key}.u_clamp_max")
        bottom = _number(entry.get("u_clamp_min", -math.inf), f"{key}.u_clamp_min")
        if not _close(top, -bottom):
            raise GainsError(
                f"{key}: u_clamp_max {top:g} and u_clamp_min {bottom:g} N m are not symmetric: "
                "exojax's law clamps to +-one limit"
            )
        if top <= 0:
            raise GainsError(f"{key}.u_clamp_max is {top:g} N m: it must be positive")
        if top > limits[k] and not _close(top, limits[k]):
            raise GainsError(
                f"{key}.u_clamp_max is {top:g} N m but the model's torque limit there is "
                f"{limits[k]:g} N m: lower it to at most {limits[k]:g}, or pass the config of "
                "the model the gains were tuned on"
            )
        if top < limits[k] and not _close(top, limits[k]):
            limits[k] = top
            lowered[role] = float(top)
    if lowered:
        limits.flags.writeable = False
        task = dataclasses.replace(task, adr=dataclasses.replace(task.adr, torque_limit=limits))
    return task, lowered


def _check_interfaces(task, interfaces, at: str) -> None:
    """A gains file's reference_and_state_interfaces (absent: not checked, as an older file)
    must be the config's (`[control] reference_and_state_interfaces`): which error the
    derivative term acts on is the config's to say, and the config is what is simulated.

    Raises:
        GainsError: a value that is not a list of strings, or another than the config's.
    """
    if interfaces is None:
        return
    where = f"{at}pid_controller reference_and_state_interfaces"
    if not isinstance(interfaces, list) or not all(isinstance(i, str) for i in interfaces):
        raise GainsError(f"{where} must be a list of interface names, got {interfaces!r}")
    ours = list(getattr(task.control, "reference_and_state_interfaces", pid.POSITION))
    if interfaces != ours:
        raise GainsError(
            f"{where} is {interfaces} but the config's control.reference_and_state_interfaces "
            f"is {ours}: pass the config the gains were tuned with"
        )


def _check_ros2_joints(task, robot: dict, names: dict, at: str) -> None:
    """Under the ros2 law a gains file must state the config's law exactly: each joint's
    strategy, tracking_time_constant, error_deadband, i_clamp and u_clamp (`pid.u_bounds` of the
    model's limits); any other value is refused in one line, as the config is what is simulated.

    Raises:
        GainsError: the first value that differs, with the config's.
    """
    law = task.control.pid_law
    limits = np.array(task.adr.torque_limit, dtype=float)
    u_min, u_max = pid.u_bounds(law, limits)
    for k, role in enumerate(JOINT_NAMES):
        entry = robot.get("joints", {}).get(role) or {}
        key = f"{at}pid_controller gains.{names.get(role, role)}"
        wanted = {
            "antiwindup_strategy": law.antiwindup,
            "tracking_time_constant": float(law.tracking_time_constant),
            "error_deadband": float(law.error_deadband),
            "i_clamp_max": float(law.i_clamp_max),
            "i_clamp_min": float(law.i_clamp_min),
            "u_clamp_max": float(u_max[k]),
            "u_clamp_min": float(u_min[k]),
            "feedforward_gain": 0.0,
        }
        for name, value in wanted.items():
            if name not in entry:
                continue
            got = entry[name] if name == "antiwindup_strategy" else _number(entry[name], key)
            same = got == value if isinstance(value, str) else got == value or _close(got, value)
            if not same:
                raise GainsError(
                    f"{key}.{name} is {got!r} but the config's ros2 law runs {value!r}: write "
                    f"{name}: {value}, or pass the config the gains were tuned with"
                )


def _law_of(task) -> tuple[str, str, tuple[tuple[str, float], ...]]:
    """The config's law as a gains file must state it: its anti-windup strategy, its name in a
    message, and its integral clamps (pid_controller's i_clamp_max and i_clamp_min)."""
    if getattr(task.control, "law", "exojax") != "ros2":
        clamps = (("i_clamp_max", math.inf), ("i_clamp_min", -math.inf))
        return ANTIWINDUP, "exojax's law", clamps
    law = task.control.pid_law
    clamps = (("i_clamp_max", float(law.i_clamp_max)), ("i_clamp_min", float(law.i_clamp_min)))
    return law.antiwindup, "the ros2 law", clamps


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{where} must be a number, got {value!r}")
    return float(value)


def _close(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=_TOLERANCE, abs_tol=0.0)


def write(out: pathlib.Path, report: dict, tr: dict, gains) -> None:
    """metrics.json (the report and the gains) and traces.npz into `out`."""
    gain_set = gains_files.coerce(gains)
    out.mkdir(parents=True, exist_ok=True)
    report = dict(report, gains=gain_set.to_dict())
    # Strict JSON: a non-finite metric of a diverged rollout is null, as in result.json.
    jsonio.write_json(out / "metrics.json", report)
    np.savez(
        out / "traces.npz",
        t=tr["t"],
        qref=tr["qref"],
        q=tr["q"],
        ctrl=tr["ctrl"],
        tau=tr["tau"],
        joint_names=np.array(JOINT_NAMES),
        qpos0=tr["qpos0"],
        qvel0=tr["qvel0"],
        # The joints' velocities at each sample and the reference's velocity (rad/s): what the
        # ros2 law's velocity form measures and tracks (a replay needs them).
        **{k: tr[k] for k in ("dq", "vref") if k in tr},
        # The loading traces, where the engine recorded them (`feet.replay`; not MJX's).
        **{k: tr[k] for k in LOADING_TRACES if k in tr},
    )
