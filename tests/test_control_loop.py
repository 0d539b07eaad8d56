"""Tests of the loop around the PID law (exojax.control_loop): the controller's rate with the
command held between updates, the delay, the encoder's counts, the seeded noise, the torque-rate
limit and the effort objective, on the native and NumPy C-engine loops and on MJX; and the ideal
loop (everything off) giving today's numbers bit for bit."""

import dataclasses
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import batch

from exojax import config
from exojax.body import task
from exojax.core import loop as control_loop
from exojax.core import metrics, pid
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
# Every part on: a 250 Hz controller on the 2 ms physics step, one period of delay, a 14-bit
# encoder, noise of a few counts, a torque-rate limit that binds (8 N m per update).
ROBOT = control_loop.LoopConfig(
    control_every=2,
    delay_periods=1,
    encoder_counts=2**14,
    noise_std=2e-4,
    noise_seed=3,
    torque_rate_limit=2000.0,
)
STEPS = 200

needs_native = pytest.mark.skipif(not native.available(), reason="the native loop does not load")


# The robot loop's tasks score ITAE + effort, so that every parity test covers both sums (with a
# weight that makes the effort the larger term over this horizon).
EFFORT = task.ControlConfig(objective="itae+effort", effort_weight=1.0)


@pytest.fixture(scope="module")
def robot_task(mj_model):
    return task.make_task(mj_model, steps=STEPS, control=EFFORT, loop=ROBOT)


def _task(mj_model, steps=STEPS, control=None, **loop):
    return task.make_task(
        mj_model, steps=steps, control=control, loop=control_loop.LoopConfig(**loop)
    )


def test_encoder_reads_the_nearest_count_half_up():
    """A 0.25 rad count reads 0.1 as 0, 0.13 and 0.125 as 0.25, -0.125 as 0, -0.13 as -0.25."""
    q = np.array([0.1, 0.13, 0.125, -0.125, -0.13, 0.0])
    np.testing.assert_array_equal(pid.measure(q, None, 0.25), [0, 0.25, 0.25, 0, -0.25, 0])
    np.testing.assert_array_equal(pid.measure(q, None, 0.0), q)
    np.testing.assert_array_equal(pid.measure(q, q, 0.0), 2 * q)


def test_delay_line_shifts_commands_by_d_updates():
    """Commands 1, 2, 3, ... through a delay of d come out as d zeros, then 1, 2, 3, ..."""
    for d in (0, 1, 3):
        hold = pid.hold_init((1, 2), d)
        out = []
        for n in range(1, 8):
            held, hold = pid.actuate(hold, np.full((1, 2), float(n)), d, 0.0)
            out.append(held[0, 0])
        np.testing.assert_array_equal(out, [0.0] * d + list(range(1, 8 - d)))


def test_rate_limit_ramps_at_its_step():
    """A step of 10 N m through a rate limit of 3 N m per update ramps 3, 6, 9, 10, 10."""
    hold = pid.hold_init((1,), 0)
    out = []
    for _ in range(5):
        held, hold = pid.actuate(hold, np.array([10.0]), 0, 3.0)
        out.append(held[0])
    np.testing.assert_array_equal(out, [3.0, 6.0, 9.0, 10.0, 10.0])


def test_noise_table_is_seeded_per_stream():
    """The same (seed, stream) gives the same table; another stream or seed another; no noise
    gives an empty table."""
    a = control_loop.noise_table(ROBOT, 50, 4)
    np.testing.assert_array_equal(a, control_loop.noise_table(ROBOT, 50, 4))
    assert a.shape == (50, 6) and 1e-4 < a.std() < 3e-4
    assert not np.array_equal(a, control_loop.noise_table(ROBOT, 50, 5))
    other = dataclasses.replace(ROBOT, noise_seed=4)
    assert not np.array_equal(a, control_loop.noise_table(other, 50, 4))
    assert control_loop.noise_table(control_loop.LoopConfig(), 50, 4).shape == (0, 6)
    assert control_loop.tuning_stream(0) != control_loop.EVALUATION_STREAM


# ITAE (3 gain sets x 3 joint kinds) of 300 steps of the ideal loop, as the C engine gave them
# on the development machine before the loop around the law existed (float.hex: exact float64).
TODAY_ITAE = [
    ["0x1.b1ae6c0ab2cc1p-7", "0x1.1b59dfa20d6c3p-7", "0x1.c4543d662fc78p-7"],
    ["0x1.0d3211aba7fafp-7", "0x1.2fadbe04e47bcp-8", "0x1.f0b3d623aaa78p-8"],
    ["0x1.fd5bb4bdf4f38p-9", "0x1.250e35794ea52p-7", "0x1.7d56d49f9284dp-6"],
]


def _todays_loop(the_task, gains):
    """The C-engine loop as it was before `[loop]`: the law on the true angle at every physics
    step, its command applied at once. ITAE (P, 3) and the commands (T, P, 6)."""
    n, adr, dt = len(gains), the_task.adr, the_task.dt
    sims = batch.Batch(the_task.mj_model, nsim=n, nthread=1)
    qpos, qvel, ctrl, act = (sims.bind(f) for f in ("qpos", "qvel", "ctrl", "act"))
    qpos[:], qvel[:], act[:] = the_task.qpos0, the_task.qvel0, 0.0
    per_act = pid.per_actuator(gains)
    error = the_task.qref[0] - qpos[:, adr.qpos]
    state, itae = pid.init(error), np.zeros((n, 6))
    abs_prev, t_prev, commands = np.abs(error), 0.0, []
    for k in range(the_task.steps):
        t = k * dt
        error = the_task.qref[k] - qpos[:, adr.qpos]
        itae += metrics.itae_increment(t_prev, abs_prev, t, np.abs(error), dt)
        abs_prev, t_prev = np.abs(error), t
        tau = the_task.control.derivative_tau
        u, state = pid.step(state, error, per_act, adr.torque_limit, dt, tau)
        ctrl[:, adr.actuator] = u
        commands.append(u.copy())
        sims.step()
    return metrics.per_kind(itae), np.array(commands)


@pytest.mark.parametrize("native_loop", [pytest.param(True, marks=needs_native), False])
def test_everything_off_is_todays_loop_bit_for_bit(mj_model, native_loop):
    """With the loop's defaults (the paper's config sets none), ITAE and every command equal
    those of the loop before `[loop]` existed, bit for bit; and ITAE the figures recorded then."""
    paper = config.load(pathlib.Path(__file__).parents[1] / "experiments/paper.toml")
    assert paper.loop == control_loop.LoopConfig() and paper.control.objective == "itae"
    ideal = _task(mj_model, steps=300)
    gains = np.stack([0.7 * BASE, BASE, 2.0 * BASE])
    itae, commands = _todays_loop(ideal, gains)
    np.testing.assert_array_equal(
        rollout_mujoco.evaluate(ideal, gains, native_loop=native_loop), itae
    )
    for p in range(len(gains)):
        ctrl = rollout_mujoco.traces(ideal, gains[p], native_loop=native_loop)["ctrl"]
        np.testing.assert_array_equal(ctrl, commands[:, p])
    # Another machine's MuJoCo build may round differently: there the figures agree to rounding.
    today = np.vectorize(float.fromhex)(np.array(TODAY_ITAE))
    np.testing.assert_allclose(itae, today, rtol=1e-9, atol=0)


@needs_native
def test_native_equals_numpy_with_every_part_of_the_loop_on(robot_task):
    """Rate, delay, encoder, seeded noise and rate limit: the native loop's ITAE and commands
    equal the NumPy loop's (1e-9 relative), on the evaluation stream and on a tuning stream."""
    gains = np.stack([0.7 * BASE, BASE, 2.0 * BASE])
    for stream in (control_loop.EVALUATION_STREAM, control_loop.tuning_stream(7)):
        noise = robot_task.noise(stream)
        fast = rollout_mujoco.evaluate(robot_task, gains, native_loop=True, noise=noise)
        slow = rollout_mujoco.evaluate(robot_task, gains, native_loop=False, noise=noise)
        np.testing.assert_allclose(fast, slow, rtol=1e-9)
    a = rollout_mujoco.traces(robot_task, BASE, native_loop=True)
    b = rollout_mujoco.traces(robot_task, BASE, native_loop=False)
    np.testing.assert_allclose(a["ctrl"], b["ctrl"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(a["effort"], b["effort"], rtol=1e-9)


def test_noise_changes_the_score_and_the_stream_chooses_it(robot_task):
    """Different noise streams give different scores; the same stream the same score."""
    gains = BASE[None]
    s1 = rollout_mujoco.evaluate(robot_task, gains, noise=robot_task.noise(1))
    s2 = rollout_mujoco.evaluate(robot_task, gains, noise=robot_task.noise(2))
    assert not np.array_equal(s1, s2)
    np.testing.assert_array_equal(
        s1, rollout_mujoco.evaluate(robot_task, gains, noise=robot_task.noise(1))
    )
    with pytest.raises(ValueError, match="noise must be"):
        rollout_mujoco.evaluate(robot_task, gains, noise=np.zeros((3, 6)))


@pytest.mark.parametrize("native_loop", [pytest.param(True, marks=needs_native), False])
def test_command_is_held_between_updates_and_delayed_by_whole_periods(robot_task, native_loop):
    """At a 1/2 control rate the command changes only at updates (zero-order hold); the first
    update's command is 0 (one period of delay); and the command at update n is the law's output
    at update n - 1, the law recomputed offline from the trace's angles and the noise."""
    tr = rollout_mujoco.traces(robot_task, BASE, native_loop=native_loop)
    ctrl, every = tr["ctrl"], ROBOT.control_every
    np.testing.assert_array_equal(ctrl[1::every], ctrl[0::every][: len(ctrl[1::every])])
    assert (ctrl[every::every] != ctrl[:-every:every]).any(axis=0).all()
    np.testing.assert_array_equal(ctrl[0], 0.0)
    # The law offline, on what the encoder read at each update (no rate limit, to see the shift).
    unlimited = dataclasses.replace(
        robot_task, loop=dataclasses.replace(ROBOT, torque_rate_limit=0)
    )
    tr = rollout_mujoco.traces(unlimited, BASE, native_loop=native_loop)
    noise, limit = unlimited.noise(), unlimited.adr.torque_limit
    updates = np.arange(0, STEPS, every)
    measured = unlimited.qref[updates] - pid.measure(tr["q"][updates], noise, ROBOT.resolution)
    state, law = pid.init(measured[0]), []
    tau, dt = unlimited.control.derivative_tau, unlimited.control_dt
    for e in measured:
        u, state = pid.step(state, e, pid.per_actuator(BASE), limit, dt, tau)
        law.append(u)
    np.testing.assert_allclose(tr["ctrl"][updates][1:], np.array(law)[:-1], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("native_loop", [pytest.param(True, marks=needs_native), False])
def test_torque_rate_limit_bounds_every_change_and_binds(robot_task, native_loop):
    """No command changes by more than rate x control period between updates, and some do by
    that much (the limit binds on this gait)."""
    ctrl = rollout_mujoco.traces(robot_task, BASE, native_loop=native_loop)["ctrl"]
    change = np.abs(np.diff(ctrl, axis=0))
    step = ROBOT.torque_rate_limit * robot_task.control_dt
    assert change.max() <= step * (1 + 1e-12)
    assert np.isclose(change, step, rtol=1e-12).any()


def test_effort_increment_known_answer():
    """A command held at half the limit for 100 steps of 2 ms has effort 100 * 0.002 / 4."""
    total = sum(
        metrics.effort_increment(np.array([5.0]), np.array([10.0]), 0.002) for _ in range(100)
    )
    np.testing.assert_allclose(total, [0.05], rtol=1e-12)


@pytest.mark.parametrize("native_loop", [pytest.param(True, marks=needs_native), False])
def test_effort_objective_adds_the_weighted_integral_of_the_normalised_command(
    mj_model, native_loop
):
    """objective "itae+effort" scores ITAE + lambda * sum over legs of the integral of
    (u / u_max)^2 dt, that integral computed here from the trace's commands."""
    weight = 0.3
    effort_control = dataclasses.replace(
        task.ControlConfig(), objective="itae+effort", effort_weight=weight
    )
    plain = _task(mj_model, steps=100)
    with_effort = _task(mj_model, steps=100, control=effort_control)
    gains = np.stack([BASE, 2.0 * BASE])
    itae = rollout_mujoco.evaluate(plain, gains, native_loop=native_loop)
    score = rollout_mujoco.evaluate(with_effort, gains, native_loop=native_loop)
    for p in range(2):
        ctrl = rollout_mujoco.traces(plain, gains[p], native_loop=native_loop)["ctrl"]
        effort = ((ctrl / plain.adr.torque_limit) ** 2).sum(axis=0) * plain.dt
        np.testing.assert_allclose(score[p], itae[p] + weight * metrics.per_kind(effort), rtol=1e-9)
    assert (score > itae).all()


def test_timestep_sets_the_physics_step_of_a_copy(mj_model):
    """loop.timestep = 1 ms gives a 1 kHz loop on a copy of the model; the model is untouched."""
    fast = _task(mj_model, steps=20, timestep=0.001)
    assert fast.dt == 0.001 and fast.control_dt == 0.001 and mj_model.opt.timestep == 0.002
    assert np.isfinite(rollout_mujoco.evaluate(fast, BASE[None])).all()


def test_mjx_equals_the_c_engine_with_every_part_of_the_loop_on(robot_task):
    """MJX (float32) runs the same loop as the C engine: ITAE + effort within 1e-3 relative on
    the same noise, with the noise an argument (another stream, no new program)."""
    gains = np.stack([0.7 * BASE, BASE])
    evaluate = rollout_mjx.make_evaluate(robot_task)
    device = rollout_mjx.put(robot_task)
    for stream in (control_loop.EVALUATION_STREAM, control_loop.tuning_stream(2)):
        noisy = rollout_mjx.with_noise(device, robot_task.noise(stream))
        mjx = np.asarray(evaluate(noisy, jnp.asarray(gains, jnp.float32)), float)
        c_engine = rollout_mujoco.evaluate(robot_task, gains, noise=robot_task.noise(stream))
        np.testing.assert_allclose(mjx, c_engine, rtol=1e-3)
    assert evaluate._cache_size() == 1
