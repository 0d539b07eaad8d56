"""The gain-set type and its conversions: arrays, tables, result.json, gains JSON and gains.yaml."""

import json

import numpy as np
import pytest
import yaml

from exojax import zn
from exojax.core import gainset
from exojax.core.joints import JOINT_NAMES
from exojax.runs import export, gains_files

SHARED = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
SEPARATE = np.concatenate([SHARED, SHARED * 0.5])
LIMITS = {"hip_l": 100.0, "knee_l": 100.0, "ankle_l": 60.0} | {
    "hip_r": 100.0,
    "knee_r": 100.0,
    "ankle_r": 60.0,
}


def _result(values, sides="shared"):
    """result.json's content as `exojax.tuning.result.make_result` writes it, with the
    controller."""
    result = {
        "method": "apso",
        "iterations": 3,
        "particles": 4,
        "seed": 0,
        "gains": gainset.from_array(values).to_dict(),
        "controller": {
            "control_period_s": 0.002,
            "derivative_tau_s": 0.005,
            "antiwindup": "conditional_integration",
            "torque_limit_nm": LIMITS,
        },
    }
    if sides == "separate":
        result["sides"] = "separate"
    return result


def test_table_form_by_kind_and_by_joint():
    """A shared set's table is keyed by joint kind, a separate one's by joint, Kp Ki Kd inside."""
    shared = gainset.from_array(SHARED).to_dict()
    assert list(shared) == ["hip", "knee", "ankle"]
    assert shared["knee"] == {"kp": 400.0, "ki": 200.0, "kd": 20.0}
    separate = gainset.from_array(SEPARATE).to_dict()
    assert list(separate) == list(JOINT_NAMES)
    assert separate["knee_r"] == {"kp": 200.0, "ki": 100.0, "kd": 10.0}
    for values in (SHARED, SEPARATE):
        back = gainset.from_table(gainset.from_array(values).to_dict())
        np.testing.assert_array_equal(back.values, values)


def test_shared_set_runs_on_both_sides_and_sides_collapse_only_when_equal():
    """per_joint repeats a shared set on the right; a separate set becomes shared only where its
    sides are equal."""
    shared = gainset.from_array(SHARED)
    assert shared.sides == "shared" and gainset.from_array(SEPARATE).sides == "separate"
    np.testing.assert_array_equal(shared.per_joint(), np.concatenate([SHARED, SHARED]))
    assert shared.as_groups(6).as_groups(3) == shared
    with pytest.raises(gainset.GainsError, match="left and right gains differ"):
        gainset.from_array(SEPARATE).as_groups(3)


def test_the_values_cannot_be_changed_through_the_set_or_its_input():
    """A gain set copies its input and is read-only, so a caller's array never aliases it."""
    values = SHARED.copy()
    gain_set = gainset.from_array(values)
    values[0, 0] = -1.0
    assert gain_set.values[0, 0] == 600.0
    with pytest.raises(ValueError):
        gain_set.values[0, 0] = 1.0


@pytest.mark.parametrize(
    "table, message",
    [
        ({"hip": {"kp": 1, "ki": 1, "kd": 1}}, "gains file has no gains for the knee"),
        (
            {**gainset.from_array(SHARED).to_dict(), "hip": {"kp": -1, "ki": 0, "kd": 0}},
            "gains.hip.kp must be finite and not negative, got -1",
        ),
        (
            {**gainset.from_array(SHARED).to_dict(), "ankle": {"kp": "x", "ki": 0, "kd": 0}},
            "gains.ankle.kp must be a number, got 'x'",
        ),
        (
            {**gainset.from_array(SHARED).to_dict(), "knee": {"kp": True, "ki": 0, "kd": 0}},
            "gains.knee.kp must be a number, got True",
        ),
        ({"hip_l": {"kp": 1, "ki": 1, "kd": 1}}, "gains file has no gains for knee_l"),
        ([1, 2], "gains must be a table of joints"),
    ],
)
def test_bad_tables_give_one_line(table, message):
    """Every bad table ends in one GainsError line naming the key."""
    with pytest.raises(gainset.GainsError) as err:
        gainset.from_table(table)
    assert str(err.value) == message


def test_bad_arrays_are_refused():
    """An array of another shape, or with a negative or non-finite gain, is refused."""
    for values in (np.ones((2, 3)), np.ones((6, 2)), -SHARED, SHARED * np.inf):
        with pytest.raises(gainset.GainsError):
            gainset.from_array(values)


def test_zn_result_reads_as_gains_by_kind():
    """Z-N's result (ku and tu beside kp ki kd) is a shared gain set of its kp, ki, kd."""
    result = {
        k: {"ku": 9.0, "tu": 8.0, "kp": row[0], "ki": row[1], "kd": row[2]}
        for k, row in zip(("hip", "knee", "ankle"), SHARED, strict=True)
    }
    np.testing.assert_array_equal(zn.zn_array(result), SHARED)


def test_named_values_and_totals():
    """named() keys one number per group by kind or joint and adds their total on request."""
    assert gainset.named([1.0, 2.0, 3.0], total=True) == {
        "hip": 1.0,
        "knee": 2.0,
        "ankle": 3.0,
        "total": 6.0,
    }
    assert list(gainset.named(range(6))) == list(JOINT_NAMES)
    with pytest.raises(ValueError):
        gainset.named([1.0, 2.0])


@pytest.mark.parametrize("values, sides", [(SHARED, "shared"), (SEPARATE, "separate")])
def test_gains_yaml_has_pid_controller_names_and_reads_back(tmp_path, values, sides):
    """gains.yaml holds pid_controller's p, i, d, output clamps at the torque limits and the
    conditional-integration anti-windup per joint, the loop rate, and exojax's own keys; read
    back, it is the same gain set."""
    result = _result(values, sides)
    path = tmp_path / "gains.yaml"
    path.write_text(export.gains_yaml(result))
    raw = yaml.safe_load(path.read_text())
    params = raw["pid_controller"]["ros__parameters"]
    assert params["dof_names"] == list(JOINT_NAMES)
    assert params["command_interface"] == "effort"
    right = values[3] if sides == "separate" else values[0]
    assert params["gains"]["hip_r"] == {
        "p": right[0],
        "i": right[1],
        "d": right[2],
        "u_clamp_max": 100.0,
        "u_clamp_min": -100.0,
        "antiwindup_strategy": "conditional_integration",
        "i_clamp_max": float("inf"),
        "i_clamp_min": float("-inf"),
    }
    assert params["gains"]["ankle_l"]["u_clamp_max"] == 60.0
    assert raw["controller_manager"]["ros__parameters"]["update_rate"] == 500
    assert "exojax" not in raw  # exojax's keys are a node's parameters (rcl's format)
    assert raw["exojax_tuning"]["ros__parameters"] == {
        "sides": sides,
        "law": "exojax",
        "control_period_s": 0.002,
        "derivative_filter_tau_s": 0.005,
        "antiwindup": "conditional_integration",
        "torque_limit_nm": LIMITS,
        "joint_names": {role: role for role in JOINT_NAMES},  # a result that names none
    }
    assert gains_files.load(path) == gainset.from_array(values)


def test_the_former_gains_yaml_still_reads(tmp_path):
    """A gains.yaml of the former form (joint_trajectory_controller's {p, i, d} per joint) reads
    as the shared set it was written from."""
    former = {
        "joint_trajectory_controller": {
            "ros__parameters": {"gains": export.to_ros2(gainset.from_array(SHARED))}
        }
    }
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump(former))
    assert gains_files.load(path) == gainset.from_array(SHARED)


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("missing.json", None, "gains file not found"),
        ("bad.json", "{not json", "malformed JSON"),
        ("bad.yaml", "a: [1,", "malformed YAML"),
        ("empty.yaml", "x: 1\n", "must hold a pid_controller block"),
        ("nogains.yaml", "pid_controller: {ros__parameters: {}}\n", "has no pid_controller"),
        ("list.json", "[1, 2]", "gains file must hold"),
    ],
)
def test_unreadable_files_give_one_line(tmp_path, name, text, message):
    """A missing, malformed or wrongly shaped gains file is one GainsError line."""
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    with pytest.raises(gainset.GainsError, match=message) as err:
        gains_files.load(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


@pytest.mark.parametrize(
    "name, text, key",
    [
        ("gap.json", '{"gains": {"hip": {"kp": 1, "ki": 2, "kd": 3}}}', "the knee"),
        ("neg.json", '{"gains": {"hip": {"kp": -1, "ki": 2, "kd": 3}}}', "gains.hip.kp"),
        (
            "text.yaml",
            "pid_controller: {ros__parameters: {gains: {hip_l: {p: abc}}}}\n",
            "pid_controller.ros__parameters.gains.hip_l.p",
        ),
    ],
)
def test_a_bad_value_is_one_line_naming_the_file_and_the_key(tmp_path, name, text, key):
    """A gains file that reads but holds a bad or missing gain names the file and the key."""
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(gainset.GainsError) as err:
        gains_files.load(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message and key in message


def test_coerce_takes_what_a_notebook_holds(tmp_path):
    """A path, file content, a bare table, an array and a gain set all give the same set; only
    `gains_files` reads a path."""
    expected = gainset.from_array(SEPARATE)
    content = {"gains": expected.to_dict()}
    path = tmp_path / "g.json"
    path.write_text(json.dumps(content))
    for given in (path, str(path), content, expected.to_dict(), SEPARATE, expected):
        assert gains_files.coerce(given) == expected
    for given in (content, expected.to_dict(), SEPARATE, expected):
        assert gainset.coerce(given) == expected
    with pytest.raises(gainset.GainsError, match="gains_files"):  # the pure core reads no file
        gainset.coerce(path)


@pytest.mark.parametrize(
    "names, shown",
    [
        ({"hip_l": ["a", "b"]}, "'hip_l': ['a', 'b']"),
        ({"hip_l": 3}, "'hip_l': 3"),
        ({1: "LHip"}, "1: 'LHip'"),
        (["hip_l", "LHip"], "['hip_l', 'LHip']"),
    ],
)
def test_joint_names_that_are_not_strings_are_one_line(tmp_path, names, shown):
    """gains.yaml's exojax_tuning joint_names maps names to names: anything else is one GainsError
    line naming the file and the entry, not a TypeError from a list used as a key."""
    raw = yaml.safe_load(export.gains_yaml(_result(SHARED)))  # a written file, then spoiled
    raw["exojax_tuning"]["ros__parameters"]["joint_names"] = names
    path = tmp_path / "gains.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(gainset.GainsError) as err:
        gains_files.load(path)
    message = str(err.value)
    assert "\n" not in message and str(path) in message, message
    assert "exojax_tuning.ros__parameters.joint_names" in message, message
    assert shown in message, message


def test_a_predicted_gains_file_says_whom_it_was_predicted_for(tmp_path):
    """`cohort predict`'s file (it names its schedule) gives its subject and period; result.json
    and metrics.json (which also holds a "subject") give nothing; a bad value is one line."""
    gains = gainset.from_array(SHARED).to_dict()
    predicted = {
        "gains": gains,
        "subject": {"height": 1.68, "mass": 61},
        "period": 2.2,
        "schedule": "runs/cohort/schedule.json",
    }
    path = tmp_path / "pred.json"
    path.write_text(json.dumps(predicted))
    assert gains_files.load_made_for(path) == {"height": 1.68, "mass": 61.0, "period": 2.2}
    assert gains_files.load(path) == gainset.from_array(SHARED)
    metrics = {"gains": gains, "subject": {"height": 1.9, "mass": 100.0}}
    assert gains_files.made_for(metrics) == {}
    assert gains_files.made_for(_result(SHARED)) == {}
    yaml_path = tmp_path / "gains.yaml"
    yaml_path.write_text(export.gains_yaml(_result(SHARED)))
    assert gains_files.load_made_for(yaml_path) == {}
    for key, bad in (("period", True), ("period", float("inf")), ("period", -2.0)):
        path.write_text(json.dumps(dict(predicted, **{key: bad})))
        with pytest.raises(gainset.GainsError, match=f"{path}: period must be") as err:
            gains_files.load_made_for(path)
        assert "\n" not in str(err.value)
    path.write_text(json.dumps(dict(predicted, subject={"height": "tall", "mass": 61})))
    with pytest.raises(gainset.GainsError, match="subject.height must be a number"):
        gains_files.load_made_for(path)
