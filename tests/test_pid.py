"""Tests of the discrete PID law (exojax.pid): the P, I and D responses and saturation as known
answers, conditional-integration anti-windup, numpy = jax.numpy, and a linear closed loop
against scipy.signal."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import signal

from exojax.core import pid

DT, TAU = 0.002, 0.005  # the model's step and the task's derivative filter
NO_LIMIT = np.full(3, np.inf)


def _gains(kp=0.0, ki=0.0, kd=0.0, n=3):
    return np.tile([kp, ki, kd], (n, 1)).astype(float)


def _run(errors, gains, limit=NO_LIMIT, dt=DT, tau=TAU, xp=np):
    """Feed errors (K, n) through the law from init(errors[0]): commands (K, n) and states."""
    state = pid.init(errors[0], xp)
    us, states = [], []
    for e in errors:
        u, state = pid.step(state, e, gains, limit, dt, tau, xp)
        us.append(u)
        states.append(state)
    return np.asarray(us), states


def test_pure_p_is_kp_times_error():
    """With Ki = Kd = 0 the command is Kp e, whatever the error's history."""
    rng = np.random.default_rng(0)
    errors = rng.normal(size=(50, 3))
    kp = np.array([600.0, 400.0, 150.0])
    gains = np.stack([kp, np.zeros(3), np.zeros(3)], axis=-1)
    u, _ = _run(errors, gains)
    np.testing.assert_array_equal(u, kp * errors)


def test_integral_of_a_constant_error_grows_as_ki_e_t():
    """With Kp = Kd = 0 and constant e, the command after step k is Ki e t_k, t_k = (k+1) dt."""
    e = np.array([0.1, -0.2, 0.05])
    ki = 300.0
    u, states = _run(np.tile(e, (500, 1)), _gains(ki=ki))
    t = np.arange(1, 501) * DT  # the integral includes the current sample (backward rectangle)
    np.testing.assert_allclose(u, ki * e * t[:, None], rtol=1e-12)
    np.testing.assert_allclose(states[-1].integral, e * 1.0, rtol=1e-12)  # 500 steps = 1 s


def test_derivative_of_a_ramp_converges_to_its_slope():
    """For e = a t the filtered derivative is a (1 - (1 - alpha)^k): within 1% after 6 tau."""
    a = np.array([0.5, -2.0, 3.0])
    k = np.arange(200)
    errors = a * (k * DT)[:, None]
    kd = 30.0
    u, states = _run(errors, _gains(kd=kd))
    alpha = DT / (TAU + DT)
    # The first-order filter's recursion, solved: d_k = a (1 - (1 - alpha)^k), from d_0 = 0.
    expected = a * (1.0 - (1.0 - alpha) ** k)[:, None]
    derivative = np.array([s.derivative for s in states])
    np.testing.assert_allclose(derivative, expected, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(u, kd * derivative, rtol=1e-14)
    settled = k * DT >= 6 * TAU
    np.testing.assert_array_less(np.abs(derivative[settled] / a - 1.0), 0.01)
    np.testing.assert_allclose(derivative[-1], a, rtol=1e-9)


def test_derivative_filter_recursion_on_an_arbitrary_error():
    """The derivative state follows d_k = d_{k-1} + alpha ((e_k - e_{k-1}) / dt - d_{k-1})."""
    rng = np.random.default_rng(1)
    errors = np.cumsum(rng.normal(scale=0.01, size=(100, 3)), axis=0)
    _, states = _run(errors, _gains(kd=1.0))
    alpha = DT / (TAU + DT)
    d = np.zeros(3)
    for k in range(1, len(errors)):
        d = d + alpha * ((errors[k] - errors[k - 1]) / DT - d)
        np.testing.assert_allclose(states[k].derivative, d, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(states[0].derivative, 0.0)  # no derivative kick at the start


def test_saturation_clips_at_the_limit():
    """The command never leaves [-limit, limit] per actuator and is exactly the limit when cut."""
    limit = np.array([100.0, 100.0, 60.0])
    errors = np.array([[1.0, -1.0, 1.0], [0.01, -0.01, 0.01], [-1.0, 1.0, -1.0]])
    u, _ = _run(errors, _gains(kp=1000.0), limit)
    np.testing.assert_array_equal(u[0], [100.0, -100.0, 60.0])
    np.testing.assert_array_equal(u[1], [10.0, -10.0, 10.0])  # inside the limits: untouched
    np.testing.assert_array_equal(u[2], [-100.0, 100.0, -60.0])


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_anti_windup_holds_the_integral_while_saturated(sign):
    """Saturated with the error pushing further, the integral holds; it integrates on reversal."""
    limit = np.full(3, 10.0)
    kp, ki = 20.0, 100.0
    e = sign * 0.2  # Kp e = 4 N m: the integral term saturates the output after 0.3 s
    push, reverse = 400, 50
    errors = np.concatenate([np.full((push, 3), e), np.full((reverse, 3), -e)])
    u, states = _run(errors, _gains(kp=kp, ki=ki), limit)
    integral = np.array([s.integral[0] for s in states])
    saturated = np.abs(u[:push, 0]) == 10.0
    first = np.argmax(saturated)
    assert 0 < first and saturated[first:].all()
    # Before saturation the integral grows by e dt per step.
    np.testing.assert_allclose(np.diff(integral[:first]), e * DT, rtol=1e-9)
    # From the first saturated step on it holds, at most one step past the limit's value.
    np.testing.assert_array_equal(integral[first:push], integral[first - 1])
    assert abs(kp * e + ki * integral[first - 1]) <= 10.0
    # Reversed error: integrates again at once, and the output leaves the limit at once
    # (a wound-up integral would have kept it saturated for about as long as it was pushed).
    np.testing.assert_allclose(np.diff(integral[push - 1 :]), -e * DT, rtol=1e-9)
    assert (np.abs(u[push:, 0]) < 10.0).all()
    np.testing.assert_allclose(
        u[push, 0], -kp * e + ki * (integral[first - 1] - e * DT), rtol=1e-12
    )


def test_anti_windup_hinges_on_the_error_against_the_output():
    """Saturated, the integral holds only if the error pushes the output further into the limit."""
    limit = np.full(3, 10.0)
    gains = _gains(kp=1.0, ki=100.0)
    # A large positive integral saturates the output upwards in both cases.
    state = pid.PIDState(integral=np.full(3, 1.0), derivative=np.zeros(3), error=np.zeros(3))
    # e > 0 pushes further: winding up, so the integral holds.
    u, new = pid.step(state, np.full(3, 0.001), gains, limit, DT, TAU)
    np.testing.assert_array_equal(u, 10.0)
    np.testing.assert_array_equal(new.integral, 1.0)
    # e < 0 pulls back while still saturated: integrating is unwinding, so it proceeds.
    u, new = pid.step(state, np.full(3, -0.001), gains, limit, DT, TAU)
    np.testing.assert_array_equal(u, 10.0)
    np.testing.assert_allclose(new.integral, 1.0 - 0.001 * DT, rtol=1e-14)


def _random_case(seed=2, steps=300, n=6):
    rng = np.random.default_rng(seed)
    errors = np.cumsum(rng.normal(scale=0.02, size=(steps, n)), axis=0)
    gains = rng.uniform([100, 10, 1], [800, 400, 40], size=(n, 3))
    limit = np.array([100.0, 100.0, 60.0, 100.0, 100.0, 60.0])
    return errors, gains, limit


def test_jax_numpy_law_equals_numpy():
    """The law under jax.numpy (eager, jitted; float64 and float32) gives numpy's numbers."""
    errors, gains, limit = _random_case()
    u_np, states = _run(errors, gains, limit)
    assert (np.abs(u_np) == limit).any() and (np.abs(u_np) < limit).any()  # both regimes hit

    def scan(errors, gains, limit):
        def body(state, e):
            u, state = pid.step(state, e, gains, limit, DT, TAU, jnp)
            return state, u

        return jax.lax.scan(body, pid.init(errors[0], jnp), errors)

    with jax.enable_x64(True):
        args = tuple(jnp.asarray(a, dtype=jnp.float64) for a in (errors, gains, limit))
        u_eager, _ = _run(*args, xp=jnp)
        final, u_jit = jax.jit(scan)(*args)
        np.testing.assert_allclose(u_eager, u_np, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(u_jit), u_np, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.asarray(final.integral), states[-1].integral, rtol=1e-12)
    args32 = tuple(jnp.asarray(a, dtype=jnp.float32) for a in (errors, gains, limit))
    _, u_32 = jax.jit(scan)(*args32)
    np.testing.assert_allclose(np.asarray(u_32), u_np, rtol=1e-4, atol=1e-3)


def test_per_actuator_shares_a_kinds_gains_between_legs():
    """per_actuator maps (..., 3, 3) kinds to (..., 6, 3) actuators: left and right alike."""
    gains = np.arange(2 * 9, dtype=float).reshape(2, 3, 3)
    out = pid.per_actuator(gains)
    assert out.shape == (2, 6, 3)
    np.testing.assert_array_equal(out[:, :3], gains)
    np.testing.assert_array_equal(out[:, 3:], gains)
    np.testing.assert_array_equal(pid.per_actuator(jnp.asarray(gains), jnp), out)


# A joint without gravity: J q'' + b q' = u (kg m^2, N m s).
J, B = 0.5, 2.0
LOOP_GAINS = np.array([[100.0, 0.0, 0.0], [100.0, 50.0, 0.0], [100.0, 50.0, 10.0]])  # P, PI, PID


def _reference(t):
    return 0.3 * np.sin(2 * np.pi * t)


def _continuous_closed_loop(kp, ki, kd, tau):
    """State space of the continuous loop: x = (q, qdot, integral of e, derivative filter state).

    The filter is Kd s / (tau s + 1) on e, realised as x_f' = (e - x_f) / tau, de = (e - x_f) / tau.
    Input r, output q.
    """
    # e = r - q; u = kp e + ki x_i + kd (e - x_f) / tau.
    ke = kp + kd / tau  # u's coefficient on e
    a = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-ke / J, -B / J, ki / J, -kd / tau / J],
            [-1.0, 0.0, 0.0, 0.0],
            [-1.0 / tau, 0.0, 0.0, -1.0 / tau],
        ]
    )
    b = np.array([[0.0], [ke / J], [1.0], [1.0 / tau]])
    c = np.array([[1.0, 0.0, 0.0, 0.0]])
    return signal.StateSpace(a, b, c, np.zeros((1, 1)))


def _discrete_closed_loop(dt, t_end=2.0):
    """The discrete law at step dt around the plant, stepped exactly over each held command."""
    steps = int(round(t_end / dt))
    t = np.arange(steps) * dt
    q, w = np.zeros(3), np.zeros(3)
    state = pid.init(_reference(0.0) - q)
    decay = np.exp(-B * dt / J)
    out = np.zeros((steps, 3))
    for k in range(steps):
        out[k] = q
        u, state = pid.step(state, _reference(t[k]) - q, LOOP_GAINS, NO_LIMIT, dt, TAU)
        w_end = u / B  # terminal velocity under the held torque
        q = q + w_end * dt + (w - w_end) * (J / B) * (1.0 - decay)
        w = w_end + (w - w_end) * decay
    return t, out


def test_linear_closed_loop_matches_scipy():
    """P, PI and PID around J q'' + b q' = u, discretely, track scipy.signal.lsim's continuous loop.

    The plant is stepped exactly for a held command (zero-order hold), so what remains between
    the discrete and continuous loops is the law's discretisation: the command held over a step,
    the rectangle-rule integral and the backward-difference filter, each a lag of about dt / 2.
    At dt = 1e-4 s on this 1 Hz reference that is a few 1e-4 of the response (measured 2e-4 to
    5e-4), so the tolerance is 2e-3 of the peak; and halving dt halves the difference, which a
    wrong sign or a misscaled integral or derivative (errors of order 1 that do not shrink with
    dt) cannot do.
    """
    differences = []
    for dt in (1e-4, 5e-5):
        t, q = _discrete_closed_loop(dt)
        diff = []
        for i, (kp, ki, kd) in enumerate(LOOP_GAINS):
            loop = _continuous_closed_loop(kp, ki, kd, TAU)
            assert (np.linalg.eigvals(loop.A).real <= 1e-9).all()  # stable (P: an idle integrator)
            _, q_cont, _ = signal.lsim(loop, _reference(t), t)
            diff.append(np.abs(q[:, i] - q_cont).max() / np.abs(q_cont).max())
        differences.append(diff)
    coarse, fine = np.array(differences)
    np.testing.assert_array_less(coarse, 2e-3)
    np.testing.assert_allclose(fine / coarse, 0.5, atol=0.05)  # first-order convergence
