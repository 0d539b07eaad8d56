"""Tests of the gait reference (exojax.trajectory on the built-in normative cycle): the features
of normal gait at their published phases and sizes, smoothness and periodicity across the cycle's
end, the right leg half a cycle behind, and sampling."""

import mujoco
import numpy as np
import pytest
from scipy.signal import find_peaks

from exojax.body import addresses, gait_file, model, trajectory

GAIT = trajectory.default_gait_config()
CYCLE = gait_file.cycle_for(GAIT)
T_C = GAIT.period
PHASE = np.linspace(0.0, 1.0, 20_000, endpoint=False)
HIP, KNEE, ANKLE = np.degrees(trajectory.cycle_angles(PHASE, CYCLE)[:, :3]).T


def _ref(t):
    return trajectory.reference(np.atleast_1d(np.asarray(t, dtype=float)), CYCLE, T_C)


def _extremum(curve, start, stop, kind):
    """(phase, value) of the curve's max or min within [start, stop) of the cycle."""
    window = (PHASE >= start) & (PHASE < stop)
    i = np.flatnonzero(window)[(np.argmax if kind == "max" else np.argmin)(curve[window])]
    return PHASE[i], curve[i]


# Normal gait's features (phase as a fraction of the cycle, degrees), as textbooks describe them
# (Perry & Burnfield 2010; Winter 2009) and as Schwartz et al. (2008) tabulate them: the window to
# search, the phase expected within +-0.03 and the size expected within its bounds.
FEATURES = {
    "hip peak flexion, late swing": (HIP, 0.75, 1.0, "max", 0.89, (20.0, 30.0)),
    "hip peak extension, terminal stance": (HIP, 0.3, 0.7, "min", 0.52, (-22.0, -10.0)),
    "knee loading flexion": (KNEE, 0.0, 0.3, "max", 0.13, (12.0, 22.0)),
    "knee peak flexion, early swing": (KNEE, 0.5, 1.0, "max", 0.72, (55.0, 65.0)),
    "ankle loading plantarflexion": (ANKLE, 0.0, 0.15, "min", 0.05, (-8.0, -3.0)),
    "ankle stance dorsiflexion, terminal stance": (ANKLE, 0.15, 0.55, "max", 0.46, (8.0, 15.0)),
    "ankle push-off plantarflexion": (ANKLE, 0.5, 0.75, "min", 0.63, (-22.0, -14.0)),
}


@pytest.mark.parametrize("name", FEATURES)
def test_feature_of_normal_gait_at_its_phase_and_size(name):
    """Each feature of normal gait is where the published data put it, and as large."""
    curve, start, stop, kind, phase, (low, high) = FEATURES[name]
    at, value = _extremum(curve, start, stop, kind)
    assert abs(at - phase) <= 0.03, f"{name} at {at:.3f}"
    assert low <= value <= high, f"{name} is {value:.1f} deg"
    # A true extremum of the curve, not the window's edge.
    assert start + 0.01 < at < stop - 0.01


def test_ankle_is_near_neutral_in_swing():
    """After push-off the ankle returns to neutral or slight dorsiflexion for the swing."""
    swing = (PHASE > 0.8) & (PHASE < 1.0)
    assert -3.0 <= ANKLE[swing].min() and ANKLE[swing].max() <= 5.0


def test_each_joint_has_its_number_of_turning_points():
    """Turning points of more than 1 deg: hip one flexion and one extension peak; knee two
    flexion peaks (loading, swing); ankle two plantarflexion troughs (loading, push-off) and two
    dorsiflexion peaks (stance, swing)."""
    counts = {}
    n = len(PHASE)
    for name, curve in (("hip", HIP), ("knee", KNEE), ("ankle", ANKLE)):
        tiled = np.tile(curve, 3)  # the cycle's neighbours, so that a peak at its end counts once
        found = []
        for sign in (1.0, -1.0):
            peaks, _ = find_peaks(sign * tiled, prominence=1.0)
            found.append(int(np.count_nonzero((peaks >= n) & (peaks < 2 * n))))
        counts[name] = tuple(found)
    assert counts == {"hip": (1, 1), "knee": (2, 2), "ankle": (2, 2)}


def test_reference_passes_through_the_tabulated_rows():
    """The spline interpolates: at the table's phases it returns the table's angles."""
    angles = trajectory.cycle_angles(CYCLE.phase, CYCLE)[:, :3]
    np.testing.assert_allclose(angles, CYCLE.left, rtol=0, atol=1e-12)
    # The table is Schwartz et al.'s free-speed mean: knee 59.1 deg at 72 % (row 0.72).
    row = int(np.flatnonzero(np.isclose(CYCLE.phase, 0.72))[0])
    np.testing.assert_allclose(np.degrees(CYCLE.left[row, 1]), 59.1, atol=0.05)


@pytest.mark.parametrize("t_end", [T_C, 2 * T_C, 0.5 * T_C])
def test_value_and_slope_are_continuous_across_the_cycle_end(t_end):
    """At the end of a cycle of either leg (left at T_c, right at T_c / 2), value and slope are
    continuous: the spline is periodic, not a table joined end to start."""
    h = 1e-6  # s
    before, at, after = _ref([t_end - h, t_end, t_end + h])
    assert np.abs(after - before).max() < 1e-5
    # One-sided slopes agree to h * |q''| (|q''| < 100 rad/s^2 here); a kink of a table closed
    # without periodic conditions would differ by about 0.01-0.1 rad/s.
    left, right = (at - before) / h, (after - at) / h
    np.testing.assert_allclose(left, right, atol=1e-3)


def test_no_kink_anywhere():
    """The reference is continuously differentiable everywhere: second differences stay bounded."""
    h = 1e-4
    q = _ref(np.arange(-0.5, 2 * T_C + 0.5, h))
    second = np.diff(q, 2, axis=0) / h**2
    assert np.abs(second).max() < 100.0
    assert np.abs(np.diff(q, axis=0)).max() < 4.0 * h


def test_heel_strike_pose_at_t0():
    """At t = 0 the left heel strikes: hip flexed about 24 deg, knee nearly straight, ankle near
    neutral; the right leg is at the end of stance, hip extended."""
    left = np.degrees(_ref(0.0)[0, :3])
    right = np.degrees(_ref(0.0)[0, 3:])
    np.testing.assert_allclose(left, [23.57, 5.46, -2.21], atol=0.01)
    assert right[0] < -15.0


def test_right_leg_is_the_left_half_a_cycle_later():
    """right(t) = left(t - T_c / 2) for every joint."""
    t = np.linspace(0.0, 3 * T_C, 3001)
    np.testing.assert_allclose(_ref(t)[:, 3:], _ref(t - T_C / 2)[:, :3], rtol=0, atol=1e-12)
    assert np.abs(_ref(t)[:, 3:] - _ref(t)[:, :3]).max() > 0.1  # the legs do differ


def test_an_asymmetric_cycle_gives_each_leg_its_own_angles():
    """With right-leg columns the right leg follows them, not the left one shifted."""
    phase = np.linspace(0.0, 1.0, 8, endpoint=False)
    left = np.stack([np.sin(2 * np.pi * phase)] * 3, axis=1)
    right = 0.5 * np.stack([np.cos(2 * np.pi * phase)] * 3, axis=1)
    cycle = trajectory.GaitCycle(phase, left, right)
    q = trajectory.cycle_angles(phase, cycle)
    np.testing.assert_allclose(q[:, :3], left, atol=1e-12)
    np.testing.assert_allclose(q[:, 3:], right, atol=1e-12)


def test_cycle_may_start_at_any_phase():
    """A table whose first row is not at phase 0 wraps around: its rows are still interpolated."""
    phase = np.array([0.1, 0.3, 0.5, 0.7, 0.9])
    left = np.stack([phase, 2 * phase, -phase], axis=1)
    cycle = trajectory.GaitCycle(phase, left)
    np.testing.assert_allclose(trajectory.cycle_angles(phase, cycle)[:, :3], left, atol=1e-12)
    np.testing.assert_allclose(
        trajectory.cycle_angles(phase + 3.0, cycle), trajectory.cycle_angles(phase, cycle)
    )


def test_reference_is_periodic():
    """The reference repeats every cycle: q(t + T_c) = q(t)."""
    t = np.linspace(0.0, T_C, 1001)
    np.testing.assert_allclose(_ref(t + T_C), _ref(t), rtol=0, atol=1e-12)
    np.testing.assert_allclose(_ref(t + 3 * T_C), _ref(t), rtol=0, atol=1e-12)


def test_period_time_scales_the_cycle():
    """A period of 1 s plays the same cycle twice as fast: q_1s(t) = q_2s(2 t)."""
    t = np.linspace(0.0, 1.0, 501)
    np.testing.assert_allclose(
        trajectory.reference(t, CYCLE, 1.0), trajectory.reference(2 * t, CYCLE, 2.0), atol=1e-12
    )


def test_reference_table_samples_the_horizon():
    """reference_table samples t_k = k dt over the horizon: 4 cycles of 2 s at 2 ms = 4000 rows."""
    dt = 0.002
    assert trajectory.horizon_steps(GAIT, dt) == 4000
    table = trajectory.reference_table(GAIT, CYCLE, dt)
    assert table.shape == (4000, 6)
    np.testing.assert_array_equal(table, _ref(np.arange(4000) * dt))
    assert trajectory.reference_table(GAIT, CYCLE, dt, steps=10).shape == (10, 6)


def test_swing_toe_clears_the_floor_in_mid_swing_on_the_model():
    """With the stance leg setting the trunk height (the lowest foot sphere on the floor), the
    swing foot stays above the floor through mid-swing: 1.7 mm at its closest, at 80 % of its
    cycle (models/README.md, Reference gait)."""
    mj_model = model.load_model()
    mj_data = mujoco.MjData(mj_model)
    adr = addresses.addresses(mj_model)
    phase = np.linspace(0.0, 1.0, 500, endpoint=False)
    heights = []
    for q in trajectory.cycle_angles(phase, CYCLE):
        mj_data.qpos[:] = mj_model.qpos0
        mj_data.qpos[adr.qpos] = q
        mujoco.mj_kinematics(mj_model, mj_data)
        g = adr.contact_geoms  # heel_l toe_l heel_r toe_r
        heights.append(mj_data.geom_xpos[g, 2] - mj_model.geom_size[g, 0])
    heights = np.array(heights)
    above = heights - heights.min(axis=1, keepdims=True)  # the stance leg on the floor
    left = above[:, :2].min(axis=1)
    mid_swing = (phase > 0.7) & (phase < 0.88)
    closest = np.flatnonzero(mid_swing)[np.argmin(left[mid_swing])]
    assert 1.0e-3 < left[closest] < 3.0e-3
    assert abs(phase[closest] - 0.80) < 0.02
