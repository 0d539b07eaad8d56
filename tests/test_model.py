"""Tests of the model (models/exo_human.xml, exojax.model): Winter's segments, scaling to another
subject, the spec rebuilding the file, joints and actuators, contacts, sign conventions, errors
and the initial state.

Known answers come from Winter's Table 4.1 and Fig. 4.1 (the rounded figures), typed here
again rather than read from exojax.anthropometry.
"""

import re

import mujoco
import numpy as np
import pytest

from exojax import config as cfg
from exojax.body import addresses, gait_closure, gait_file, model, task, trajectory
from exojax.body.anthropometry import Subject
from exojax.core.joints import JOINT_NAMES
from exojax.engines.mujoco import rollout as rollout_mujoco

HEIGHT, MASS = 1.755, 74.2  # the paper's subject
# Winter: mass fraction, length / height, centre of mass and radius of gyration / length.
WINTER = {
    "thigh": (0.100, 0.245, 0.433, 0.323),
    "shank": (0.0465, 0.246, 0.433, 0.302),
    "foot": (0.0145, 0.152, 0.50, 0.475),
}
HAT_FRACTION, ANKLE_HEIGHT_FRACTION = 0.678, 0.039
RADIUS = 0.02  # heel and toe contact spheres
# XML numbers are written to about six significant digits.
XML_RTOL = 1e-5


def _id(mj_model, kind, name):
    i = mujoco.mj_name2id(mj_model, kind, name)
    assert i >= 0, name
    return i


def _body(mj_model, name):
    return _id(mj_model, mujoco.mjtObj.mjOBJ_BODY, name)


def _geom(mj_model, name):
    return _id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, name)


def _lengths(mj_model, side="l"):
    """Thigh, shank and foot length and ankle height (m), read from the compiled model."""
    thigh = -mj_model.body_pos[_body(mj_model, f"exo_tibia_{side}"), 2]
    shank = -mj_model.body_pos[_body(mj_model, f"exo_foot_{side}"), 2]
    heel = mj_model.geom_pos[_geom(mj_model, f"heel_{side}")]
    toe = mj_model.geom_pos[_geom(mj_model, f"toe_{side}")]
    radius = mj_model.geom_size[_geom(mj_model, f"heel_{side}"), 0]
    foot = (toe[0] + radius) - (heel[0] - radius)
    ankle = -(heel[2] - radius)
    return {"thigh": thigh, "shank": shank, "foot": foot, "ankle": ankle}


@pytest.mark.parametrize("side", ["l", "r"])
def test_default_segments_are_winters(mj_model, side):
    """Segment masses, lengths, centres of mass and inertias are Winter's for 74.2 kg, 1.755 m."""
    lengths = _lengths(mj_model, side)
    for name, (mass_f, length_f, com_f, gyration_f) in WINTER.items():
        b = _body(mj_model, f"{name}_{side}")
        mass, length = mass_f * MASS, length_f * HEIGHT
        np.testing.assert_allclose(mj_model.body_mass[b], mass, rtol=XML_RTOL)
        np.testing.assert_allclose(lengths[name], length, rtol=XML_RTOL)
        # Sagittal (about y) inertia about the centre of mass: m (k L)^2.
        np.testing.assert_allclose(
            mj_model.body_inertia[b, 1], mass * (gyration_f * length) ** 2, rtol=XML_RTOL
        )
        np.testing.assert_array_equal(mj_model.body_iquat[b], [1, 0, 0, 0])
        if name != "foot":  # along the segment, from the proximal joint
            np.testing.assert_allclose(-mj_model.body_ipos[b, 2], com_f * length, rtol=XML_RTOL)
        else:  # from the heel, forward
            heel = mj_model.geom_pos[_geom(mj_model, f"heel_{side}"), 0] - RADIUS
            np.testing.assert_allclose(
                mj_model.body_ipos[b, 0] - heel, com_f * length, rtol=XML_RTOL
            )
    np.testing.assert_allclose(lengths["ankle"], ANKLE_HEIGHT_FRACTION * HEIGHT, rtol=XML_RTOL)
    np.testing.assert_allclose(
        mj_model.body_mass[_body(mj_model, "hat")], HAT_FRACTION * MASS, rtol=XML_RTOL
    )
    # Winter's rounded figures.
    for name, mass, length in (
        ("thigh", 7.42, 0.430),
        ("shank", 3.45, 0.432),
        ("foot", 1.08, 0.267),
    ):
        assert abs(mj_model.body_mass[_body(mj_model, f"{name}_{side}")] - mass) < 0.005
        assert abs(lengths[name] - length) < 0.0005


def test_another_subject_scales(mj_model):
    """For 1.60 m, 55 kg: masses scale with mass, lengths with height, inertias with m L^2."""
    subject = Subject(1.60, 55.0)
    small = model.load_model(subject)
    ref = model.build_spec().compile()  # the default subject, unrounded
    mass_ratio, length_ratio = 55.0 / MASS, 1.60 / HEIGHT
    for name in ("thigh", "shank", "foot"):
        for side in ("l", "r"):
            b = _body(small, f"{name}_{side}")
            np.testing.assert_allclose(
                small.body_mass[b], ref.body_mass[b] * mass_ratio, rtol=1e-12
            )
            np.testing.assert_allclose(
                small.body_inertia[b],
                ref.body_inertia[b] * mass_ratio * length_ratio**2,
                rtol=1e-12,
            )
            np.testing.assert_allclose(
                small.body_ipos[b], ref.body_ipos[b] * length_ratio, rtol=1e-12, atol=1e-15
            )
        np.testing.assert_allclose(
            small.body_mass[_body(small, f"{name}_l")], WINTER[name][0] * 55.0, rtol=1e-12
        )
    np.testing.assert_allclose(
        small.body_mass[_body(small, "hat")], HAT_FRACTION * 55.0, rtol=1e-12
    )
    small_lengths, ref_lengths = _lengths(small), _lengths(ref)
    for name in ("thigh", "shank", "foot"):
        np.testing.assert_allclose(small_lengths[name], WINTER[name][1] * 1.60, rtol=1e-12)
    for name in small_lengths:
        np.testing.assert_allclose(
            small_lengths[name], ref_lengths[name] * length_ratio, rtol=1e-12
        )
    # The exoskeleton's links keep their masses and take the subject's lengths.
    for name in ("waist", "exo_femur_l", "exo_tibia_l", "exo_foot_l"):
        b = _body(small, name)
        np.testing.assert_allclose(small.body_mass[b], ref.body_mass[b], rtol=1e-12)
    np.testing.assert_allclose(
        small.body_pos[_body(small, "waist"), 2],
        (0.245 + 0.246 + ANKLE_HEIGHT_FRACTION) * 1.60,
        rtol=1e-12,
    )
    # The arms' spring carries the whole weight at straight-leg height.
    z = _id(small, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")
    weight = small.body_subtreemass[_body(small, "waist")] * 9.81
    np.testing.assert_allclose(
        small.qpos_spring[small.jnt_qposadr[z]], weight / small.jnt_stiffness[z], rtol=1e-12
    )


def test_build_spec_reproduces_the_xml(mj_model):
    """build_spec() for the default subject compiles to the model written in models/."""
    built = model.build_spec().compile()
    for count in ("nq", "nv", "nu", "nbody", "njnt", "ngeom", "nsite", "npair"):
        assert getattr(built, count) == getattr(mj_model, count), count
    for field in (
        "body_mass",
        "body_pos",
        "body_ipos",
        "body_inertia",
        "body_iquat",
        "geom_size",
        "geom_pos",
        "geom_quat",
        "jnt_stiffness",
        "qpos_spring",
        "qpos0",
        "jnt_range",
        "dof_damping",
        "actuator_ctrlrange",
        "site_pos",
    ):
        np.testing.assert_allclose(
            getattr(built, field), getattr(mj_model, field), rtol=XML_RTOL, atol=1e-6, err_msg=field
        )


def test_six_joints_with_torque_actuators(mj_model):
    """The six sagittal hinges exist, each driven by a same-named, limited, lagged torque motor."""
    adr = addresses.addresses(mj_model)
    expected_limit = {"hip": 100.0, "knee": 100.0, "ankle": 60.0}
    for i, name in enumerate(JOINT_NAMES):
        j = _id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
        a = _id(mj_model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
        assert mj_model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(np.abs(mj_model.jnt_axis[j]), [0, 1, 0])  # sagittal plane
        assert mj_model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert mj_model.actuator_trnid[a, 0] == j
        assert mj_model.actuator_gear[a, 0] == 1.0
        assert mj_model.actuator_ctrllimited[a]
        limit = expected_limit[name.split("_")[0]]
        np.testing.assert_array_equal(mj_model.actuator_ctrlrange[a], [-limit, limit])
        assert adr.torque_limit[i] == limit
        # The 10 ms first-order lag that gives Ziegler-Nichols an ultimate gain.
        assert mj_model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_FILTEREXACT
        np.testing.assert_allclose(mj_model.actuator_dynprm[a, 0], 0.01)
        assert adr.qpos[i] == mj_model.jnt_qposadr[j] and adr.actuator[i] == a
    assert mj_model.nu == 6


def test_only_foot_spheres_touch_the_floor(mj_model, cycle_task):
    """No geom collides implicitly; the only contacts are four floor-sphere pairs."""
    np.testing.assert_array_equal(mj_model.geom_contype, 0)
    np.testing.assert_array_equal(mj_model.geom_conaffinity, 0)
    assert mj_model.npair == 4
    floor = _geom(mj_model, "floor")
    spheres = {_geom(mj_model, f"{part}_{s}") for s in "lr" for part in ("heel", "toe")}
    pairs = {
        (int(g1), int(g2)) for g1, g2 in zip(mj_model.pair_geom1, mj_model.pair_geom2, strict=True)
    }
    assert pairs == {(floor, g) for g in spheres}
    for g in spheres:
        assert mj_model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
        assert mj_model.geom_size[g, 0] == RADIUS
    # Sink the model into the floor (every leg geom overlaps it and each other): still only
    # the sphere pairs report contacts.
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = cycle_task.qpos0
    mj_data.qpos[addresses.addresses(mj_model).trunk_z_qpos] -= 0.3
    mujoco.mj_forward(mj_model, mj_data)
    found = {(int(c.geom1), int(c.geom2)) for c in mj_data.contact[: mj_data.ncon]}
    assert found == {(floor, g) for g in spheres}


def _site_and_geoms(mj_model, qpos):
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = qpos
    mujoco.mj_kinematics(mj_model, mj_data)
    return {
        "ankle": mj_data.site_xpos[_id(mj_model, mujoco.mjtObj.mjOBJ_SITE, "ankle_l")].copy(),
        "heel": mj_data.geom_xpos[_geom(mj_model, "heel_l")].copy(),
        "toe": mj_data.geom_xpos[_geom(mj_model, "toe_l")].copy(),
    }


@pytest.mark.parametrize(
    ("joint", "point", "axis", "direction"),
    [
        ("hip_l", "ankle", 0, +1),  # hip flexion swings the foot forward
        ("knee_l", "heel", 0, -1),  # knee flexion takes the heel back
        ("ankle_l", "toe", 2, +1),  # dorsiflexion lifts the toe
    ],
)
def test_sign_conventions(mj_model, joint, point, axis, direction):
    """Positive hip, knee and ankle angles are flexion, flexion and dorsiflexion."""
    j = _id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    qpos = mj_model.qpos0.copy()
    before = _site_and_geoms(mj_model, qpos)[point]
    qpos[mj_model.jnt_qposadr[j]] = 0.3
    after = _site_and_geoms(mj_model, qpos)[point]
    assert direction * (after[axis] - before[axis]) > 0.03  # centimetres, not rounding


def _without(spec_edit):
    spec = model.build_spec()
    spec_edit(spec)
    return spec.compile()


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param(
            lambda s: (s.delete(s.actuator("knee_r")), s.delete(s.joint("knee_r"))), id="no_knee_r"
        ),
        pytest.param(lambda s: s.delete(s.actuator("ankle_l")), id="no_ankle_l_actuator"),
        pytest.param(
            lambda s: setattr(s.joint("hip_r"), "type", mujoco.mjtJoint.mjJNT_SLIDE),
            id="hip_r_not_hinge",
        ),
    ],
)
def test_model_lacking_a_joint_raises_model_error(edit, mj_model):
    """A model without the six hinge joints and their actuators raises exojax.model.ModelError."""
    broken = _without(edit)
    with pytest.raises(model.ModelError):
        addresses.addresses(broken)
    with pytest.raises(model.ModelError):
        task.make_task(broken, steps=2)
    assert issubclass(model.ModelError, ValueError)


@pytest.mark.parametrize("phase", np.linspace(0.0, 0.95, 20))
def test_initial_state_keeps_every_foot_sphere_clear_of_the_floor(mj_model, phase):
    """initial_state puts every foot sphere at least 1 mm above the floor, and no lower."""
    q = trajectory.cycle_angles(
        np.array([phase]), gait_file.cycle_for(trajectory.default_gait_config())
    )[0]
    qpos, qvel = addresses.initial_state(mj_model, q)
    adr = addresses.addresses(mj_model)
    np.testing.assert_array_equal(qpos[adr.qpos], q)
    np.testing.assert_array_equal(qvel, 0.0)
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:], mj_data.qvel[:] = qpos, qvel
    mujoco.mj_forward(mj_model, mj_data)
    lowest = min(mj_data.geom_xpos[g, 2] - mj_model.geom_size[g, 0] for g in adr.contact_geoms)
    assert len(adr.contact_geoms) == 4
    assert lowest >= 1e-3 - 1e-12
    assert mj_data.ncon == 0
    # The trunk is raised from its rest height only as far as the clearance needs.
    z = adr.trunk_z_qpos
    weight = mj_model.body_subtreemass[_body(mj_model, "waist")] * 9.81
    j = _id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")
    rest = mj_model.qpos_spring[z] - weight / mj_model.jnt_stiffness[j]
    if qpos[z] > rest + 1e-12:
        np.testing.assert_allclose(lowest, 1e-3, atol=1e-12)


def test_an_actuator_named_otherwise_is_found_as_its_joints_only_one(mj_model):
    """An actuator not named like its joint is still found when it is the joint's only one."""
    renamed = _without(lambda s: setattr(s.actuator("ankle_l"), "name", "ankle_left"))
    adr = addresses.addresses(renamed)
    assert renamed.actuator(adr.actuator[2]).name == "ankle_left"
    np.testing.assert_array_equal(adr.torque_limit, addresses.addresses(mj_model).torque_limit)


def test_addresses_find_the_foot_spheres_from_the_contact_pairs(mj_model):
    """The floor pairs are the four <pair>s (floor, sphere); no geom is looked up by name."""
    adr = addresses.addresses(mj_model)
    floor = _geom(mj_model, "floor")
    spheres = [_geom(mj_model, f"{part}_{s}") for s in "lr" for part in ("heel", "toe")]
    np.testing.assert_array_equal(adr.contact_geoms, sorted(spheres))
    assert {tuple(p) for p in adr.floor_pairs} == {(floor, g) for g in spheres}


def test_ankle_point_is_the_ankle_site(cycle_task):
    """The ankle point error (from the ankle joints' anchors) equals the ankle sites' distance."""
    m, adr = cycle_task.mj_model, cycle_task.adr
    rng = np.random.default_rng(0)
    q = cycle_task.qref[:5] + rng.normal(0.0, 0.1, (5, 6))
    error = rollout_mujoco.ankle_point_error(cycle_task, q)
    sites = [_id(m, mujoco.mjtObj.mjOBJ_SITE, f"ankle_{s}") for s in "lr"]
    d = mujoco.MjData(m)
    expected = np.zeros((5, 2))
    for k in range(5):
        where = []
        for pose in (q[k], cycle_task.qref[k]):
            d.qpos[:] = cycle_task.qpos0
            d.qpos[adr.qpos] = pose
            mujoco.mj_kinematics(m, d)
            where.append(d.site_xpos[sites].copy())
        expected[k] = np.linalg.norm(where[0] - where[1], axis=1)
    np.testing.assert_allclose(error, expected, rtol=1e-12, atol=1e-15)
    assert error.min() > 1e-3  # the perturbation moved every ankle: the comparison has teeth


def test_exo_section_sets_the_frame_masses():
    """[exo] masses reach the built-in model: femur 2.0 + 1.0 kg, its COM and the support spring."""
    config = cfg.from_dict({"exo": {"femur_bar_mass": 2.0, "knee_motor_mass": 1.0}})
    built = cfg.build_model(config)
    default = cfg.build_model(cfg.default_config())
    thigh = -built.body_pos[_body(built, "exo_tibia_l"), 2]
    for side in "lr":
        b = _body(built, f"exo_femur_{side}")
        assert built.body_mass[b] == pytest.approx(3.0)
        # Bar and tip mass: COM (2.0 L/2 + 1.0 L) / 3.0 below the hip.
        assert -built.body_ipos[b, 2] == pytest.approx((2.0 * thigh / 2 + 1.0 * thigh) / 3.0)
    waist = _body(built, "waist")
    np.testing.assert_allclose(
        built.body_subtreemass[waist], default.body_subtreemass[waist] + 2 * (3.0 - 2.5), rtol=1e-6
    )
    z = _id(built, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")
    np.testing.assert_allclose(
        built.qpos_spring[built.jnt_qposadr[z]],
        built.body_subtreemass[waist] * 9.81 / 1e4,
        rtol=1e-12,
    )
    heavier = cfg.build_model(cfg.from_dict({"exo": {"waist_mass": 9.0}}))
    np.testing.assert_allclose(
        heavier.body_subtreemass[waist], default.body_subtreemass[waist] + 2.0, rtol=1e-6
    )


def test_default_exo_section_is_the_file(mj_model):
    """The default [exo] is ExoFrame's defaults, and build_spec with it compiles to the file."""
    assert cfg.default_config().exo == model.ExoFrame()
    built = model.build_spec(exo=cfg.default_config().exo).compile()
    for field in ("body_mass", "body_ipos", "body_inertia", "qpos_spring", "geom_size"):
        np.testing.assert_allclose(
            getattr(built, field), getattr(mj_model, field), rtol=XML_RTOL, atol=1e-6
        )


@pytest.mark.parametrize(
    ("exo", "message"),
    [
        ({"femur_bar_mass": -1.0}, "exo.femur_bar_mass must not be negative"),
        (
            {"tibia_bar_mass": 0.0, "ankle_motor_mass": 0.0},
            "exo.tibia_bar_mass + exo.ankle_motor_mass must be positive",
        ),
        ({"heel_fraction": 1.0}, "exo.heel_fraction must be within (0, 1)"),
        ({"support_stiffness": 0.0}, "exo.support_stiffness must be positive"),
        ({"support": "crane"}, "exo.support must be one of bars, harness, not 'crane'"),
        ({"support_fraction": 1.2}, "exo.support_fraction must be within [0, 1]"),
        ({"support_fraction": -0.1}, "exo.support_fraction must be within [0, 1]"),
        ({"support_damping": -1.0}, "exo.support_damping must not be negative"),
        (
            {"support": "harness", "harness_stiffness": -1.0},
            "exo.harness_stiffness must not be negative",
        ),
        (
            {"harness_stiffness": 1e4},
            'exo.harness_stiffness is the harness\'s spring: set exo.support = "harness"',
        ),
        ({"waist": 7.0}, "unknown key exo.waist"),
    ],
)
def test_bad_exo_section_is_one_line(exo, message):
    """A mass below zero, a massless link or an unknown [exo] key is a one-line ConfigError."""
    with pytest.raises(cfg.ConfigError, match=re.escape(message)):
        cfg.from_dict({"exo": exo})


def _trunk_z_force(mj_model, trunk_z: float) -> float:
    """The passive force (spring, damper, gravity compensation) on trunk_z at rest, N."""
    data = mujoco.MjData(mj_model)
    data.qpos[:] = mj_model.qpos0
    data.qpos[addresses.addresses(mj_model).trunk_z_qpos] = trunk_z
    mujoco.mj_forward(mj_model, data)
    dof = mj_model.jnt_dofadr[mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")]
    return float(data.qfrc_passive[dof])


@pytest.mark.parametrize("fraction", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("height, mass", [(HEIGHT, MASS), (1.50, 45.0), (1.95, 110.0)])
def test_harness_carries_its_fraction_of_the_weight_at_every_height(fraction, height, mass):
    """The harness lifts the trunk by exactly `support_fraction` of the whole model's weight,
    whatever the trunk's height (no spring), for small, default and large subjects."""
    exo = model.ExoFrame(support="harness", support_fraction=fraction)
    mj_model = model.load_model(Subject(height=height, mass=mass), exo)
    weight = mj_model.body_mass.sum() * -mj_model.opt.gravity[2]
    for trunk_z in (-0.10, -0.03, 0.0, 0.05):
        assert _trunk_z_force(mj_model, trunk_z) == pytest.approx(fraction * weight, rel=1e-12)
    j = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")
    assert mj_model.jnt_stiffness[j] == 0.0
    assert mj_model.dof_damping[mj_model.jnt_dofadr[j]] == exo.support_damping


def test_harness_spring_needs_the_closed_gait():
    """The spring rests at the closed gait's mean waist height: without gait.close there is none,
    and the config says so in one line."""
    with pytest.raises(cfg.ConfigError, match=re.escape("exo.harness_stiffness needs gait.close")):
        cfg.from_dict({"exo": {"support": "harness", "harness_stiffness": 1e4}})


def test_harness_spring_rests_at_the_closed_gaits_mean_waist_height():
    """`harness_stiffness` adds k N/m about the closed gait's mean waist height beside the constant
    force: at that height the trunk feels the harness's fraction alone, k per metre more below
    it; the hip axis there is the closure's mean waist height. Without it the model is as
    before (no tendon, so earlier runs' models are unchanged)."""
    stiffness, fraction = 1e4, 0.3
    config = cfg.from_dict(
        {
            "exo": {"support": "harness", "support_fraction": fraction, "harness_stiffness": 1e4},
            "gait": {"close": True},
        }
    )
    loaded = cfg.build_task(config)
    mj_model = loaded.mj_model
    spring = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_TENDON, model.SUPPORT_SPRING)
    rest = mj_model.tendon_lengthspring[spring, 0]
    assert mj_model.tendon_lengthspring[spring, 1] == rest
    weight = mj_model.body_mass.sum() * -mj_model.opt.gravity[2]
    assert _trunk_z_force(mj_model, rest) == pytest.approx(fraction * weight, rel=1e-12)
    below = _trunk_z_force(mj_model, rest - 0.01) - _trunk_z_force(mj_model, rest)
    assert below == pytest.approx(stiffness * 0.01, rel=1e-9)
    closure = gait_closure.closed(
        gait_file.cycle_for(config.gait), gait_closure.leg_of(config.subject, config.exo)
    )
    data = mujoco.MjData(mj_model)
    data.qpos[:] = mj_model.qpos0
    data.qpos[loaded.adr.trunk_z_qpos] = rest
    mujoco.mj_kinematics(mj_model, data)
    hip = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "hip_l")
    assert data.xanchor[hip, 2] == pytest.approx(closure.trunk_z.mean(), abs=1e-12)
    # The task's model is a copy: the rest height is its gait's.
    assert model.load_model(None, config.exo).tendon_lengthspring[0, 0] == 0.0
    assert model.load_model(None, model.ExoFrame(support="harness")).ntendon == 0


def test_the_bars_support_is_the_former_spring(mj_model):
    """`support = "bars"` (the default) is the file's stiff spring: 10 N per mm, its static
    equilibrium at straight-leg height with no foot on the floor."""
    built = model.load_model(Subject(height=HEIGHT, mass=MASS), model.ExoFrame(support="bars"))
    weight = built.body_mass.sum() * -built.opt.gravity[2]
    for m in (mj_model, built):
        assert _trunk_z_force(m, 0.0) == pytest.approx(weight, rel=1e-4)
        assert _trunk_z_force(m, -0.001) - _trunk_z_force(m, 0.0) == pytest.approx(10.0, rel=1e-6)


def test_harness_starts_the_feet_just_above_the_floor():
    """With no spring to rest on, the trunk starts lowered onto the legs: the lowest foot sphere
    1 mm above the floor, not dropped from straight-leg height."""
    mj_model = model.load_model(None, model.ExoFrame(support="harness"))
    adr = addresses.addresses(mj_model)
    cycle = gait_file.cycle_for(trajectory.GaitConfig())
    for phase in (0.0, 0.3, 0.55):
        qpos, _ = addresses.initial_state(mj_model, trajectory.cycle_angles([phase], cycle)[0])
        data = mujoco.MjData(mj_model)
        data.qpos[:] = qpos
        mujoco.mj_kinematics(mj_model, data)
        lowest = addresses.floor_clearance(mj_model, data, adr)[0]
        assert lowest == pytest.approx(1e-3, abs=1e-9)
        assert qpos[adr.trunk_z_qpos] < 0
