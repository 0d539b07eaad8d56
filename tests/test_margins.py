"""Tests of exojax.margins: closed forms, scipy.signal's response of the same loop, and the
closed-loop simulation at the predicted critical gain."""

from __future__ import annotations

import collections
import math

import mujoco
import numpy as np
import pytest
from scipy import signal

from exojax import zn
from exojax.control import linear_loop, margins
from exojax.core import pid

DT = 0.002
TAU = 0.005  # the derivative filter's constant, s


def integrator(dt=DT) -> linear_loop.LinearLoop:
    """P(z) = dt / (z - 1): a sampled integrator."""
    return linear_loop.LinearLoop(a=np.eye(1), b=np.array([[dt]]), c=np.eye(1), dt=dt)


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_sampled_integrator_under_p_control_has_its_closed_form_margins(delay):
    """L = Kp dt z^-d / (z - 1): the phase crosses -180 deg at w T = pi / (2d + 1), where
    |L| = Kp dt / (2 sin(w T / 2)), and |L| = 1 at w T = 2 asin(Kp dt / 2), where the phase is
    -90 deg - (d + 1/2) w T."""
    kp = 20.0
    found = margins.loop_margins(integrator(), [kp, 0.0, 0.0], TAU, delay=delay)
    theta_pc = math.pi / (2 * delay + 1)
    theta_gc = 2 * math.asin(kp * DT / 2)
    gm_db = 20 * math.log10(2 * math.sin(theta_pc / 2) / (kp * DT))
    pm_deg = 90.0 - math.degrees((delay + 0.5) * theta_gc)
    hz = 1 / (2 * math.pi * DT)
    assert found.stable
    assert found.gain_margin_db == pytest.approx(gm_db, rel=1e-6)
    assert found.phase_crossover_hz == pytest.approx(theta_pc * hz, rel=1e-6)
    assert found.phase_margin_deg == pytest.approx(pm_deg, rel=1e-6)
    assert found.gain_crossover_hz == pytest.approx(theta_gc * hz, rel=1e-6)


def test_the_closed_loop_loses_stability_at_the_gain_margin():
    """Gains raised by the gain margin put a closed-loop eigenvalue on the unit circle, with
    the hold and the delay in the loop: the curve and the state space agree."""
    loop = lag_and_integrator()
    gains = np.array([2.0, 1.0, 0.1])
    found = margins.loop_margins(loop, gains, TAU, control_every=3, delay=2)
    k = 10 ** (found.gain_margin_db / 20)
    plant = margins.held_plant(loop, 3)

    def radius(scale):
        return np.abs(np.linalg.eigvals(margins.closed_loop(plant, gains * scale, TAU, 2))).max()

    assert found.stable and k > 1.5
    assert radius(k) == pytest.approx(1.0, abs=1e-6)
    assert radius(0.98 * k) < 1.0 < radius(1.02 * k)


def test_an_unstable_loop_is_reported_unstable():
    found = margins.loop_margins(integrator(), [1500.0, 0.0, 0.0], TAU)
    assert not found.stable
    assert found.gain_margin_db < 0


def test_a_loop_that_never_reaches_unit_gain_has_no_phase_margin():
    """A P loop whose gain stays under 1 at every frequency: the phase margin is infinite; its
    gain margin is at the Nyquist frequency, z = -1, where L = -0.1 / 1.5 (a closed-loop pole
    reaches -1 at Kp = 15)."""
    loop = linear_loop.LinearLoop(a=np.array([[0.5]]), b=np.array([[0.1]]), c=np.eye(1), dt=DT)
    found = margins.loop_margins(loop, [1.0, 0.0, 0.0], TAU)
    assert found.stable
    assert math.isinf(found.phase_margin_deg) and math.isnan(found.gain_crossover_hz)
    assert found.gain_margin_db == pytest.approx(20 * math.log10(15.0), rel=1e-9)
    assert found.phase_crossover_hz == pytest.approx(1 / (2 * DT))


def lag_and_integrator(lag=0.01, dt=DT) -> linear_loop.LinearLoop:
    """1 / (s (lag s + 1)), sampled with a zero-order hold (scipy's cont2discrete)."""
    a = np.array([[0.0, 1.0], [0.0, -1.0 / lag]])
    b = np.array([[0.0], [1.0 / lag]])
    ad, bd, cd, _, _ = signal.cont2discrete((a, b, np.array([[1.0, 0.0]]), np.zeros((1, 1))), dt)
    return linear_loop.LinearLoop(a=ad, b=bd, c=cd, dt=dt)


def scipy_open_loop(gains, control_every, delay, lag=0.01):
    """The same open loop from transfer-function polynomials: the plant sampled at the control
    period by scipy, the PID over the common denominator (z - 1)(z - (1 - alpha)), z^-d."""
    period = DT * control_every
    held = lag_and_integrator(lag, period)
    num, den = signal.ss2tf(held.a, held.b, held.c, np.zeros((1, 1)))
    kp, ki, kd = gains
    alpha = period / (TAU + period)
    beta = 1 - alpha
    pid_num = (
        kp * np.polymul([1, -1], [1, -beta])
        + ki * period * np.polymul([1, 0], [1, -beta])
        + kd * (alpha / period) * np.polymul([1, -1], [1, -1])
    )
    pid_den = np.polymul([1, -1], [1, -beta])
    den = np.polymul(np.polymul(den, pid_den), [1] + [0] * delay)
    return signal.dlti(np.polymul(num[0], pid_num), den, dt=period)


@pytest.mark.parametrize("control_every, delay", [(1, 0), (4, 2)])
def test_margins_agree_with_scipy_signals_response_of_the_same_loop(control_every, delay):
    """The held plant, the PID and the delay as scipy.signal's transfer function: the same
    response, and on its dense grid the same margins."""
    gains = np.array([3.0, 2.0, 0.2])
    loop = lag_and_integrator()
    plant = margins.held_plant(loop, control_every)
    theta = np.geomspace(1e-3, np.pi, 200001)
    _, l_scipy = signal.dfreqresp(scipy_open_loop(gains, control_every, delay), theta)
    ours = margins.open_loop(plant, gains, TAU, delay, theta[::1000])
    np.testing.assert_allclose(ours, l_scipy[::1000], rtol=1e-6)

    found = margins.loop_margins(loop, gains, TAU, control_every, delay)
    hz = 1 / (2 * math.pi * DT * control_every)
    im = np.sign(l_scipy.imag)
    cross = np.flatnonzero((im[:-1] != im[1:]) & (l_scipy.real[:-1] < 0))
    gm = -20 * np.log10(np.abs(l_scipy[cross]))
    i = cross[np.argmin(np.where(gm > 0, gm, np.inf))]
    assert found.gain_margin_db == pytest.approx(gm[gm > 0].min(), abs=1e-3)
    assert found.phase_crossover_hz == pytest.approx(theta[i] * hz, rel=1e-4)
    unit = np.flatnonzero(np.diff(np.sign(np.abs(l_scipy) - 1)) != 0)
    pm = 180 - np.abs(np.degrees(np.angle(l_scipy[unit])))
    assert found.phase_margin_deg == pytest.approx(pm.min(), abs=1e-2)
    assert found.gain_crossover_hz == pytest.approx(theta[unit[np.argmin(pm)]] * hz, rel=1e-4)


def test_held_plant_is_the_plant_sampled_at_the_control_period():
    """Holding the command over N steps of the plant sampled at dt is the plant sampled with a
    zero-order hold at N dt."""
    held = margins.held_plant(lag_and_integrator(), 5)
    direct = lag_and_integrator(dt=5 * DT)
    np.testing.assert_allclose(held.a, direct.a, atol=1e-12)
    np.testing.assert_allclose(held.b, direct.b, atol=1e-12)
    assert held.dt == pytest.approx(5 * DT)


def simulate_rig(mj_model, rig, gains, control_every, delay, duration, step=1e-3):
    """The rig's one tested joint under the PID in MuJoCo (contacts off, the others held): the
    angle sampled every control period, the command applied `delay` periods later and held."""
    m = zn.loop_model(mj_model, rig)
    d = mujoco.MjData(m)
    d.qpos[:] = rig.qpos0
    mujoco.mj_forward(m, d)
    qadr, act = m.jnt_qposadr[rig.tested[0]], rig.actuators[0]
    qref = rig.qpos0[qadr] + step
    period = control_every * m.opt.timestep
    state = pid.init(np.array([qref - d.qpos[qadr]]))
    pending = collections.deque([0.0] * delay)  # gravity is carried by the rig's feedforward
    angles = []
    for _ in range(int(round(duration / period))):
        angles.append(d.qpos[qadr])
        u, state = pid.step(
            state, np.array([qref - d.qpos[qadr]]), gains[None], np.array([np.inf]), period, TAU
        )
        pending.append(float(u[0]))
        d.ctrl[act] = pending.popleft()
        for _ in range(control_every):
            mujoco.mj_step(m, d)
    return np.array(angles), period


@pytest.mark.parametrize(
    "role, gains, control_every, delay",
    [
        (0, [110.0, 277.0, 10.9], 1, 0),  # hip_l, about its Z-N gains
        (2, [90.0, 285.0, 2.4], 1, 0),  # ankle_l, Kp and Kd three times Z-N's
        (0, [110.0, 277.0, 10.9], 2, 1),  # control every 2 steps, one period late
    ],
)
def test_at_the_predicted_critical_gain_the_closed_loop_oscillates(
    mj_model, cycle_task, role, gains, control_every, delay
):
    """With every gain raised by the gain margin the simulated loop (MuJoCo, the rig, no
    contacts) sustains its oscillation over a dozen periods, at the phase crossover's period;
    at half that it decays."""
    pose = margins.gait_poses(cycle_task, 2.0)[3]
    rig = zn.make_rig(mj_model, cycle_task.adr, [role], pose, zn.default_zn_config(), np.eye(1))
    gains = np.asarray(gains)
    found = margins.loop_margins(
        linear_loop.linearise(mj_model, rig), gains, TAU, control_every, delay
    )
    assert found.stable and 6.0 < found.gain_margin_db < 60.0
    critical = gains * 10 ** (found.gain_margin_db / 20)
    duration = 12 / found.phase_crossover_hz
    for scale, low, high in ((1.0, 0.99, 1.01), (0.5, 0.0, 0.6)):
        q, period = simulate_rig(mj_model, rig, scale * critical, control_every, delay, duration)
        osc = zn.analyse(q, period, settle=0.3)
        assert low <= osc.ratio <= high, (scale, osc.ratio)
        if scale == 1.0:
            assert osc.period == pytest.approx(1 / found.phase_crossover_hz, rel=0.05)


def test_margins_of_a_gain_set_take_the_worst_pose_and_side(cycle_task):
    """Per joint kind: the worst over both sides and every pose; more gain, less margin; a
    margin under its floor is flagged."""
    zn_like = np.array([[110.0, 277.0, 10.9], [84.0, 351.0, 5.0], [30.0, 285.0, 0.8]])
    found = margins.margins(cycle_task, zn_like, 2.0)
    assert set(found) == {"hip", "knee", "ankle"}
    hip = found["hip"]
    assert hip["stable"] and hip["gain_margin_joint"] in ("hip_l", "hip_r")
    assert hip["gain_margin_pose"] in margins.PHASES
    loops = margins.linearise_joints(cycle_task, margins.gait_poses(cycle_task, 2.0))
    each = [margins.loop_margins(lp, zn_like[0], TAU) for side in (0, 3) for lp in loops[side]]
    assert hip["gain_margin_db"] == pytest.approx(min(m.gain_margin_db for m in each))
    assert hip["phase_margin_deg"] == pytest.approx(min(m.phase_margin_deg for m in each))
    raised = margins.margins(cycle_task, zn_like * [4.0, 1.0, 4.0], 2.0)
    assert raised["ankle"]["gain_margin_db"] < found["ankle"]["gain_margin_db"] - 6
    gm, pm = margins.worst(found)
    assert gm == min(m["gain_margin_db"] for m in found.values())
    lines = margins.flags(found)
    assert any(line.startswith("hip: phase margin") for line in lines) == (
        hip["phase_margin_deg"] < 30
    )


def test_separate_sides_are_reported_per_joint(cycle_task):
    gains = np.tile([[110.0, 277.0, 10.9], [84.0, 351.0, 5.0], [30.0, 285.0, 0.8]], (2, 1))
    gains[5] *= [10.0, 1.0, 10.0]
    found = margins.margins(cycle_task, gains, 2.0, phases=(0.0,))
    assert list(found) == ["hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r"]
    assert found["ankle_r"]["gain_margin_db"] < found["ankle_l"]["gain_margin_db"] - 15


def test_flags_name_the_group_the_margin_and_where():
    good = {"gain_margin_db": 12.0, "phase_margin_deg": 45.0, "stable": True}
    bad = {
        "gain_margin_db": 4.5,
        "gain_margin_joint": "knee_r",
        "gain_margin_pose": 0.25,
        "phase_margin_deg": None,  # never crosses unit gain: infinite, never flagged
        "stable": True,
    }
    assert margins.flags({"hip": good}) == []
    assert margins.flags({"hip": good, "knee": bad}) == [
        "knee: gain margin 4.5 dB < 6 dB (knee_r at 25% of the cycle)"
    ]
    assert margins.flags({"ankle": dict(good, stable=False)}) == [
        "ankle: the linearised closed loop is unstable"
    ]
    assert margins.worst({"knee": bad}) == (4.5, None)


def test_plant_response_of_a_defective_plant_is_solved_directly():
    """A Jordan block has no modal form: P(z) = 1 / (z - 0.5)^2 all the same."""
    loop = linear_loop.LinearLoop(
        a=np.array([[0.5, 1.0], [0.0, 0.5]]), b=np.array([[0.0], [1.0]]), c=np.eye(2)[:1], dt=DT
    )
    z = np.exp(1j * np.array([0.1, 1.0, 3.0]))
    np.testing.assert_allclose(margins.plant_response(loop, z), 1 / (z - 0.5) ** 2, rtol=1e-12)


def test_a_task_in_a_robot_like_loop_has_the_margins_of_its_rate_and_delay(cycle_task):
    """`of_task` reads the hold and the delay from the task's [loop]; they cost phase."""
    import dataclasses  # noqa: PLC0415

    from exojax.core import loop as control_loop  # noqa: PLC0415

    robot = dataclasses.replace(
        cycle_task, loop=control_loop.LoopConfig(control_every=2, delay_periods=1)
    )
    zn_like = np.array([[110.0, 277.0, 10.9], [84.0, 351.0, 5.0], [30.0, 285.0, 0.8]])
    found = margins.of_task(robot, zn_like, 2.0)
    assert found == margins.margins(cycle_task, zn_like, 2.0, control_every=2, delay=1)
    ideal = margins.of_task(cycle_task, zn_like, 2.0)
    assert found["ankle"]["phase_margin_deg"] < ideal["ankle"]["phase_margin_deg"]
