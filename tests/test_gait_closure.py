"""The gait closed on the model: its planar kinematics against MuJoCo's, the corrected cycle's
bounds and contact, and how the normative cycle measures."""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np
import pytest

from exojax import config as cfg
from exojax.body import anthropometry, gait_closure, gait_file, model, trajectory
from exojax.engines.mujoco import rollout as rollout_mujoco

EXPERIMENTS = pathlib.Path(__file__).resolve().parents[1] / "experiments"

SUBJECTS = (
    anthropometry.Subject(anthropometry.HEIGHT_RANGE[0], anthropometry.MASS_RANGE[0]),
    anthropometry.default_subject(),
    anthropometry.Subject(anthropometry.HEIGHT_RANGE[1], anthropometry.MASS_RANGE[1]),
)
POSES = np.radians(
    [
        [0.0, 0.0, 0.0],
        [20.0, 5.0, -5.0],
        [-15.0, 40.0, 12.0],
        [30.0, 65.0, -30.0],
        [-28.0, 2.0, 28.0],
    ]
)
# What the corrected cycle is held to (mm, deg): least squares leaves the contact residuals a
# few tenths of a millimetre from exact.
CONTACT_MM = 1.0
FLAT_DEG = 0.2


def _normative() -> trajectory.GaitCycle:
    return gait_file.cycle_for(trajectory.default_gait_config())


def _default_leg() -> gait_closure.Leg:
    return gait_closure.leg_of(anthropometry.default_subject(), model.default_exo_frame())


@pytest.fixture(scope="module")
def closure() -> gait_closure.Closure:
    return gait_closure.closed(_normative(), _default_leg())


@pytest.mark.parametrize("subject", SUBJECTS, ids=lambda s: f"{s.height}m")
def test_planar_kinematics_equal_mujoco(subject):
    """The contact spheres' centres relative to the waist equal mj_kinematics' to 1e-9."""
    exo = model.default_exo_frame()
    mj_model = model.load_model(subject, exo)
    mj_data = mujoco.MjData(mj_model)
    leg = gait_closure.leg_of(subject, exo)
    waist = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "waist")
    for i, pose in enumerate(POSES):
        other = POSES[(i + 2) % len(POSES)]
        mj_data.qpos[:] = mj_model.qpos0
        mj_data.qpos[0:2] = 0.3 * i, -0.02 * i  # trunk_x, trunk_z: the result is relative
        for side, q in (("l", pose), ("r", other)):
            for joint, angle in zip(("hip", "knee", "ankle"), q, strict=True):
                adr = mj_model.jnt_qposadr[mj_model.joint(f"{joint}_{side}").id]
                mj_data.qpos[adr] = angle
        mujoco.mj_kinematics(mj_model, mj_data)
        for side, q in (("l", pose), ("r", other)):
            centres, pitch = gait_closure.spheres(leg, q)
            for k, name in enumerate(("heel", "toe")):
                pos = mj_data.geom(f"{name}_{side}").xpos - mj_data.xpos[waist]
                np.testing.assert_allclose(centres[k], pos[[0, 2]], rtol=0, atol=1e-9)
            rot = mj_data.xmat[mj_model.body(f"exo_foot_{side}").id].reshape(3, 3)
            np.testing.assert_allclose(np.arctan2(rot[2, 0], rot[0, 0]), pitch, atol=1e-9)


def test_normative_cycle_does_not_close():
    """Measured on the default subject, the normative cycle's leading heel hangs 20-30 mm above
    the floor at heel strike, the double support nearly vanishes and the toe barely clears."""
    report = gait_closure.measure(_normative(), _default_leg())
    assert 20.0 <= report.heel_strike_gap <= 30.0
    assert report.double_support < 0.05
    assert 0.45 < report.stance[0] < 0.55
    assert report.swing_clearance < 5.0


def test_corrected_cycle_meets_bounds_and_closes(closure):
    """The default subject's corrected cycle stays within 5 deg max and 3 deg RMS of the
    published mean per joint, and meets the floor as stated: heel strike, ~60 % stance, both
    feet down in double support, no slip or penetration, the clearance target in mid-swing."""
    assert np.all(closure.change_max <= gait_closure.MAX_CHANGE_DEG)
    assert np.all(closure.change_rms <= gait_closure.MAX_RMS_DEG)
    assert closure.unmet == ()
    report = closure.report
    assert report.heel_strike_gap <= CONTACT_MM
    assert 0.58 <= report.stance[0] <= 0.64 and report.stance[0] == report.stance[1]
    assert 0.18 <= report.double_support <= 0.26
    assert report.slip <= CONTACT_MM
    assert closure.solved.penetration <= CONTACT_MM
    assert report.swing_clearance >= 1e3 * gait_closure.DEFAULT_CLEARANCE - CONTACT_MM
    toe_off = report.events[3]
    assert abs(toe_off - closure.events.toe_off) <= gait_closure.PHASE_TOLERANCE


def test_stance_foot_flat_and_fixed(closure):
    """From foot flat to heel-off the corrected stance foot, with the waist the correction
    found, is level within 0.2 deg, both spheres on the floor within 1 mm, and it does not move
    in x by more than 1 mm; through heel and toe rockers the rolling contact stays put too."""
    leg, ev = _default_leg(), closure.events
    phase = np.arange(gait_closure.SAMPLES) / gait_closure.SAMPLES
    q = trajectory.cycle_angles(phase, closure.cycle)[:, :3]
    centres, pitch = gait_closure.spheres(leg, q)
    heights = centres[..., 1] + closure.trunk_z[:, None] - leg.radius  # (T, 2)
    flat = (phase >= ev.foot_flat) & (phase <= ev.heel_off)
    assert np.degrees(np.abs(pitch[flat])).max() <= FLAT_DEG
    assert 1e3 * np.abs(heights[flat]).max() <= CONTACT_MM
    stance = phase <= ev.toe_off
    anchor = gait_closure._anchor(leg, centres, pitch) + closure.trunk_x
    assert 1e3 * np.ptp(anchor[stance]) <= CONTACT_MM
    assert 1e3 * heights[stance].min(axis=1).max() <= CONTACT_MM  # some sphere down
    assert 1e3 * heights.min() >= -CONTACT_MM  # nothing in the floor


def test_correction_is_deterministic(closure):
    """Correcting the same cycle twice gives the same table, bit for bit."""
    again = gait_closure.close_cycle(_normative(), _default_leg())
    np.testing.assert_array_equal(again.cycle.left, closure.cycle.left)
    np.testing.assert_array_equal(again.change_max, closure.change_max)


def test_task_plays_the_closed_cycle_only_when_asked(closure):
    """`[gait] close = true` makes the task's reference the closed cycle; the default leaves
    the normative reference as it was."""
    base = cfg.override(cfg.default_config(), steps=50)
    plain = cfg.build_task(base)
    expected = trajectory.reference_table(base.gait, _normative(), plain.dt, 50)
    np.testing.assert_array_equal(plain.qref, expected)
    closed_config = dataclasses.replace(base, gait=dataclasses.replace(base.gait, close=True))
    closed_task = cfg.build_task(closed_config)
    np.testing.assert_array_equal(
        closed_task.qref, trajectory.reference_table(base.gait, closure.cycle, plain.dt, 50)
    )


def test_waist_slope_is_the_waists_path_differentiated(closure):
    """The waist's slope at the heel strike equals the spectral derivative of its sampled path:
    x less a stride a cycle, and z, are periodic and band-limited (`TRUNK_HARMONICS` of the
    `SAMPLES`' Nyquist 100), so the FFT differentiates them exactly but for rounding."""
    n = gait_closure.SAMPLES
    x, z = closure.trunk_x, closure.trunk_z
    stride = 2 * (x[n // 2] - x[0])  # a symmetric gait's waist repeats every half cycle
    k = 2j * np.pi * np.fft.fftfreq(n, 1.0 / n)

    def slope_at_zero(periodic):
        return float(np.real(np.fft.ifft(k * np.fft.fft(periodic)))[0])

    expected = [stride + slope_at_zero(x - stride * np.arange(n) / n), slope_at_zero(z)]
    np.testing.assert_allclose(closure.waist_slope, expected, rtol=0, atol=1e-9)
    assert 0.5 < closure.waist_slope[0] < 2.0  # m a cycle: forward, at a walking speed


def test_a_loaded_body_starts_walking_and_a_hanging_one_at_rest(closure):
    """On its feet (the harness and the closed gait) the body starts at the reference's own
    velocities, the waist at the closed cycle's; hanging on the bars it starts at rest, as
    before, the closed gait or not."""
    base = cfg.override(cfg.default_config(), steps=50)
    closed = dataclasses.replace(base, gait=dataclasses.replace(base.gait, close=True))
    for hanging in (base, closed):
        assert not cfg.build_task(hanging).qvel0.any()
    loaded = dataclasses.replace(closed, exo=dataclasses.replace(closed.exo, support="harness"))
    task = cfg.build_task(cfg.validate(loaded))
    m = task.mj_model
    np.testing.assert_array_equal(task.qvel0[task.adr.qvel], task.vref[0])
    x, z = (m.jnt_dofadr[m.joint(name).id] for name in ("trunk_x", "trunk_z"))
    np.testing.assert_allclose(
        task.qvel0[[x, z]], closure.waist_slope / base.gait.period, rtol=1e-12
    )
    assert task.qvel0[m.jnt_dofadr[m.joint("trunk_pitch").id]] == 0.0


def test_the_walking_start_walks(closure):
    """The reason for the walking start: on the loaded model, with one fixed gain set, a body
    started at the reference's velocities covers most of a stride in the first cycle; started at
    rest it does not walk forward (its feet's mean x, C engine, 1 kHz, one cycle)."""
    config = cfg.override(cfg.load(EXPERIMENTS / "loaded.toml"), steps=2000, backend="mujoco")
    task = cfg.build_task(cfg.validate(config))
    gains = np.array([[470.0, 130.0, 28.7], [343.0, 3850.0, 31.0], [98.2, 69.4, 1.67]])
    stride = 2 * (closure.trunk_x[gait_closure.SAMPLES // 2] - closure.trunk_x[0])

    def progress(t):
        feet_x = rollout_mujoco.traces(t, gains)["contact_geom_x"].mean(axis=1)
        return feet_x[-1] - feet_x[0]

    assert progress(task) > 0.5 * stride
    # Measured: 1.09 m of a 1.43 m stride walking; -0.28 m (backwards) from rest.
    assert progress(dataclasses.replace(task, qvel0=np.zeros_like(task.qvel0))) < 0.1 * stride


def test_close_refused_for_a_model_file(tmp_path):
    """A user's MJCF gives no leg to close the gait on: one line naming gait.close."""
    config = cfg.default_config()
    own = dataclasses.replace(
        config,
        model=dataclasses.replace(config.model, file=str(tmp_path / "own.xml")),
        gait=dataclasses.replace(config.gait, close=True),
    )
    with pytest.raises(cfg.ConfigError, match="gait.close"):
        cfg.validate(own)


def test_a_cycle_that_cannot_close_is_refused():
    """A target the bounds cannot reach (80 mm of mid-swing clearance) refuses the task in one
    line saying what is missed and by how much."""
    base = cfg.override(cfg.default_config(), steps=10)
    config = dataclasses.replace(
        base, gait=dataclasses.replace(base.gait, close=True, clearance=0.08)
    )
    with pytest.raises(gait_file.GaitError, match="clears the floor by .* mm in mid-swing"):
        cfg.build_task(config)
