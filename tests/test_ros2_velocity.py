"""`[control] reference_and_state_interfaces = ["position", "velocity"]`: the velocity-error form
of the ros2 law, pid_controller's `compute_command(error, ref_velocity - measured_velocity, dt)`
(ros2_controllers 6.9.0, 94e74de35f9d04f313aca8f29df66c3a76004aa7, pid_controller.cpp;
control_toolbox 6.3.0, e274281b41eb, src/pid.cpp). The reference velocity is the spline's own
derivative (the closed cycle's under `[gait] close`); native equals NumPy, MJX equals the C engine,
a recorded run replays through `DocumentedPid`'s error_dot path, and the defaults are today's.
"""

import dataclasses

import numpy as np
import pytest
from test_ros2_law import BASE, SATURATING, STRATEGIES, DocumentedPid

from exojax import config as cfg
from exojax.body import gait_file, task, trajectory
from exojax.control import disk_margins, linear_loop, margins
from exojax.core import loop as control_loop
from exojax.core import pid
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

VELOCITY = pid.POSITION_VELOCITY
ROBOT = control_loop.LoopConfig(
    control_every=2,
    delay_periods=1,
    encoder_counts=2**16,
    noise_std=1e-4,
    noise_seed=3,
    velocity_noise_std=0.02,
    torque_rate_limit=4000.0,
)


def _velocity(cycle_task, steps=None, loop=None, **control):
    ctrl = dataclasses.replace(
        task.ControlConfig(), law="ros2", reference_and_state_interfaces=VELOCITY, **control
    )
    return task.make_task(
        cycle_task.mj_model, control=ctrl, steps=steps or cycle_task.steps, loop=loop
    )


def test_the_reference_velocity_is_the_derivative_of_the_reference():
    """vref at t equals the central difference of the reference at t (h = 1e-5 s) to 1e-6 rad/s,
    for the normative cycle and for one of its own right leg."""
    gait = trajectory.GaitConfig(period=1.7)
    normative = gait_file.cycle_for(gait)
    own = trajectory.GaitCycle(
        phase=normative.phase, left=normative.left, right=np.roll(normative.left, 7, axis=0) * 0.9
    )
    t, h = np.linspace(0.0, 2 * gait.period, 301), 1e-5
    for c in (normative, own):
        numeric = (
            trajectory.reference(t + h, c, gait.period)
            - trajectory.reference(t - h, c, gait.period)
        ) / (2 * h)
        np.testing.assert_allclose(trajectory.velocity(t, c, gait.period), numeric, atol=1e-6)
    table = trajectory.velocity_table(gait, normative, 0.002, 50)
    np.testing.assert_array_equal(table, trajectory.velocity(np.arange(50) * 0.002, normative, 1.7))


def test_a_closed_gaits_task_carries_the_closed_references_velocity():
    """Under `[gait] close` the task's vref is the closed cycle's derivative: it matches the
    central difference of the task's own qref (O(dt^2): 2e-3 rad/s), and not the normative's."""
    base = cfg.override(cfg.default_config(), steps=400)
    closed = cfg.build_task(
        dataclasses.replace(base, gait=dataclasses.replace(base.gait, close=True))
    )
    plain = cfg.build_task(base)
    central = (closed.qref[2:] - closed.qref[:-2]) / (2 * closed.dt)
    error = np.abs(closed.vref[1:-1] - central).max()
    assert error < 2e-3, error
    assert np.abs(plain.vref[1:-1] - central).max() > 10 * error


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_a_recorded_run_replays_through_the_documented_error_dot_update(cycle_task, strategy):
    """A recorded run's measured angles (the encoder's count of q) and velocities (dq plus the
    velocity's noise of the evaluation stream), fed update by update through
    `DocumentedPid.compute_command(error, error_dot, dt)`, give the commands the run applied,
    held between updates, to 1e-12 N m, on the NumPy and the native loop."""
    loop = dataclasses.replace(ROBOT, delay_periods=0, torque_rate_limit=0.0)
    t = _velocity(cycle_task, steps=300, loop=loop, antiwindup_strategy=strategy)
    limit, every = t.adr.torque_limit, loop.control_every
    noise = t.noise()
    assert noise.shape == (t.control_updates, 12)
    worst = 0.0
    for gains in (SATURATING, BASE):
        traces = [rollout_mujoco.traces(t, gains, native_loop=False)]
        if native.available():
            traces.append(rollout_mujoco.traces(t, gains, native_loop=True))
        for trace in traces:
            per_joint = pid.per_actuator(gains)
            pids = [DocumentedPid(*per_joint[j], -limit[j], limit[j], strategy) for j in range(6)]
            held = np.zeros(6)
            for k in range(t.steps):
                if k % every == 0:
                    m = k // every
                    y = pid.measure(trace["q"][k], noise[m, :6], loop.resolution)
                    e = trace["qref"][k] - y
                    e_dot = trace["vref"][k] - (trace["dq"][k] + noise[m, 6:])
                    held = np.array(
                        [pids[j].compute_command(e[j], t.control_dt, e_dot[j]) for j in range(6)]
                    )
                worst = max(worst, float(np.abs(trace["ctrl"][k] - held).max()))
            if gains is SATURATING:
                assert (np.abs(trace["ctrl"]) == limit).any(), "the command should saturate"
    print(f"velocity-form replay, {strategy}: largest command difference {worst:.1e} N m")
    assert worst <= 1e-12, worst


@pytest.mark.skipif(not native.available(), reason="the native loop does not load")
def test_native_equals_the_numpy_loop_under_the_velocity_form(cycle_task):
    """Over a gait cycle, sensible and saturating sets score alike on the native and the NumPy
    loop to 1e-9 relative under the velocity form, ideal and on a robot's loop with velocity
    noise; and the form changes the score (the velocity is really read)."""
    for loop in (None, ROBOT):
        t = _velocity(cycle_task, loop=loop, antiwindup_strategy="back_calculation")
        gains = np.stack([0.7 * BASE, BASE, SATURATING])
        numpy_itae = rollout_mujoco.evaluate(t, gains, native_loop=False)
        native_itae = rollout_mujoco.evaluate(t, gains, native_loop=True)
        assert np.isfinite(numpy_itae).all()
        np.testing.assert_allclose(native_itae, numpy_itae, rtol=1e-9, atol=0)
        position = dataclasses.replace(
            t, control=dataclasses.replace(t.control, reference_and_state_interfaces=pid.POSITION)
        )
        if loop is not None:
            position = dataclasses.replace(
                position, loop=dataclasses.replace(loop, velocity_noise_std=0.0)
            )
        assert not np.allclose(rollout_mujoco.evaluate(position, gains), numpy_itae, rtol=1e-6)


def test_mjx_equals_the_c_engine_under_the_velocity_form(cycle_task):
    """MJX (float32) equals the C engine on ITAE per joint to 1e-3 relative over 300 steps of the
    velocity form (back_calculation), ideal loop and a robot's with velocity noise."""
    import jax.numpy as jnp  # noqa: PLC0415 (MJX only here)

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    gains = np.stack([0.7 * BASE, BASE, 2.0 * BASE])
    for loop in (None, ROBOT):
        t = _velocity(cycle_task, steps=300, loop=loop, antiwindup_strategy="back_calculation")
        c_itae = rollout_mujoco.evaluate(t, gains)
        evaluate = rollout_mjx.make_evaluate(t)
        mjx_itae = np.asarray(evaluate(rollout_mjx.put(t), jnp.asarray(gains, jnp.float32)), float)
        worst = np.abs(mjx_itae / c_itae - 1).max()
        print(f"MJX vs C engine, velocity form, loop {loop is not None}: {worst:.1e}")
        np.testing.assert_allclose(mjx_itae, c_itae, rtol=1e-3)


def test_the_angles_noise_is_unchanged_by_the_velocitys():
    """With velocity noise the angle's table is the one it was (its own generator); the
    velocity's is drawn from (noise_seed, stream, 1)."""
    loop = control_loop.LoopConfig(noise_std=1e-3, noise_seed=5, velocity_noise_std=0.1)
    t = cfg.build_task(cfg.override(cfg.default_config(), steps=40))
    t = dataclasses.replace(t, loop=loop)
    for stream in (0, 3):
        table = t.noise(stream)
        angle = control_loop.noise_table(loop, t.control_updates, stream)
        np.testing.assert_array_equal(table[:, :6], angle)
        velocity = np.random.default_rng((5, stream, 1)).normal(0.0, 0.1, (t.control_updates, 6))
        np.testing.assert_array_equal(table[:, 6:], velocity)
        assert t.noise_shape == table.shape


def test_defaults_are_the_position_form():
    assert task.ControlConfig().reference_and_state_interfaces == ("position",)
    assert not task.ControlConfig().pid_law.velocity
    assert control_loop.LoopConfig().velocity_noise_std == 0.0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[control]\nreference_and_state_interfaces = ["position", "velocity"]\n',
            'needs control.law = "ros2"',
        ),
        (
            '[control]\nlaw = "ros2"\nreference_and_state_interfaces = ["velocity"]\n',
            'must be ["position"] or ["position", "velocity"]',
        ),
        (
            '[control]\nlaw = "ros2"\nreference_and_state_interfaces = "position"\n',
            "must be a list",
        ),
        (
            '[control]\nlaw = "ros2"\nreference_and_state_interfaces = ["position", "velocity"]\n'
            "[loop]\nvelocity_noise_std = 0.1\n",
            "loop.velocity_noise_std needs loop.noise_seed",
        ),
        (
            '[control]\nlaw = "ros2"\nreference_and_state_interfaces = ["position", "velocity"]\n'
            "[loop]\nvelocity_noise_std = -0.1\nnoise_seed = 1\n",
            "loop.velocity_noise_std must not be negative",
        ),
        (
            '[control]\nlaw = "ros2"\n[loop]\nvelocity_noise_std = 0.1\nnoise_seed = 1\n',
            "loop.velocity_noise_std needs control.reference_and_state_interfaces",
        ),
    ],
)
def test_a_bad_interfaces_value_is_refused_in_one_line(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(cfg.ConfigError) as err:
        cfg.load(path)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_the_cli_refuses_the_exojax_law_with_velocity_in_one_line(tmp_path, capsys):
    from exojax import cli  # noqa: PLC0415

    path = tmp_path / "c.toml"
    path.write_text('[control]\nreference_and_state_interfaces = ["position", "velocity"]\n')
    assert cli.main(["tune", "--config", str(path), "--out", str(tmp_path / "o")]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and "needs control.law" in lines[0], lines


def test_traces_npz_carries_what_a_replay_needs(cycle_task, tmp_path):
    """evaluate's traces.npz holds dq and vref beside q and qref (an addition): read back, the
    velocity form's commands replay through `DocumentedPid` to 1e-12 N m (ideal loop)."""
    from exojax import evaluation  # noqa: PLC0415

    t = _velocity(cycle_task, steps=120, antiwindup_strategy="conditional_integration")
    tr = rollout_mujoco.traces(t, BASE)
    evaluation.write(tmp_path, {}, tr, BASE)
    saved = np.load(tmp_path / "traces.npz")
    assert {"q", "qref", "ctrl", "dq", "vref"} <= set(saved.files)
    limit, per_joint = t.adr.torque_limit, pid.per_actuator(BASE)
    pids = [
        DocumentedPid(*per_joint[j], -limit[j], limit[j], "conditional_integration")
        for j in range(6)
    ]
    for k in range(t.steps):
        e, e_dot = saved["qref"][k] - saved["q"][k], saved["vref"][k] - saved["dq"][k]
        u = [pids[j].compute_command(e[j], t.control_dt, e_dot[j]) for j in range(6)]
        np.testing.assert_allclose(saved["ctrl"][k], u, atol=1e-12, rtol=0)


# The margins see the law as run: a small plant of angle and velocity, T = 2 ms.
DT = 0.002
PLANT = linear_loop.LinearLoop(
    a=np.array([[1.0, DT], [-0.5 * DT, 1 - 0.2 * DT]]),
    b=np.array([[0.0], [DT]]),
    c=np.array([[1.0, 0.0]]),
    dt=DT,
    cv=np.array([[0.0, 1.0]]),
)
LAW = pid.Law(name="ros2", u_clamp_min=-1e12, u_clamp_max=1e12, velocity=True)


@pytest.mark.parametrize("delay", [0, 2])
def test_the_velocity_forms_open_loop_is_the_z_transform_of_the_simulated_one(delay):
    """L(z) of the velocity form (the loop broken at the command) equals -sum_k u_k z^-k of the
    command's response to an impulse at the command, simulated through the plant, the delay
    line and `pid.update` with error_dot = -v, at |z| = 1.05 (where the sums converge)."""
    gains = np.array([300.0, 400.0, 8.0])
    n = 4000
    x, state = np.zeros(2), pid.init_law(LAW, np.zeros(1))
    line, u = [0.0] * delay, np.zeros(n)
    for k in range(n):
        e, e_dot = -(PLANT.c @ x), -(PLANT.cv @ x)
        command, state = pid.update(LAW, state, e, gains[None], np.ones(1), DT, error_dot=e_dot)
        u[k] = command[0]
        line.append(1.0 if k == 0 else 0.0)  # the impulse enters where the loop is broken
        x = PLANT.a @ x + PLANT.b[:, 0] * line.pop(0)
    z = 1.05 * np.exp(1j * np.linspace(0.01, np.pi, 9))
    series = -(u[None] * z[:, None] ** -np.arange(n)).sum(axis=1)
    found = margins.loop_response(PLANT, gains, 0.005, delay, z, margins.VELOCITY_LAW)
    np.testing.assert_allclose(found, series, rtol=1e-8)
    # and it is not the raw-difference law's
    other = margins.loop_response(PLANT, gains, 0.005, delay, z, "ros2")
    assert not np.allclose(other, series, rtol=1e-3)


@pytest.mark.parametrize("delay", [0, 1])
def test_the_velocity_forms_closed_loop_steps_as_the_law(delay):
    """margins.closed_loop under the velocity form advances the state as `pid.update` with
    error_dot does (the state: plant, i_term, the pending commands; no e_last)."""
    gains = np.array([30.0, 10.0, 0.5])
    m = margins.closed_loop(PLANT, gains, 0.005, delay, law=margins.VELOCITY_LAW)
    assert m.shape == (2 + 1 + delay,) * 2
    x = np.array([0.1, -0.2])
    s = np.concatenate([x, np.zeros(1 + delay)])
    state, pending = pid.init_law(LAW, np.zeros(1)), [0.0] * delay
    for _ in range(50):
        u, state = pid.update(
            LAW, state, -(PLANT.c @ x), gains[None], np.ones(1), DT, error_dot=-(PLANT.cv @ x)
        )
        pending.append(u[0])
        x = PLANT.a @ x + PLANT.b[:, 0] * pending.pop(0)
        s = m @ s
        np.testing.assert_allclose(s, [*x, state.integral[0], *pending], atol=1e-12)


@pytest.mark.parametrize("delay", [0, 2])
def test_one_channels_disk_loop_is_the_angle_loop_with_the_velocity_closed(delay):
    """With one channel, the disk margins' loop at the angle is z^-d C_p P / (1 + z^-d Kd P_v)
    (the velocity feedback closed inside), and its closed loop has margins.closed_loop's
    spectral radius."""
    gains = np.array([200.0, 400.0, 5.0])
    theta = np.geomspace(1e-3, np.pi, 40)
    z = np.exp(1j * theta)
    p = margins.plant_response(PLANT, z)
    pv = margins.plant_response(PLANT._replace(c=PLANT.cv), z)
    c_p = gains[0] + gains[1] * DT / (z - 1)
    expected = z**-delay * c_p * p / (1 + z**-delay * gains[2] * pv)
    found = disk_margins.open_loop(PLANT, gains[None], 0.005, delay, theta, margins.VELOCITY_LAW)
    np.testing.assert_allclose(found[:, 0, 0], expected, rtol=1e-10)
    ours = disk_margins.closed_loop(PLANT, gains[None], 0.005, delay, margins.VELOCITY_LAW)
    theirs = margins.closed_loop(PLANT, gains, 0.005, delay, margins.VELOCITY_LAW)
    assert np.abs(np.linalg.eigvals(ours)).max() == pytest.approx(
        np.abs(np.linalg.eigvals(theirs)).max(), rel=1e-9
    )


def test_the_velocity_forms_margins_are_its_own(cycle_task):
    """MuJoCo's angle advances by the step's new velocity, so at the physics step the plant to
    the velocity is (z - 1) / (T z) times the plant to the angle (to the linearisation's finite
    differences) and the two forms' margins agree; held over two steps with a period's delay,
    the velocity form's margins are its own (`margins.law_of` picks the law)."""
    velocity = _velocity(cycle_task, steps=200)
    position = dataclasses.replace(
        velocity,
        control=dataclasses.replace(velocity.control, reference_and_state_interfaces=pid.POSITION),
    )
    assert margins.law_of(velocity) == margins.VELOCITY_LAW
    assert margins.law_of(position) == "ros2"
    (loop,) = margins.linearise_joints(velocity, margins.gait_poses(velocity, 2.0, (0.0,)))[0]
    z = np.exp(1j * np.geomspace(1e-3, np.pi, 30))
    angle = margins.plant_response(loop, z)
    speed = margins.plant_response(margins.velocity_plant(loop), z)
    np.testing.assert_allclose(speed, (z - 1) / (loop.dt * z) * angle, rtol=1e-4)
    worst = {}
    for every, delay in ((1, 0), (2, 1)):
        a, b = (
            margins.margins(t, BASE, 2.0, phases=(0.0,), control_every=every, delay=delay)
            for t in (velocity, position)
        )
        worst[every] = max(
            abs(a[k][m] - b[k][m])
            for k in ("hip", "knee", "ankle")
            for m in ("gain_margin_db", "phase_margin_deg")
        )
    print(f"velocity vs difference form, largest margin difference: {worst}")
    assert worst[1] < 1e-3 and worst[2] > 1e-2, worst
