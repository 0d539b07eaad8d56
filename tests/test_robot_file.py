"""gains.yaml is a file the robot loads and exactly what was tuned: pid_controller's block holds
only the keys its parameter definition defines, the file obeys rcl's parameter-file format, and
`exojax evaluate --gains gains.yaml` simulates what the file says or refuses in one line."""

import json
import pathlib
import re

import numpy as np
import pytest
import yaml

from exojax import cli
from exojax import config as cfg
from exojax.core import gainset
from exojax.core.joints import JOINT_NAMES
from exojax.runs import export, gains_files
from exojax.tuning import result as tuning_result

ROOT = pathlib.Path(__file__).resolve().parent.parent
QUICK = ROOT / "experiments" / "quick.toml"
GAINS = {
    "hip": {"kp": 600.0, "ki": 300.0, "kd": 30.0},
    "knee": {"kp": 400.0, "ki": 200.0, "kd": 20.0},
    "ankle": {"kp": 150.0, "ki": 60.0, "kd": 5.0},
}
RENAMED = {role: f"J_{role.upper()}" for role in JOINT_NAMES}

# pid_controller's parameters as ros2_controllers defines them: pid_controller/src/
# pid_controller.yaml (generate_parameter_library) at ros-controls/ros2_controllers commit
# 94e74de35f9d04f313aca8f29df66c3a76004aa7 (release 6.9.0), name -> type.
PID_CONTROLLER_KEYS = {
    "dof_names": "string_array",
    "reference_and_state_dof_names": "string_array",
    "command_interface": "string",
    "reference_and_state_interfaces": "string_array",
    "set_current_state_as_first_setpoint": "bool",
    "use_external_measured_states": "bool",
    "gains": "map",  # gains.__map_dof_names: the keys below, per dof name
}
PID_GAIN_KEYS = {
    "p": "double",
    "i": "double",
    "d": "double",
    "u_clamp_max": "double",
    "u_clamp_min": "double",
    "i_clamp_max": "double",
    "i_clamp_min": "double",
    "antiwindup_strategy": "string",  # one_of: back_calculation, conditional_integration, none
    "tracking_time_constant": "double",
    "error_deadband": "double",
    "feedforward_gain": "double",
    "angle_wraparound": "bool",
    "save_i_term": "bool",
    "activate_state_publisher": "bool",
}
ANTIWINDUP = ("back_calculation", "conditional_integration", "none")
TYPES = {"double": float, "string": str, "bool": bool}


def _result(names=None, **controller) -> dict:
    """A result.json's content as a tune of quick.toml's model writes it."""
    config = cfg.load(QUICK)
    control = tuning_result.controller(cfg.build_task(config))
    if names is not None:
        control["joint_names"] = dict(names)
    control.update(controller)
    return {
        "gains": GAINS,
        "method": "apso",
        "iterations": 1,
        "particles": 2,
        "seed": 0,
        "subject": gains_files.subject_block(config, "shared"),
        "controller": control,
    }


# rcl's parameter-file format, as rcl_yaml_param_parser (ros2/rcl, src/parse.c) reads it: every
# top-level key a node name or a namespace path, whose map holds further names down to
# `ros__parameters`; no scalar or list before it ("Cannot have a value before ros__parameters"),
# no aliases ("Will not support aliasing"); under it parameter names, each a map (a parameter
# namespace), a scalar (bool, integer, double, string; an empty value is "No value") or a
# non-empty list of scalars of one type ("Sequence should be of same type").
_NAME = re.compile(r"\*\*|\*|[A-Za-z_~{][A-Za-z0-9_{}]*")


def check_rcl_format(text: str) -> None:
    for event in yaml.parse(text):
        assert not isinstance(event, yaml.AliasEvent), "rcl refuses an alias"
        assert getattr(event, "anchor", None) is None, "rcl refuses an anchor"
    raw = yaml.safe_load(text)
    assert isinstance(raw, dict) and raw
    for key, value in raw.items():
        assert key != "ros__parameters", "no node names before ros__parameters"
        _node(key, value, key)


def _node(key, value, where: str) -> None:
    assert isinstance(key, str) and key, where
    segments = key.strip("/").split("/")
    assert all(_NAME.fullmatch(s) for s in segments), f"{where}: not a node name or namespace"
    assert isinstance(value, dict) and value, f"{where}: a value before ros__parameters"
    for k, v in value.items():
        if k == "ros__parameters":
            assert isinstance(v, dict) and v, f"{where}.ros__parameters holds no parameter"
            _parameters(v, f"{where}.ros__parameters")
        else:
            _node(k, v, f"{where}.{k}")


def _parameters(params: dict, where: str) -> None:
    for k, v in params.items():
        assert isinstance(k, str) and k, f"{where}: a parameter name must be a string"
        here = f"{where}.{k}"
        if isinstance(v, dict):
            assert v, f"{here}: an empty namespace"
            _parameters(v, here)
        elif isinstance(v, list):
            assert v, f"{here}: an empty list"
            assert type(v[0]) in (bool, int, float, str), here
            assert all(type(x) is type(v[0]) for x in v), f"{here}: a list of mixed types"
        else:
            assert type(v) in (bool, int, float, str), f"{here}: {v!r} is no parameter value"


def test_rcl_format_check_catches_the_former_file():
    """The check refuses what rcl refuses: the former top-level `exojax:` block (a value at the
    node-name level), a null, a list of mixed types, an alias."""
    for bad in (
        "exojax:\n  sides: shared\n",
        "n:\n  ros__parameters:\n    x: null\n",
        "n:\n  ros__parameters:\n    x: [1, 2.5]\n",
        "n:\n  ros__parameters:\n    a: &x [1]\n    b: *x\n",
        "ros__parameters:\n  x: 1\n",
    ):
        with pytest.raises(AssertionError):
            check_rcl_format(bad)
    check_rcl_format("/ns/n:\n  ros__parameters:\n    x: 1\n    y: {z: [a, b]}\n")


@pytest.mark.parametrize("names", [None, RENAMED])
def test_gains_yaml_is_a_parameter_file_the_robot_loads(names):
    """Every top-level key is a node with its parameters under ros__parameters; pid_controller's
    block holds only keys of its definition, typed as it types them, keyed by the robot's joints;
    the controller manager names pid_controller's plugin; exojax's keys sit in a node."""
    result = _result(names)
    text = export.gains_yaml(result)
    check_rcl_format(text)
    raw = yaml.safe_load(text)
    assert set(raw) == {
        "controller_manager",
        "pid_controller",
        "joint_trajectory_controller",
        export.EXOJAX_NODE,
    }
    manager = raw["controller_manager"]["ros__parameters"]
    assert manager["pid_controller"] == {"type": "pid_controller/PidController"}
    assert isinstance(manager["update_rate"], int)
    pid = raw["pid_controller"]["ros__parameters"]
    assert set(pid) <= set(PID_CONTROLLER_KEYS)
    robot = names or {role: role for role in JOINT_NAMES}
    assert pid["dof_names"] == [robot[r] for r in JOINT_NAMES]
    assert set(pid["gains"]) == set(pid["dof_names"])
    limits = result["controller"]["torque_limit_nm"]
    for role in JOINT_NAMES:
        entry = pid["gains"][robot[role]]
        assert set(entry) <= set(PID_GAIN_KEYS)
        for key, value in entry.items():
            assert type(value) is TYPES[PID_GAIN_KEYS[key]], (key, value)
        assert entry["antiwindup_strategy"] in ANTIWINDUP
        # What the simulation used: the model's torque limit, no integral clamp.
        assert entry["u_clamp_max"] == limits[role] == -entry["u_clamp_min"]
        assert entry["i_clamp_max"] == np.inf and entry["i_clamp_min"] == -np.inf
    # The former block binds to the robot's joints too, not to exojax's roles.
    former = raw["joint_trajectory_controller"]["ros__parameters"]["gains"]
    assert set(former) == set(robot.values())
    own = raw[export.EXOJAX_NODE]["ros__parameters"]
    assert own["joint_names"] == robot and own["law"] == "exojax"
    assert export.from_yaml(raw) == gainset.from_table(GAINS)


def test_the_former_exojax_block_still_reads():
    """A gains.yaml of the previous version (exojax's keys in a top-level `exojax:` block) reads
    back: its gains by the robot's names, its subject."""
    raw = yaml.safe_load(export.gains_yaml(_result(RENAMED)))
    raw["exojax"] = raw.pop(export.EXOJAX_NODE)["ros__parameters"]
    assert export.from_yaml(raw) == gainset.from_table(GAINS)
    assert gains_files.made_for(raw)["model"] == "built-in"


def test_a_law_pid_controller_cannot_run_warns_in_the_header_and_on_stderr(tmp_path, capsys):
    """exojax's filtered derivative: one stderr line and the header says it; an unfiltered law
    warns nowhere."""
    path = tmp_path / "gains.yaml"
    export.warn(path, export.write_robot_file(path, _result()))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pid_controller cannot run the law" in err[0], err
    assert "# WARNING: pid_controller cannot run the law" in path.read_text()
    assert export.law_warning(_result(derivative_tau_s=0.0)) is None
    assert export.law_warning(_result(law="pid_controller")) is None


def test_a_missed_margin_floor_is_one_header_line():
    result = _result()
    result["margins"] = {
        "hip": {"gain_margin_db": 4.25, "phase_margin_deg": 40.0, "stable": True},
        "knee": {"gain_margin_db": None, "phase_margin_deg": 22.5, "stable": True},
    }
    assert "stability-margin floor" not in export.gains_yaml(result)
    for key in ("margin_floor", "margin_check"):
        floor = {"min_gain_margin_db": 6.0, "min_phase_margin_deg": 30.0, "met": False}
        lines = [
            line
            for line in export.gains_yaml({**result, key: floor}).splitlines()
            if "stability-margin floor" in line
        ]
        assert len(lines) == 1, lines
        assert "6 dB" in lines[0] and "30 deg" in lines[0]
        assert "4.2 dB" in lines[0] and "22.5 deg" in lines[0]
        met = {**floor, "met": True}
        assert "stability-margin floor" not in export.gains_yaml({**result, key: met})


def test_a_set_that_diverged_is_one_header_line():
    """A chosen set whose re-simulation diverged (result.json's ITAE null) says so first."""
    assert export.divergence_warning(_result()) is None
    result = {**_result(), "itae": {"hip": 0.4, "knee": None, "ankle": None, "total": None}}
    lines = [line for line in export.gains_yaml(result).splitlines() if "diverged" in line]
    assert len(lines) == 1 and lines[0].startswith("# WARNING: the set diverged"), lines
    assert "(knee, ankle)" in lines[0] and "do not load" in lines[0]
    finite = {**result, "itae": {"hip": 0.4, "knee": 0.5, "ankle": 0.4, "total": 1.3}}
    assert "diverged" not in export.gains_yaml(finite)


def _evaluate(tmp_path, capsys, raw, name):
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    out = tmp_path / name
    code = cli.main(["evaluate", "--gains", str(path), "--config", str(QUICK), "--out", str(out)])
    captured = capsys.readouterr()
    return code, captured.err, out


def test_evaluate_simulates_the_files_u_clamp(tmp_path, capsys):
    """Clamping the knees to 10 N m in gains.yaml clamps the next evaluation's knee torque."""
    raw = yaml.safe_load(export.gains_yaml(_result()))
    code, err, out = _evaluate(tmp_path, capsys, raw, "as_tuned")
    assert code in (0, 1), err
    before = json.loads((out / "metrics.json").read_text())
    assert before["peak_torque_nm"]["knee"] > 10
    for role in ("knee_l", "knee_r"):
        entry = raw["pid_controller"]["ros__parameters"]["gains"][role]
        entry["u_clamp_max"], entry["u_clamp_min"] = 10.0, -10.0
    code, err, out = _evaluate(tmp_path, capsys, raw, "clamped")
    assert code in (0, 1), err
    after = json.loads((out / "metrics.json").read_text())
    assert after["peak_torque_nm"]["knee"] <= 10 + 1e-9
    assert after["torque_limit_nm"]["knee_l"] == 10.0
    assert after["itae"]["total"] != before["itae"]["total"]


@pytest.mark.parametrize(
    "edit, said",
    [
        (
            lambda raw: raw["controller_manager"]["ros__parameters"].update(update_rate=100),
            ["update_rate is 100 Hz", "500 Hz"],
        ),
        (
            lambda raw: raw["pid_controller"]["ros__parameters"]["gains"]["hip_l"].update(
                antiwindup_strategy="back_calculation"
            ),
            ["'back_calculation'", "'conditional_integration'"],
        ),
        (
            lambda raw: raw["pid_controller"]["ros__parameters"]["gains"]["ankle_r"].update(
                i_clamp_max=2.0
            ),
            ["i_clamp_max is 2", "clamps the integral at inf"],
        ),
        (
            lambda raw: raw["pid_controller"]["ros__parameters"]["gains"]["knee_l"].update(
                u_clamp_max=1e4, u_clamp_min=-1e4
            ),
            ["u_clamp_max is 10000 N m", "the model's torque limit"],
        ),
        (
            lambda raw: raw["pid_controller"]["ros__parameters"]["gains"]["knee_l"].update(
                u_clamp_min=-5.0
            ),
            ["not symmetric"],
        ),
        (
            lambda raw: raw["pid_controller"]["ros__parameters"].update(
                reference_and_state_interfaces=["position", "velocity"]
            ),
            ["reference_and_state_interfaces is ['position', 'velocity']", "['position']"],
        ),
    ],
)
def test_what_the_simulation_cannot_run_is_refused_in_one_line(tmp_path, capsys, edit, said):
    raw = yaml.safe_load(export.gains_yaml(_result()))
    edit(raw)
    code, err, out = _evaluate(tmp_path, capsys, raw, "refused")
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, err
    assert all(s in lines[0] for s in said), lines[0]
    assert not (out / "metrics.json").exists()


def test_a_ros2_tune_exports_the_law_it_ran_and_evaluates_back_to_its_own_numbers(tmp_path):
    """Tuned with law = "ros2" (back-calculation), gains.yaml carries that strategy and the law's
    own keys, warns of no law pid_controller cannot run, and `evaluate --gains gains.yaml` with
    the run's config re-simulates the result's ITAE."""
    config = tmp_path / "ros2.toml"
    config.write_text(
        "[run]\nsteps = 200\nbackend = 'mujoco'\n[swarm]\nparticles = 4\niterations = 2\n"
        "[control]\nlaw = 'ros2'\nantiwindup_strategy = 'back_calculation'\n"
    )
    run = tmp_path / "run"
    assert cli.main(["tune", "--config", str(config), "--out", str(run)]) == 0
    text = (run / "gains.yaml").read_text()
    check_rcl_format(text)
    assert "cannot run the law" not in text
    gains = yaml.safe_load(text)["pid_controller"]["ros__parameters"]["gains"]
    for joint in JOINT_NAMES:
        entry = gains[joint]
        assert set(entry) <= set(PID_GAIN_KEYS)
        assert entry["antiwindup_strategy"] == "back_calculation"
        assert {"tracking_time_constant", "error_deadband"} <= set(entry)
    assert (
        cli.main(["evaluate", "--gains", str(run / "gains.yaml"), "--out", str(tmp_path / "e")])
        == 0
    )
    itae = json.loads((tmp_path / "e" / "metrics.json").read_text())["itae"]
    tuned = json.loads((run / "result.json").read_text())["itae"]
    for kind in ("hip", "knee", "ankle"):
        assert itae[kind] == pytest.approx(tuned[kind], rel=1e-9)
    # Under the ros2 law the config's clamps are what is simulated: a file that says otherwise
    # is refused in one line, never silently run with the config's.
    raw = yaml.safe_load(text)
    for joint in ("knee_l", "knee_r"):
        raw["pid_controller"]["ros__parameters"]["gains"][joint]["u_clamp_max"] = 10.0
    edited = tmp_path / "edited.yaml"
    edited.write_text(yaml.safe_dump(raw))
    code = cli.main(
        ["evaluate", "--gains", str(edited), "--config", str(config), "--out", str(tmp_path / "x")]
    )
    assert code == 2 and not (tmp_path / "x" / "metrics.json").exists()


def test_a_velocity_form_tune_exports_its_interfaces_and_evaluates_back(tmp_path, capsys):
    """Tuned with the ros2 law's velocity form, gains.yaml's pid_controller block says
    reference_and_state_interfaces [position, velocity] (a key of pid_controller.yaml),
    `evaluate --gains` re-simulates the result's ITAE, and a file that says [position] against
    the config (or a config of the position form against the file) is refused in one line."""
    config = tmp_path / "velocity.toml"
    text = (
        "[run]\nsteps = 200\nbackend = 'mujoco'\n[swarm]\nparticles = 4\niterations = 2\n"
        "[control]\nlaw = 'ros2'\nreference_and_state_interfaces = ['position', 'velocity']\n"
    )
    config.write_text(text)
    run = tmp_path / "run"
    assert cli.main(["tune", "--config", str(config), "--out", str(run)]) == 0
    result = json.loads((run / "result.json").read_text())
    assert result["controller"]["ros2"]["reference_and_state_interfaces"] == [
        "position",
        "velocity",
    ]
    written = (run / "gains.yaml").read_text()
    check_rcl_format(written)
    raw = yaml.safe_load(written)
    block = raw["pid_controller"]["ros__parameters"]
    assert set(block) <= set(PID_CONTROLLER_KEYS)
    assert block["reference_and_state_interfaces"] == ["position", "velocity"]
    out = tmp_path / "e"
    assert cli.main(["evaluate", "--gains", str(run / "gains.yaml"), "--out", str(out)]) == 0
    itae = json.loads((out / "metrics.json").read_text())["itae"]
    for kind in ("hip", "knee", "ankle"):
        assert itae[kind] == pytest.approx(result["itae"][kind], rel=1e-9)
    capsys.readouterr()
    block["reference_and_state_interfaces"] = ["position"]
    edited = tmp_path / "edited.yaml"
    edited.write_text(yaml.safe_dump(raw))
    argv = ["evaluate", "--gains", str(edited), "--config", str(config), "--out"]
    assert cli.main([*argv, str(tmp_path / "x")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "reference_and_state_interfaces is ['position']" in lines[0]
    assert not (tmp_path / "x" / "metrics.json").exists()
    position = tmp_path / "position.toml"
    position.write_text(text.replace("['position', 'velocity']", "['position']"))
    argv = ["evaluate", "--gains", str(run / "gains.yaml"), "--config", str(position), "--out"]
    assert cli.main([*argv, str(tmp_path / "y")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "['position', 'velocity']" in lines[0], lines
