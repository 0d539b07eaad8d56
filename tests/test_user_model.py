"""A user's own exoskeleton MJCF (`[model] file`, exojax.user_model): mapped, checked, tuned.

`tests/models/hanging_legs.xml` differs from the built-in model in names and build: a fixed-base
pair of legs hanging from a frame, actuators named otherwise (the left ones mapped, the right
ones their joints' only actuators, one unnamed, limited by forcerange). Each bad input is a
variant of it, written to tmp_path, and must fail in one line naming the file and the key.
"""

import dataclasses
import json
import pathlib
import shutil

import mujoco
import numpy as np
import pytest
import yaml

from exojax import cli, tuning
from exojax import config as cfg
from exojax.body import addresses, model, user_model
from exojax.core import gainset
from exojax.core.joints import JOINT_NAMES
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs import gains_files

MODELS = pathlib.Path(__file__).resolve().parent / "models"
LEGS_XML = MODELS / "hanging_legs.xml"
LEGS_TOML = MODELS / "hanging_legs.toml"
JOINTS = ("LHipFlex", "LKneeFlex", "LAnkleDF", "RHipFlex", "RKneeFlex", "RAnkleDF")
ACTUATORS = ("act_hip_left", "act_knee_left", "act_ankle_left", "motor_r1", "", "motor_r3")
LIMITS = (120.0, 90.0, 50.0, 120.0, 90.0, 50.0)


@pytest.fixture(scope="module")
def legs_config():
    return cfg.load(LEGS_TOML)


@pytest.fixture(scope="module")
def legs_task(legs_config):
    return cfg.build_task(legs_config)


def _source(file, **changes) -> model.ModelSource:
    base = cfg.load(LEGS_TOML).model
    return dataclasses.replace(base, file=str(file), **changes)


def _variant(tmp_path, old: str, new: str) -> pathlib.Path:
    """The legs' file with one edit, written to tmp_path."""
    text = LEGS_XML.read_text()
    assert text.count(old) == 1, old
    path = tmp_path / "variant.xml"
    path.write_text(text.replace(old, new))
    return path


def _refused(source: model.ModelSource, *fragments: str) -> str:
    with pytest.raises(model.ModelError) as info:
        user_model.load_source(source)
    message = str(info.value)
    assert "\n" not in message and message.startswith(source.file), message
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_roles_map_to_the_users_joints_and_actuators(legs_task):
    """Addresses hold the mapped joints, the mapped or only actuators and their limits, in role
    order."""
    m, adr = legs_task.mj_model, legs_task.adr
    assert [m.joint(j).name for j in adr.joint] == list(JOINTS)
    assert [m.actuator(a).name for a in adr.actuator] == list(ACTUATORS)
    np.testing.assert_array_equal(adr.qpos, [m.jnt_qposadr[m.joint(n).id] for n in JOINTS])
    np.testing.assert_array_equal(adr.torque_limit, LIMITS)  # the right side's from forcerange
    assert adr.trunk_z_qpos == -1
    assert [m.geom(g).name for g in adr.contact_geoms] == ["LSole", "RSole"]


def test_the_mapping_travels_with_the_compiled_model(legs_task):
    """A copy of the model, looked up with no mapping, finds the same joints (as Z-N does)."""
    import copy  # noqa: PLC0415

    adr = addresses.addresses(copy.copy(legs_task.mj_model))
    np.testing.assert_array_equal(adr.joint, legs_task.adr.joint)
    np.testing.assert_array_equal(adr.actuator, legs_task.adr.actuator)


def test_a_model_without_the_support_starts_as_its_file_places_it(legs_task):
    """With no trunk_z the initial state is qpos0 with the joints on the reference, feet clear."""
    m = legs_task.mj_model
    expected = m.qpos0.copy()
    expected[legs_task.adr.qpos] = legs_task.qref[0]
    np.testing.assert_array_equal(legs_task.qpos0, expected)
    d = mujoco.MjData(m)
    d.qpos[:] = legs_task.qpos0
    mujoco.mj_kinematics(m, d)
    assert addresses.floor_clearance(m, d, legs_task.adr)[0] > 0.1


def test_the_ankle_point_is_the_users_ankle_joint(legs_task):
    """The ankle point error is the distance the ankle joints' anchors move between two poses."""
    q = legs_task.qref[:2].copy()
    q[1, 0] += 0.1  # hip_l flexed by 0.1 rad: the left ankle moves on a circle about the hip
    error = rollout_mujoco.ankle_point_error(legs_task, q)
    np.testing.assert_allclose(error[0], 0.0, atol=1e-15)
    m, d = legs_task.mj_model, mujoco.MjData(legs_task.mj_model)
    d.qpos[:] = legs_task.qpos0
    d.qpos[legs_task.adr.qpos] = legs_task.qref[1]
    mujoco.mj_kinematics(m, d)
    hip, ankle = d.xanchor[m.joint("LHipFlex").id], d.xanchor[m.joint("LAnkleDF").id]
    chord = 2 * np.linalg.norm(ankle - hip) * np.sin(0.05)
    np.testing.assert_allclose(error[1], [chord, 0.0], rtol=1e-9, atol=1e-15)


def test_users_model_tunes_end_to_end(legs_config, tmp_path):
    """Z-N and the swarm run on the user's joints: Ku near each loop's damping over its lag."""
    result = tuning.run(legs_config, tmp_path / "run")
    for kind in ("hip", "knee", "ankle"):
        assert np.isfinite(result["itae"][kind]) and result["itae"][kind] > 0
    assert result["itae"]["total"] <= result["zn_itae"]["total"]
    # These damping-dominated loops have Ku near b / tau (tau = 12 ms): 208, 100 and 33 N m/rad,
    # unlike the built-in model's 200, 150 and 50.
    for kind, damping in (("hip", 2.5), ("knee", 1.2), ("ankle", 0.4)):
        assert result["zn"][kind]["ku"] == pytest.approx(damping / 0.012, rel=0.15)
    written = json.loads((tmp_path / "run" / "config.json").read_text())
    assert written["model"]["file"] == str(LEGS_XML)
    assert written["model"]["joints"] == dict(zip(JOINT_NAMES, JOINTS, strict=True))
    assert cfg.load(tmp_path / "run" / "config.json") == legs_config
    # gains.yaml names the robot's own joints for pid_controller, and reads back as tuned.
    text = (tmp_path / "run" / "gains.yaml").read_text()
    pid = yaml.safe_load(text)["pid_controller"]["ros__parameters"]
    assert pid["dof_names"] == list(JOINTS) and set(pid["gains"]) == set(JOINTS)
    back = gains_files.load(tmp_path / "run" / "gains.yaml")
    np.testing.assert_array_equal(back.values, gainset.from_table(result["gains"]).values)


def test_model_file_is_relative_to_the_config(tmp_path):
    """A relative model.file is read from the config's folder, not the working directory."""
    shutil.copy(LEGS_XML, tmp_path / "legs.xml")
    (tmp_path / "exo.toml").write_text(
        LEGS_TOML.read_text().replace('file = "hanging_legs.xml"', 'file = "legs.xml"')
    )
    config = cfg.load(tmp_path / "exo.toml")
    assert config.model.file == str(tmp_path / "legs.xml")
    assert cfg.build_model(config).nu == 6


def test_missing_file_is_refused(tmp_path):
    """A model.file that does not exist is one line."""
    _refused(_source(tmp_path / "nowhere.xml"), "model.file: no such file")


def test_a_directory_is_refused_as_one(tmp_path):
    """A model.file that names a directory says so, not that the file is missing."""
    _refused(_source(tmp_path), "model.file is a directory")


def test_file_that_does_not_parse_is_refused(tmp_path):
    """MJCF that does not parse is one line with MuJoCo's message."""
    path = _variant(tmp_path, "</worldbody>", "")
    _refused(_source(path), "model.file does not parse", "XML")


def test_file_that_does_not_compile_is_refused(tmp_path):
    """MJCF that parses but does not compile (a massless moving body) is one line."""
    path = _variant(
        tmp_path,
        '<joint name="LAnkleDF" class="anklej"/>\n            <inertial mass="1.1"',
        '<joint name="LAnkleDF" class="anklej"/>\n            <inertial mass="0"',
    )
    path.write_text(
        path.read_text().replace(
            'mass="0" pos="0.05 0 -0.04" diaginertia="0.001 0.006 0.006"',
            'mass="0" pos="0.05 0 -0.04" diaginertia="0 0 0"',
            1,
        )
    )
    _refused(_source(path), "model.file does not compile", "mass and inertia of moving bodies")


def test_missing_role_is_refused():
    """A mapping that leaves out a role names it."""
    joints = tuple(p for p in cfg.load(LEGS_TOML).model.joints if p[0] != "ankle_r")
    _refused(_source(LEGS_XML, joints=joints), "model.joints.ankle_r is missing")


def test_joint_that_does_not_exist_is_refused():
    """A mapped joint the file lacks is named with its key."""
    joints = dict(cfg.load(LEGS_TOML).model.joints, knee_r="RKnee")
    _refused(
        _source(LEGS_XML, joints=tuple(joints.items())),
        "model.joints.knee_r = 'RKnee': the model has no joint of that name",
    )


def test_joint_that_is_not_a_hinge_is_refused(tmp_path):
    """A mapped joint that slides is refused."""
    path = _variant(
        tmp_path,
        '<joint name="RHipFlex" class="hipj"/>',
        '<joint name="RHipFlex" class="hipj" type="slide"/>',
    )
    _refused(_source(path), "model.joints.hip_r = 'RHipFlex' is a slide joint, not a hinge")


@pytest.mark.parametrize(
    ("actuator", "fragment"),
    [
        ("nothing", "model.actuators.hip_l = 'nothing': the model has no actuator"),
        ("act_knee_left", "model.actuators.hip_l = 'act_knee_left' does not drive joint"),
    ],
)
def test_actuator_missing_or_on_another_joint_is_refused(actuator, fragment):
    """A mapped actuator must exist and drive its role's joint."""
    actuators = dict(cfg.load(LEGS_TOML).model.actuators, hip_l=actuator)
    _refused(_source(LEGS_XML, actuators=tuple(actuators.items())), fragment)


def test_joint_without_an_actuator_is_refused(tmp_path):
    """An unmapped role whose joint no actuator drives is refused."""
    path = _variant(
        tmp_path,
        '<general class="drive" joint="RKneeFlex" forcerange="-90 90"/>',
        "",
    )
    _refused(_source(path), "model.joints.knee_r = 'RKneeFlex': no actuator drives that joint")


def test_joint_with_two_actuators_needs_one_named(tmp_path):
    """Two actuators on an unmapped role's joint are ambiguous: the key to set is named."""
    path = _variant(
        tmp_path,
        '<general name="motor_r3" class="drive" joint="RAnkleDF" forcerange="-50 50"/>',
        '<general name="motor_r3" class="drive" joint="RAnkleDF" forcerange="-50 50"/>'
        '<general name="brake_r3" class="drive" joint="RAnkleDF" forcerange="-5 5"/>',
    )
    _refused(_source(path), "driven by 2 actuators (motor_r3, brake_r3)", "model.actuators.ankle_r")


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        (
            'joint="RAnkleDF" forcerange="-50 50"',
            'joint="RAnkleDF"',
            "actuator 'motor_r3' (model.actuators.ankle_r) has no torque limit",
        ),
        (
            'joint="LHipFlex" ctrlrange="-120 120"',
            'joint="LHipFlex" ctrlrange="-120 100"',
            "torque range (-120, 100) is not symmetric",
        ),
        (
            'joint="LKneeFlex" ctrlrange="-90 90"',
            'joint="LKneeFlex" ctrlrange="-90 90" gear="50"',
            "(model.actuators.knee_l) is not a torque motor: it has gear 50",
        ),
        (
            'joint="RHipFlex" forcerange="-120 120"',
            'joint="RHipFlex" forcerange="-120 120" biastype="affine" biasprm="0 -100 -10"',
            "not a torque motor: it has a bias",
        ),
    ],
)
def test_actuator_without_a_torque_limit_or_not_a_torque_motor_is_refused(
    tmp_path, old, new, fragment
):
    """The PID writes a saturated joint torque to ctrl: the actuator must take it as it is."""
    _refused(_source(_variant(tmp_path, old, new)), fragment)


def test_free_floating_trunk_that_falls_is_refused(tmp_path):
    """A free joint on the pelvis with nothing holding it: the passive drop test refuses it."""
    path = _variant(
        tmp_path,
        '<body name="pelvis" pos="0 0 1.15">',
        '<body name="pelvis" pos="0 0 1.15"><freejoint name="float"/>',
    )
    _refused(_source(path), "the trunk 'pelvis' floats on a free joint and falls", "0.5 s")


def test_free_trunk_standing_on_its_feet_is_refused(tmp_path):
    """Feet on the floor do not count as holding a free trunk: straight legs may stand through a
    short passive test, but no joint PID keeps the trunk up once the gait lifts a foot."""
    path = _variant(
        tmp_path,
        '<body name="pelvis" pos="0 0 1.15">',
        '<body name="pelvis" pos="0 0 0.91"><freejoint name="float"/>',
    )
    _refused(_source(path), "the trunk 'pelvis' floats on a free joint and falls")


def test_free_trunk_held_by_a_weld_is_accepted(tmp_path):
    """The same free joint with the pelvis welded to the world passes: it is held, not falling."""
    path = _variant(
        tmp_path,
        '<body name="pelvis" pos="0 0 1.15">\n',
        '<body name="pelvis" pos="0 0 1.15">\n<freejoint name="float"/>\n',
    )
    text = path.read_text().replace(
        "<contact>", '<equality><weld body1="pelvis"/></equality>\n<contact>'
    )
    path.write_text(text)
    mj_model = user_model.load_source(_source(path))
    assert mj_model.jnt_type[mj_model.joint("float").id] == mujoco.mjtJoint.mjJNT_FREE


def test_feet_that_start_inside_the_floor_are_refused(tmp_path, legs_config):
    """A model without the built-in support is not lifted: feet inside the floor at the gait's
    first pose end the task's preparation in one line."""
    path = _variant(
        tmp_path, '<body name="pelvis" pos="0 0 1.15">', '<body name="pelvis" pos="0 0 0.7">'
    )
    config = dataclasses.replace(legs_config, model=_source(path))
    with pytest.raises(model.ModelError) as info:
        cfg.build_task(config)
    message = str(info.value)
    assert message.startswith(str(path)) and "mm inside the floor" in message, message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("raw", "fragment"),
    [
        (
            {"model": {"file": "x.xml", "joints": {"hip_left": "a"}}},
            "unknown key model.joints.hip_left",
        ),
        ({"model": {"file": "x.xml", "joints": {"hip_l": 3}}}, "model.joints.hip_l must be a name"),
        ({"model": {"file": "x.xml", "motors": {}}}, "unknown key model.motors"),
        ({"model": {"joints": {"hip_l": "a"}}}, "map a model.file's names: set model.file"),
        ({"model": {"file": "x.xml"}, "exo": {"waist_mass": 9.0}}, "[exo] sets the built-in"),
        ({"model": {"file": "x.xml"}, "subject": {"height": 1.6}}, "[subject] scales the built-in"),
    ],
)
def test_bad_model_section_is_one_line(raw, fragment):
    """Unknown roles or keys, names that are not strings, a mapping without a file, and [exo] or
    [subject] beside a user's file (which they would not change) are refused."""
    with pytest.raises(cfg.ConfigError) as info:
        cfg.from_dict(raw)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_cli_reports_a_bad_model_in_one_line_and_writes_nothing(tmp_path, capsys):
    """`exojax tune` on a config whose model does not parse exits 2 with one line, no run dir."""
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody></mujoco>")
    (tmp_path / "exo.toml").write_text('[model]\nfile = "broken.xml"\n[run]\nbackend = "mujoco"\n')
    out = tmp_path / "run"
    code = cli.main(["tune", "--config", str(tmp_path / "exo.toml"), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert len(err.splitlines()) == 1 and str(tmp_path / "broken.xml") in err, err
