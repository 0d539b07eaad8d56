"""`[control] law = "ros2"`: control_toolbox's Pid (ros-controls/control_toolbox 6.3.0, commit
e274281b41eb1c3f4817b2226c4ddbc6863b5d66, doc/control_toolbox.md and src/pid.cpp) as
ros2_controllers' pid_controller runs it, on every loop: native equals NumPy, MJX equals the C
engine, a recorded run replays through an implementation of the documented update written
here, its C(z) is the law's, and a tune runs end to end.
"""

import dataclasses
import json
import math
import pathlib

import numpy as np
import pytest

from exojax import cli, config
from exojax.body import task
from exojax.control import linear_loop, margins
from exojax.core import loop as control_loop
from exojax.core import pid
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

ROOT = pathlib.Path(__file__).resolve().parent.parent
BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
# Gains that saturate the command for much of the run (so the anti-windup strategies matter),
# and a sensible set, and one with Kd = 0 (back_calculation's other default time constant).
SATURATING = 20.0 * BASE
NO_KD = BASE * np.array([1.0, 1.0, 0.0])
STRATEGIES = pid.ANTIWINDUP


def _ros2(cycle_task, steps=None, loop=None, **control):
    """The cycle task (or `steps` of it) under the ros2 law with `control`'s parameters."""
    ctrl = dataclasses.replace(task.ControlConfig(), law="ros2", **control)
    return task.make_task(
        cycle_task.mj_model, control=ctrl, steps=steps or cycle_task.steps, loop=loop
    )


class DocumentedPid:
    """control_toolbox's Pid for one joint, written from doc/control_toolbox.md's equations (and
    pid.hpp's defaults: i_min/i_max +-inf, error_deadband epsilon, e_last 0 after a reset)."""

    def __init__(self, p, i, d, u_min, u_max, strategy, t_t=0.0, i_min=-math.inf, i_max=math.inf):
        self.p, self.i, self.d = p, i, d
        self.u_min, self.u_max, self.strategy = u_min, u_max, strategy
        self.i_min, self.i_max = i_min, i_max
        eps = np.finfo(float).eps
        if strategy == "back_calculation" and t_t == 0.0 and abs(i) > eps:
            t_t = math.sqrt(d / i) if abs(d) > eps else p / i
        self.t_t, self.eps = t_t, eps
        self.i_term = 0.0
        self.error_last = 0.0

    def compute_command(self, error, dt, error_dot=None):
        """`compute_command(error, dt)`; with error_dot, `compute_command(error, error_dot, dt)`
        (pid_controller's two-interface call): d_error is error_dot, error_last is left."""
        if error_dot is None:
            d_error = (error - self.error_last) / dt
            self.error_last = error
        else:
            d_error = error_dot
        command = self.p * error + self.i_term + self.d * d_error
        command_sat = min(max(command, self.u_min), self.u_max)
        if abs(error) > self.eps:  # outside the error deadband
            if self.strategy == "back_calculation":
                if abs(self.i) > self.eps:
                    self.i_term += dt * (self.i * error + 1 / self.t_t * (command_sat - command))
            elif self.strategy == "conditional_integration":
                if abs(command - command_sat) <= self.eps or error * command <= 0:
                    self.i_term += dt * self.i * error
            else:
                self.i_term += dt * self.i * error
        self.i_term = min(max(self.i_term, self.i_min), self.i_max)
        return command_sat


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("every", [1, 3])
def test_a_recorded_run_replays_through_the_documented_update(cycle_task, strategy, every):
    """The measured angles of a recorded run (the NumPy loop and the native one), fed update by
    update through `DocumentedPid`, give the commands the run applied, held between updates,
    to 1e-12 N m; with an encoder (the measured angle is its count of the recorded q)."""
    loop = control_loop.LoopConfig(control_every=every, encoder_counts=2**16 if every > 1 else 0)
    clamps = {"i_clamp_min": -20.0, "i_clamp_max": 30.0} if strategy == "none" else {}
    t = _ros2(cycle_task, steps=400, loop=loop, antiwindup_strategy=strategy, **clamps)
    limit = t.adr.torque_limit
    worst = 0.0
    for gains in (SATURATING, BASE, NO_KD):
        traces = [rollout_mujoco.traces(t, gains, native_loop=False)]
        if native.available():
            traces.append(rollout_mujoco.traces(t, gains, native_loop=True))
        for trace in traces:
            per_joint = pid.per_actuator(gains)
            pids = [
                DocumentedPid(
                    *per_joint[j],
                    -limit[j],
                    limit[j],
                    strategy,
                    **{k.replace("_clamp", ""): v for k, v in clamps.items()},
                )
                for j in range(6)
            ]
            y = pid.measure(trace["q"], None, loop.resolution)
            held = np.zeros(6)
            for k in range(t.steps):
                if k % every == 0:
                    e = trace["qref"][k] - y[k]
                    held = np.array([pids[j].compute_command(e[j], t.control_dt) for j in range(6)])
                worst = max(worst, float(np.abs(trace["ctrl"][k] - held).max()))
            if gains is SATURATING:
                assert (np.abs(trace["ctrl"]) == limit).any(), "the command should saturate"
    print(f"replay, {strategy}, every {every}: largest command difference {worst:.1e} N m")
    assert worst <= 1e-12, worst


@pytest.mark.skipif(not native.available(), reason="the native loop does not load")
@pytest.mark.parametrize("strategy", STRATEGIES)
def test_native_equals_the_numpy_loop_under_the_ros2_law(cycle_task, strategy):
    """Over a gait cycle with contact, sensible and saturating sets score alike on the native
    and the NumPy loop to 1e-9 relative, per strategy, with clamps and a robot's loop."""
    loop = control_loop.LoopConfig(
        control_every=2,
        delay_periods=1,
        encoder_counts=2**16,
        noise_std=1e-4,
        noise_seed=3,
        torque_rate_limit=4000.0,
    )
    worst = []
    for t in (
        _ros2(cycle_task, antiwindup_strategy=strategy),
        _ros2(
            cycle_task,
            loop=loop,
            antiwindup_strategy=strategy,
            tracking_time_constant=0.05,
            i_clamp_min=-10.0,
            i_clamp_max=10.0,
            u_clamp_min=-40.0,
            u_clamp_max=60.0,
        ),
    ):
        gains = np.stack([0.7 * BASE, BASE, SATURATING, NO_KD])
        numpy_itae = rollout_mujoco.evaluate(t, gains, native_loop=False)
        native_itae = rollout_mujoco.evaluate(t, gains, native_loop=True)
        finite = np.isfinite(numpy_itae)
        np.testing.assert_array_equal(np.isfinite(native_itae), finite)
        assert finite[:3].all()  # Kd = 0 may diverge in the delayed loop: +inf on both
        np.testing.assert_allclose(native_itae[finite], numpy_itae[finite], rtol=1e-9, atol=0)
        worst.append(float(np.abs(native_itae[finite] / numpy_itae[finite] - 1).max()))
    print(f"native vs NumPy, {strategy}: largest relative ITAE difference {max(worst):.1e}")


def test_the_ros2_law_is_not_the_exojax_law(cycle_task):
    """The same gains score differently under the two laws (the ros2 law is really run), and
    the default law is today's."""
    assert task.ControlConfig().law == "exojax"
    ros2 = rollout_mujoco.evaluate(_ros2(cycle_task, steps=300), BASE[None])
    exo = rollout_mujoco.evaluate(task.make_task(cycle_task.mj_model, steps=300), BASE[None])
    assert np.isfinite(ros2).all() and not np.allclose(ros2, exo, rtol=1e-6)


def test_pid_response_is_the_z_transform_of_the_ros2_update():
    """C(z) of the ros2 law equals sum_k h_k z^-k of its impulse response (unsaturated) at
    |z| = 1.05, where the integrator's sum converges."""
    gains = np.array([50.0, 20.0, 0.8])
    period, n = 0.002, 3000
    law = pid.Law(name="ros2", u_clamp_min=-1e12, u_clamp_max=1e12)
    state = pid.init_law(law, np.zeros(1))
    h = np.zeros(n)
    for k in range(n):
        u, state = pid.update(
            law, state, np.array([1.0 if k == 0 else 0.0]), gains[None], np.ones(1), period
        )
        h[k] = u[0]
    z = 1.05 * np.exp(1j * np.linspace(0.01, np.pi, 7))
    series = (h[None] * z[:, None] ** -np.arange(n)).sum(axis=1)
    np.testing.assert_allclose(
        margins.pid_response(gains, z, period, 0.005, "ros2"), series, rtol=1e-9
    )


def test_ros2_closed_loop_steps_as_the_law_on_a_linear_plant():
    """margins.closed_loop under the ros2 law advances the state as ros2_step does, with one
    period of delay, on a small linear plant."""
    plant = linear_loop.LinearLoop(
        a=np.array([[1.0, 0.002], [-0.05, 0.98]]),
        b=np.array([[0.0], [0.002]]),
        c=np.array([[1.0, 0.0]]),
        dt=0.002,
    )
    gains = np.array([30.0, 10.0, 0.5])
    m = margins.closed_loop(plant, gains, 0.005, 1, law="ros2")
    x = np.array([0.1, -0.2])
    s = np.concatenate([x, [0.0, 0.0, 0.0]])  # plant, i_term, e_last, the pending command
    law = pid.Law(name="ros2", u_clamp_min=-1e12, u_clamp_max=1e12)
    state = pid.init_law(law, np.zeros(1))
    pending = 0.0
    for _ in range(50):
        e = -(plant.c @ x)
        u, state = pid.update(law, state, e, gains[None], np.ones(1), plant.dt)
        x = plant.a @ x + plant.b[:, 0] * pending
        pending = u[0]
        s = m @ s
        np.testing.assert_allclose(s, [*x, state.integral[0], state.error[0], pending], atol=1e-12)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("law", "ros", "control.law must be one of 'exojax', 'ros2'"),
        ("antiwindup_strategy", "legacy", "control.antiwindup_strategy must be one of"),
        ("tracking_time_constant", -1.0, "control.tracking_time_constant must be 0"),
        ("i_clamp_max", -1.0, "control.i_clamp_max must be 0 (none) or positive"),
        ("i_clamp_min", 1.0, "control.i_clamp_min must be 0 (none) or negative"),
        ("u_clamp_max", -1.0, "control.u_clamp_max must be 0 (the torque limit) or positive"),
    ],
)
def test_a_bad_ros2_value_is_refused_in_one_line(tmp_path, key, value, message):
    path = tmp_path / "c.toml"
    path.write_text(f"[control]\n{key} = {json.dumps(value)}\n")
    with pytest.raises(config.ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        config.load(path)


def _hardware_ros2(tmp_path, steps=60):
    hardware = (ROOT / "experiments" / "hardware.toml").read_text()
    assert "\n[run]\n" in hardware and "\n[control]\n" in hardware
    text = hardware.replace("\n[run]\n", f"\n[run]\nsteps = {steps}\n", 1).replace(
        "\n[control]\n",
        '\n[control]\nlaw = "ros2"\nantiwindup_strategy = "back_calculation"\n',
        1,
    )
    path = tmp_path / "hardware_ros2.toml"
    path.write_text(text + "\n[zn]\nperiods = 3.0\nprecision = 0.1\n")
    return path


@pytest.mark.parametrize("backend", ["mujoco", "mjx"])
def test_hardware_config_with_the_ros2_law_tunes_end_to_end(tmp_path, backend):
    """experiments/hardware.toml with `law = "ros2"` tunes at test size (C engine; MJX tiny),
    and result.json records the law and its parameters."""
    path = _hardware_ros2(tmp_path)
    out = tmp_path / backend
    argv = ["tune", "--config", str(path), "--out", str(out), "--backend", backend]
    assert (
        cli.main([*argv, "--particles", "2" if backend == "mujoco" else "4", "--iterations", "1"])
        == 0
    )
    result = json.loads((out / "result.json").read_text())
    controller = result["controller"]
    assert controller["law"] == "ros2" and controller["antiwindup"] == "back_calculation"
    ros2 = controller["ros2"]
    assert ros2["antiwindup_strategy"] == "back_calculation"
    assert ros2["i_clamp_max"] is None and ros2["u_clamp_max"]["hip_l"] == pytest.approx(
        controller["torque_limit_nm"]["hip_l"]
    )
    assert all(np.isfinite(v) for v in result["itae"].values())
    assert config.build_task(config.load(path)).control.law == "ros2"


def test_mjx_equals_the_c_engine_under_the_ros2_law(cycle_task):
    """MJX (float32) equals the C engine on ITAE per joint to 1e-3 relative over a gait cycle
    under the ros2 law (back_calculation, the default clamps) on the three sensible sets, as
    under the exojax law. The fourth, 20 x BASE, chatters at the torque limit, where the raw
    difference (Kd / T = 3e5 N m s/rad per rad) turns float32 round-off into different switching:
    measured 4.5 % apart, so it is scored (finite on both) but not held to the tolerance."""
    import jax.numpy as jnp  # noqa: PLC0415 (MJX only here)

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    t = _ros2(cycle_task, antiwindup_strategy="back_calculation")
    gains = np.stack([0.7 * BASE, BASE, 2.0 * BASE, SATURATING])
    c_itae = rollout_mujoco.evaluate(t, gains)
    evaluate = rollout_mjx.make_evaluate(t)
    mjx_itae = np.asarray(evaluate(rollout_mjx.put(t), jnp.asarray(gains, jnp.float32)), float)
    assert np.isfinite(c_itae).all() and np.isfinite(mjx_itae).all()
    worst = np.abs(mjx_itae[:3] / c_itae[:3] - 1).max()
    print(f"MJX vs C engine under the ros2 law: largest relative ITAE difference {worst:.1e}")
    np.testing.assert_allclose(mjx_itae[:3], c_itae[:3], rtol=1e-3)
