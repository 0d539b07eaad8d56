"""Tests of exojax.zn and exojax.linear_loop: the Z-N table, the oscillation analysis, the
search, the rigs and their derived settings, the linearised loop, and the supported subjects; on
a CPU."""

import dataclasses
import functools
import math
import pathlib
import time
import types

import mujoco
import numpy as np
import pytest

from exojax import config as cfg
from exojax import tuning, zn
from exojax.body import addresses, anthropometry, model, task
from exojax.control import linear_loop
from exojax.core.joints import JOINT_KINDS
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

PENDULUM = pathlib.Path(__file__).parent / "models" / "pendulum.xml"
DT = 0.002
T = np.arange(0.0, 8.0, DT)


def sinusoid(ratio_per_period, period=0.7, offset=0.3, trend=0.0):
    """A sinusoid whose amplitude changes by ratio_per_period per period, on an offset and trend."""
    growth = math.log(ratio_per_period) / period
    return offset + trend * T + 0.05 * np.exp(growth * T) * np.sin(2 * np.pi * T / period + 0.3)


def test_zn_table_gives_the_textbook_numbers():
    """Z-N's table gives the textbook numbers: Ku = 10, Tu = 2 -> Kp 6, Ki 6, Kd 1.5."""
    assert zn.zn_gains(10.0, 2.0) == pytest.approx((6.0, 6.0, 1.5))


def test_zn_array_orders_kinds_by_gains():
    """zn_array puts hip, knee, ankle down the rows and Kp, Ki, Kd across."""
    result = {
        kind: {"ku": 0.0, "tu": 0.0, "kp": 10 * i + 1, "ki": 10 * i + 2, "kd": 10 * i + 3}
        for i, kind in enumerate(("hip", "knee", "ankle"))
    }
    np.testing.assert_array_equal(zn.zn_array(result), [[1, 2, 3], [11, 12, 13], [21, 22, 23]])


def test_analysis_tells_decaying_from_sustained():
    """A decaying sinusoid decays; growing, constant, clipped and diverged ones are sustained."""
    constant = sinusoid(1.0)
    traces = np.stack(
        [
            sinusoid(0.9),
            sinusoid(0.98),
            sinusoid(1.05),
            constant,
            np.clip(constant, 0.28, 0.32),  # a saturated limit cycle: flat tops, constant amplitude
            sinusoid(1.0, trend=0.01),  # a slow drift under a constant oscillation
            np.where(T < 4.0, constant, np.nan),  # a simulation that failed
        ]
    )
    osc = zn.analyse(traces, DT)
    np.testing.assert_array_equal(osc.sustained, [False, False, True, True, True, True, True])
    np.testing.assert_allclose(osc.ratio[:4], [0.9, 0.98, 1.05, 1.0], rtol=2e-3)


def test_analysis_without_oscillation_decays():
    """A response with no oscillation at all (a step response, bare or with ripple) decays."""
    step = 0.2 + 0.05 * (1 - np.exp(-T / 0.3))
    ripple = 1e-9 * np.random.default_rng(0).standard_normal(T.shape)
    osc = zn.analyse(np.stack([step, step + ripple, np.full_like(T, 0.2)]), DT)
    np.testing.assert_array_equal(osc.sustained, [False, False, False])
    np.testing.assert_array_equal(osc.ratio, [0.0, 0.0, 0.0])


@pytest.mark.parametrize("period", [0.2, 0.47, 0.85])
def test_analysis_measures_the_period_within_one_percent(period):
    """The period, the mean time between successive peaks, is measured within 1 %."""
    traces = np.stack([sinusoid(r, period=period) for r in (0.95, 1.0, 1.03)])
    traces = np.concatenate([traces, np.clip(traces[1:2], 0.27, 0.33)])
    osc = zn.analyse(traces, DT)
    np.testing.assert_allclose(osc.period, period, rtol=0.01)


def test_ultimate_gain_finds_a_known_boundary_to_the_stated_precision():
    """On a synthetic loop whose decay ratio is known in closed form, the search brackets its
    boundary to the stated precision and returns that loop's period."""
    period = 0.5
    config = dataclasses.replace(zn.default_zn_config(), settle=0.0, precision=0.005)

    def simulate(kps):
        growth = (kps[:, None] - 42.0) / 100.0  # per second: sustained from Kp = 42 + ...
        return np.exp(growth * T[:1000]) * np.sin(2 * np.pi * T[:1000] / period)

    boundary = 42.0 + 100.0 * math.log(config.decay_ratio) / period
    ku, tu = zn.ultimate_gain(simulate, DT, 3.0, 3.0, config)
    assert boundary <= ku <= boundary * (1 + config.precision)
    assert tu == pytest.approx(period, rel=0.01)


def test_ultimate_gain_raises_without_sustained_oscillation():
    """A loop that never sustains oscillation within the ladder raises ZNError."""
    config = dataclasses.replace(zn.default_zn_config(), candidates=4, max_rungs=8)
    with pytest.raises(zn.ZNError, match="no sustained oscillation up to Kp = 8"):
        zn.ultimate_gain(lambda kps: np.tile(sinusoid(0.5), (len(kps), 1)), DT, 1.0, 1.0, config)


def pendulum_rig(m: mujoco.MjModel) -> zn.Rig:
    """The pendulum's one hinge under test from rest, nothing held."""
    empty = np.array([], dtype=int)
    return zn.Rig(
        tested=np.array([0]),
        actuators=np.array([0]),
        held=empty,
        hold_kp=empty.astype(float),
        hold_kd=empty.astype(float),
        qpos0=m.qpos0.copy(),
        channels=np.eye(1),
    )


@functools.cache
def pendulum():
    """The pendulum model and its Routh-Hurwitz Ku and Tu (see the test below)."""
    m = mujoco.MjModel.from_xml_path(str(PENDULUM))
    mass, lever = m.body_mass[1], -m.body_ipos[1, 2]
    inertia = m.body_inertia[1, 1] + mass * lever**2 + m.dof_armature[0]
    damping, tau = m.dof_damping[0], m.actuator_dynprm[0, 0]
    stiffness = mass * -m.opt.gravity[2] * lever
    ku_rh = (inertia + damping * tau) * (damping + stiffness * tau) / (inertia * tau) - stiffness
    tu_rh = 2 * math.pi / math.sqrt((damping + stiffness * tau) / (inertia * tau))
    return m, ku_rh, tu_rh


@functools.cache
def pendulum_search():
    """Z-N's search on the pendulum's simulated loop: (Ku, Tu)."""
    m, _, _ = pendulum()
    config = zn.default_zn_config()
    simulate = zn.make_joint_loop(m, pendulum_rig(m), config.step, 3.0)
    return zn.ultimate_gain(simulate, m.opt.timestep, 5.0, 5.0, config)


def test_pendulum_ultimate_gain_matches_routh_hurwitz():
    """Ku and Tu of a lagged P loop on a pendulum agree with Routh-Hurwitz to 4 % and 3 %.

    The continuous loop (J s^2 + b s + m g l)(tau s + 1) + K = 0 sustains oscillation from
    Ku = (J + b tau)(b + m g l tau)/(J tau) - m g l = 51.02 N m/rad at Tu = 2 pi / omega_u,
    omega_u = sqrt((b + m g l tau)/(J tau)), Tu = 0.4406 s. Measured at dt = 0.5 ms (Euler):
    Ku 2.9 % low and Tu 1.4 % long. Not exact because the sampled P law holds its command over a
    step, about dt/2 of delay that puts Ku 2.4 % low at this dt (in all Ku is 1.7 % low at
    0.25 ms, 5.3 % at 1 ms), and the decay criterion (ratio 0.998 per period, not 1) puts it
    0.5 % lower; the implicit damping changes it by less than the bisection's precision (the
    implicitfast integrator gives the same Ku), and the precision (1 %) only biases it upward.
    """
    m, ku_rh, tu_rh = pendulum()
    assert (ku_rh, tu_rh) == pytest.approx((51.02, 0.4406), rel=1e-3)
    ku, tu = pendulum_search()
    assert ku == pytest.approx(ku_rh, rel=0.04)
    assert tu == pytest.approx(tu_rh, rel=0.03)


def test_pendulum_linearisation_has_the_pendulum_and_lag_poles():
    """The linearised pendulum's eigenvalues are exp(s dt) of its continuous poles: the damped
    pendulum's pair, roots of J s^2 + b s + m g l (J 0.27, b 0.5, m g l 4.905), and the lag's
    -1/tau (exact: the activation is integrated exactly)."""
    m, _, _ = pendulum()
    loop = linear_loop.linearise(m, pendulum_rig(m))
    assert loop.a.shape == (3, 3) and loop.b.shape == (3, 1) and loop.c.shape == (1, 3)
    dt = m.opt.timestep
    poles = np.concatenate([np.roots([0.27, 0.5, 4.905]), [-1 / 0.01]])
    eig = np.linalg.eigvals(loop.a)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.exp(poles * dt)), atol=1e-6)


def test_pendulum_linear_ultimate_gain_is_routh_hurwitz_sampled():
    """The linearised pendulum's Ku is 2.5 % under Routh-Hurwitz's continuous one (the sampled
    P law's half-step delay, as the search test above explains) and its Tu 1.2 % longer, and the
    simulated search lands within 1 % of both: the search's own bias is small."""
    m, ku_rh, tu_rh = pendulum()
    ku, tu = linear_loop.ultimate_gain(linear_loop.linearise(m, pendulum_rig(m)), 200.0)
    assert ku / ku_rh - 1 == pytest.approx(-0.025, abs=0.003)
    assert tu / tu_rh - 1 == pytest.approx(0.012, abs=0.003)
    assert pendulum_search() == pytest.approx((ku, tu), rel=0.01)


def test_linear_ultimate_gain_of_a_sampled_first_order_loop():
    """x' = 0.9 x - K x leaves the unit circle at -1, from K = 1.9, with period two steps."""
    loop = linear_loop.LinearLoop(
        a=np.array([[0.9]]), b=np.array([[1.0]]), c=np.array([[1.0]]), dt=0.01
    )
    ku, tu = linear_loop.ultimate_gain(loop, 10.0)
    assert ku == pytest.approx(1.9, rel=1e-5)
    assert tu == pytest.approx(0.02)
    with pytest.raises(zn.ZNError, match="stable up to Kp = 1"):
        linear_loop.ultimate_gain(loop, 1.0)
    with pytest.raises(zn.ZNError, match="unstable from Kp"):
        linear_loop.ultimate_gain(loop._replace(a=np.array([[1.5]])), 10.0)


def test_joint_inertia_of_the_pendulum():
    """The hinge's inertia is the bob's about the pivot plus armature: 0.01 + 1 x 0.5^2 + 0.01."""
    m, _, _ = pendulum()
    assert zn.joint_inertia(m, m.qpos0, np.array([0])) == pytest.approx([0.27])


def test_holding_pd_gives_the_asked_frequency_and_damping_ratio():
    """kp = J w^2 and kd = 2 zeta J w less the joint's own damping, never negative."""
    kp, kd = zn.holding_pd(np.array([2.0, 0.01]), np.array([1.0, 5.0]), 100.0, 0.7)
    np.testing.assert_allclose(kp, [20000.0, 100.0])
    np.testing.assert_allclose(kd, [279.0, 0.0])


def test_actuator_without_a_lag_is_refused_in_one_line():
    """An actuator with no first-order lag gives Z-N no ladder scale: a one-line ZNError."""
    m = mujoco.MjModel.from_xml_path(str(PENDULUM))
    m.actuator_dyntype[0] = mujoco.mjtDyn.mjDYN_NONE
    with pytest.raises(zn.ZNError, match="'hinge' has no first-order lag.*zn.kp_start"):
        zn.actuator_lag(m, np.array([0]))


def test_joint_loop_leaves_the_callers_model_unchanged(mj_model):
    """Building a loop (contacts off, held joints stiffened, the tested actuators biased against
    gravity) leaves the caller's model unchanged."""
    m = mj_model
    before = [
        m.jnt_stiffness.copy(),
        m.dof_damping.copy(),
        m.actuator_biastype.copy(),
        m.actuator_biasprm.copy(),
    ]
    flags = m.opt.disableflags
    zn.make_p_loop(m, "knee", zn.default_zn_config())
    assert m.opt.disableflags == flags
    after = [m.jnt_stiffness, m.dof_damping, m.actuator_biastype, m.actuator_biasprm]
    for b, a in zip(before, after, strict=True):
        np.testing.assert_array_equal(a, b)


def test_loop_model_holds_the_start_against_gravity(mj_model):
    """Without control the tested hips stay at their start in the loop model (their actuators'
    bias carries the leg's weight there): they move under 1 % of what they fall without it."""
    test = zn.plan(mj_model, "hip", zn.default_zn_config())
    m = zn.loop_model(mj_model, test.rig)
    unbiased = zn.loop_model(mj_model, test.rig)
    unbiased.actuator_biasprm[test.rig.actuators, 0] = 0.0
    qadr = m.jnt_qposadr[test.rig.tested]
    moved = []
    for loop in (m, unbiased):
        d = mujoco.MjData(loop)
        d.qpos[:] = test.rig.qpos0
        for _ in range(50):  # 0.1 s
            mujoco.mj_step(loop, d)
        moved.append(np.abs(d.qpos[qadr] - test.rig.qpos0[qadr]).max())
    assert moved[1] > 0.02  # rad: there is weight to carry
    assert moved[0] < 0.01 * moved[1]


def test_loop_model_refuses_an_actuator_off_its_joint(mj_model):
    """A rig whose actuator drives another joint than the tested one is refused in one line."""
    adr = addresses.addresses(mj_model)
    rig = zn.plan(mj_model, "hip", zn.default_zn_config()).rig
    with pytest.raises(zn.ZNError, match="'knee_l' does not drive joint 'hip_l'"):
        zn.loop_model(mj_model, rig._replace(actuators=adr.actuator[[1, 3]]))


def test_plan_derives_pose_holds_ladder_and_length_from_the_model(mj_model):
    """By default every setting comes from the model: mid-range pose, holds at 100 rad/s and
    damping ratio 0.7 on each held joint's inertia there, rungs of 0.08 b/tau, eight estimated
    periods 2 pi sqrt(J tau / b); the rig addresses the joints through addresses.Addresses."""
    adr = addresses.addresses(mj_model)
    config = zn.default_zn_config()
    lo, hi = mj_model.jnt_range[adr.joint].T
    pose = zn.zn_pose(mj_model, adr, config)
    np.testing.assert_allclose(pose, (lo + hi) / 2)
    for i, kind in enumerate(JOINT_KINDS):
        test = zn.plan(mj_model, kind, config, adr)
        held = [r for r in range(6) if r % 3 != i]
        np.testing.assert_array_equal(test.rig.tested, adr.joint[[i, i + 3]])
        np.testing.assert_array_equal(test.rig.actuators, adr.actuator[[i, i + 3]])
        np.testing.assert_array_equal(test.rig.held, adr.joint[held])
        np.testing.assert_allclose(test.rig.qpos0[adr.qpos], pose)
        inertia = zn.joint_inertia(mj_model, test.rig.qpos0, adr.qvel)
        damping = mj_model.dof_damping[adr.qvel]
        np.testing.assert_allclose(test.rig.hold_kp, inertia[held] * 100.0**2)
        np.testing.assert_allclose(test.rig.hold_kd + damping[held], 2 * 0.7 * inertia[held] * 100)
        b, tau = damping[i], mj_model.actuator_dynprm[adr.actuator[i], 0]
        assert test.kp_start == test.kp_step == pytest.approx(0.08 * b / tau)
        assert test.duration == pytest.approx(8 * 2 * math.pi * math.sqrt(inertia[i] * tau / b))


def test_plan_takes_given_settings_as_they_are(mj_model):
    """A pose, ladder, duration or holding gains given per kind in ZNConfig are used unchanged."""
    config = dataclasses.replace(
        zn.default_zn_config(),
        pose=(0.2, 0.4, 0.0),
        kp_start=(20.0, 15.0, 5.0),
        kp_step=(21.0, 16.0, 6.0),
        duration=6.0,
        hold_kp=(45000.0, 8600.0, 520.0),
        hold_kd=(630.0, 120.0, 7.3),
    )
    adr = addresses.addresses(mj_model)
    test = zn.plan(mj_model, "knee", config, adr)
    np.testing.assert_allclose(test.rig.qpos0[adr.qpos], [0.2, 0.4, 0.0] * 2)
    assert (test.kp_start, test.kp_step, test.duration) == (15.0, 16.0, 6.0)
    np.testing.assert_array_equal(test.rig.hold_kp, [45000.0, 520.0] * 2)
    np.testing.assert_array_equal(test.rig.hold_kd, [630.0, 7.3] * 2)


def test_a_given_pose_outside_a_joints_range_is_refused_in_one_line(mj_model):
    """zn.pose outside a joint's range names the kind, the angle and the joint, from `plans`,
    which derives every test without simulating (a check before anything runs)."""
    config = dataclasses.replace(zn.default_zn_config(), pose=(0.2, 2.5, 0.0))
    with pytest.raises(zn.ZNError, match=r"zn.pose knee 2.5 rad is outside .* 'knee_l'$"):
        zn.plans(mj_model, config)


# The corners of the supported range with the least and the most inertia, and the default.
SUBJECTS = {
    "smallest": anthropometry.Subject(anthropometry.HEIGHT_RANGE[0], anthropometry.MASS_RANGE[0]),
    "default": anthropometry.default_subject(),
    "largest": anthropometry.Subject(anthropometry.HEIGHT_RANGE[1], anthropometry.MASS_RANGE[1]),
}


@functools.cache
def measured(name: str):
    """Z-N on the model for SUBJECTS[name], its wall time, and each kind's linearised Ku, Tu and
    ladder (start, step, top)."""
    subject = SUBJECTS[name]
    m = model.load_model(None if subject == anthropometry.default_subject() else subject)
    config = zn.default_zn_config()
    start = time.perf_counter()
    result = zn.run_zn(m, config)
    wall = time.perf_counter() - start
    linear = {}
    for kind in JOINT_KINDS:
        test = zn.plan(m, kind, config)
        top = test.kp_start + test.kp_step * (config.max_rungs - 1)
        ku, tu = linear_loop.ultimate_gain(linear_loop.linearise(m, test.rig), top)
        linear[kind] = {"ku": ku, "tu": tu, "ladder": (test.kp_start, test.kp_step, top)}
    return m, result, linear, wall


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_zn_matches_the_linearised_loop_for_every_supported_subject(name):
    """For the smallest, the default and the largest subject, Z-N's Ku and Tu of every joint
    kind agree with the linearised loop's (mjd_transitionFD at the pose, the P loop closed on
    the tested joints' angles, the act states in, the other joints held as in the test) to 5 %."""
    _, result, linear, _ = measured(name)
    for kind in JOINT_KINDS:
        assert result[kind]["ku"] == pytest.approx(linear[kind]["ku"], rel=0.05), kind
        assert result[kind]["tu"] == pytest.approx(linear[kind]["tu"], rel=0.05), kind


@pytest.mark.parametrize("name", list(SUBJECTS))
def test_ladder_rungs_are_under_a_tenth_of_ku_and_reach_past_four_times_it(name):
    """The derived ladder starts and climbs by at most 10 % of the linearised Ku and its top
    rung lies beyond four times it, for every subject of the range."""
    _, _, linear, _ = measured(name)
    for kind in JOINT_KINDS:
        start, step, top = linear[kind]["ladder"]
        ku = linear[kind]["ku"]
        assert max(start, step) <= 0.1 * ku, kind
        assert top >= 4 * ku, kind


def test_run_zn_on_the_exoskeleton_gives_plausible_ku_and_tu():
    """On the real model every Ku and Tu is positive and finite, Tu physically plausible."""
    _, result, _, _ = measured("default")
    assert set(result) == {"hip", "knee", "ankle"}
    for kind, entry in result.items():
        assert set(entry) == {"ku", "tu", "kp", "ki", "kd"}
        assert all(isinstance(v, float) and math.isfinite(v) and v > 0 for v in entry.values())
        # The joints' own loops: from about 1 Hz (whole leg on the hip) to 5 Hz (the foot).
        assert 0.1 < entry["tu"] < 2.0, kind
        assert (entry["kp"], entry["ki"], entry["kd"]) == pytest.approx(
            zn.zn_gains(entry["ku"], entry["tu"])
        )


def test_zn_gains_keep_the_gait_rollout_finite():
    """The Z-N gains keep the gait rollout on the real model finite."""
    m, result, _, _ = measured("default")
    gains = zn.zn_array(result)
    assert gains.shape == (3, 3)
    itae = rollout_mujoco.evaluate(task.make_task(m, steps=500), gains[None])
    assert itae.shape == (1, 3)
    assert np.isfinite(itae).all()


def test_the_supported_range_holds_its_corners_and_refuses_outside(mj_model):
    """Both tested corners and the default are supported; each way out is one line naming it."""
    for subject in SUBJECTS.values():
        assert anthropometry.unsupported(subject) is None
    assert cfg.from_dict({"subject": {"height": 1.95, "mass": 110}}).subject.mass == 110.0
    refused = {
        (3.0, 74.2): "subject.height 3.0 m is outside the supported range 1.50-1.95 m",
        (1.755, 30.0): "subject.mass 30.0 kg is outside the supported range 45-110 kg",
        (1.50, 100.0): "subject BMI 44.4 kg/m^2 (100.0 kg at 1.5 m) is outside the supported "
        "range 16-40 kg/m^2",
    }
    for (height, mass), message in refused.items():
        with pytest.raises(cfg.ConfigError) as err:
            cfg.from_dict({"subject": {"height": height, "mass": mass}})
        assert str(err.value) == message


def test_zn_settings_per_kind_are_derived_when_empty_and_checked_when_given():
    """The per-kind Z-N keys default to empty (derived), take three values (an old run's
    config.json loads as it was written), and refuse any other length in one line."""
    config = cfg.default_config()
    assert (config.zn.pose, config.zn.kp_start, config.zn.hold_kp, config.zn.duration) == (
        (),
        (),
        (),
        0.0,
    )
    old = {"pose": [0.2, 0.4, 0.0], "kp_start": [20, 15, 5], "hold_kd": [630, 120, 7.3]}
    assert cfg.from_dict({"zn": {**old, "duration": 6.0}}).zn.kp_start == (20.0, 15.0, 5.0)
    with pytest.raises(cfg.ConfigError, match="^zn.kp_step must be empty .* hip, knee, ankle$"):
        cfg.from_dict({"zn": {"kp_step": [20.0, 15.0]}})
    with pytest.raises(cfg.ConfigError, match="^zn.pose_fraction must be within"):
        cfg.from_dict({"zn": {"pose_fraction": 1.0}})


def test_tune_refuses_a_pose_outside_the_range_before_writing(tmp_path):
    """A tune whose zn.pose lies outside a joint's range stops before its run directory exists."""
    config = cfg.from_dict({"zn": {"pose": [0.2, 2.5, 0.0]}})
    with pytest.raises(zn.ZNError, match="zn.pose knee 2.5 rad"):
        tuning.run(config, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def _subjects():
    """Three very different subjects: small and light, the paper's, tall and heavy."""
    sizes = ((1.50, 45.0), (1.755, 74.2), (1.95, 110.0))
    return [cfg.build_model(cfg.override(cfg.default_config(), height=h, mass=m)) for h, m in sizes]


def test_run_zn_many_equals_run_zn_for_each_subject():
    """The searches in lockstep give every subject's run_zn result to the bit, and report each
    subject once as its last search ends."""
    config = dataclasses.replace(zn.default_zn_config(), precision=0.05, periods=3.0, candidates=8)
    models = _subjects()
    reported = []
    together = zn.run_zn_many(models, config, progress=lambda *args: reported.append(args))
    assert together == [zn.run_zn(m, config) for m in models]
    assert sorted(info["model"] for _, _, info in reported) == [0, 1, 2]
    assert [done for done, _, _ in reported] == [1, 2, 3]
    assert all(info["result"] == together[info["model"]] for _, _, info in reported)


def test_run_zn_equals_each_kind_searched_alone():
    """run_zn, the lockstep with one model, gives each joint kind's search alone through its own
    `simulate` to the bit, and reports the kinds in order as run_zn always has."""
    config = dataclasses.replace(zn.default_zn_config(), precision=0.05, periods=3.0, candidates=8)
    (m,) = _subjects()[1:2]
    reported = []
    result = zn.run_zn(m, config, progress=lambda *args: reported.append(args))
    alone = {}
    for kind, test in zn.plans(m, config).items():
        simulate = zn.make_joint_loop(m, test.rig, config.step, test.duration)
        dt = float(m.opt.timestep)
        ku, tu = zn.ultimate_gain(simulate, dt, test.kp_start, test.kp_step, config)
        kp, ki, kd = zn.zn_gains(ku, tu)
        alone[kind] = {"ku": ku, "tu": tu, "kp": kp, "ki": ki, "kd": kd}
    assert result == alone
    kus = {f"Ku {kind}": r["ku"] for kind, r in alone.items()}
    assert reported == [(i + 1, 3, dict(list(kus.items())[: i + 1])) for i in range(3)]


def test_run_zn_many_raises_the_error_run_zn_would_raise_first():
    """A ladder too short for any subject: run_zn's error of the first model, and no model
    reported done."""
    config = dataclasses.replace(zn.default_zn_config(), candidates=2, max_rungs=2)
    models = _subjects()[::2]
    with pytest.raises(zn.ZNError) as first:
        zn.run_zn(models[0], config)
    reported = []
    with pytest.raises(zn.ZNError) as raised:
        zn.run_zn_many(models, config, progress=lambda *args: reported.append(args))
    assert str(raised.value) == str(first.value) and not reported


def test_run_zn_many_without_the_native_loop_runs_one_search_at_a_time(monkeypatch):
    """Without the native loop the searches run one at a time on NumPy's loop, as run_zn."""
    config = dataclasses.replace(zn.default_zn_config(), precision=0.2, periods=2.0, candidates=4)
    monkeypatch.setattr(native, "available", lambda: False)
    models = _subjects()[:1]
    assert zn.run_zn_many(models, config) == [zn.run_zn(models[0], config)]


def test_a_search_driven_by_hand_is_ultimate_gain():
    """gain_search, sent each call's traces by hand, ends with ultimate_gain's (Ku, Tu)."""
    config = dataclasses.replace(zn.default_zn_config(), settle=0.0, candidates=5)

    def simulate(kps):
        growth = (kps[:, None] - 42.0) / 100.0
        return np.exp(growth * T[:1000]) * np.sin(2 * np.pi * T[:1000] / 0.5)

    search, calls = zn.gain_search(DT, 3.0, 3.0, config), 0
    kps = next(search)
    with pytest.raises(StopIteration) as done:
        while True:
            calls += 1
            kps = search.send(simulate(kps))
    assert calls > 3
    assert done.value.value == zn.ultimate_gain(simulate, DT, 3.0, 3.0, config)


def test_lockstep_calls_keep_one_layout_and_the_simulation_cap(mj_model):
    """A round's searches go into native calls of one data layout each, whole, none over
    CALL_SIMULATIONS simulations, in their order."""
    small = mujoco.MjModel.from_xml_path(str(PENDULUM))
    cap = zn.CALL_SIMULATIONS

    def slot(m, n):
        return zn.search._Slot(0, "hip", loop=types.SimpleNamespace(mj_model=m), kps=np.zeros(n))

    slots = [slot(mj_model, cap // 2), slot(small, 3), slot(mj_model, cap // 2), slot(mj_model, 1)]
    calls = zn.search._calls(slots)
    assert [[slots.index(s) for s in call] for call in calls] == [[0, 2], [3], [1]]
