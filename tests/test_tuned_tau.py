"""Tests of the derivative filter's time constant tuned with the gains (`[control]
tune_derivative_tau`): the law reads each actuator's Tf from a fourth gain column on every loop
(NumPy, native, MJX), a Tf column equal to derivative_tau everywhere is the three-column law to
the bit, and the search's box, result and exports carry it."""

import dataclasses

import numpy as np
import pytest

from exojax.core import pid
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
TAUS = np.array([0.001, 0.004, 0.015])  # distinct per group: hip, knee, ankle


def _with_tau(gains, taus):
    """(..., K, 3) gains with the Tf column (K,) appended."""
    gains = np.asarray(gains, float)
    column = np.broadcast_to(np.asarray(taus, float)[:, None], (*gains.shape[:-1], 1))
    return np.concatenate([gains, column], axis=-1)


def test_step_alpha_is_each_actuators_own():
    """pid.step with a Tf column filters each actuator with alpha = dt / (Tf + dt): one step from
    rest gives derivative = alpha * de / dt per actuator."""
    dt, limit = 0.002, np.full(3, 1e9)
    state = pid.init(np.zeros(3))
    error = np.array([0.1, 0.1, 0.1])
    gains = _with_tau(np.tile([0.0, 0.0, 1.0], (3, 1)), TAUS)
    u, new = pid.step(state, error, gains, limit, dt, derivative_tau=0.005)
    np.testing.assert_allclose(new.derivative, dt / (TAUS + dt) * 0.1 / dt, rtol=1e-15)
    np.testing.assert_array_equal(u, new.derivative)


def test_a_tau_column_of_derivative_tau_is_the_three_column_law_to_the_bit(cycle_task):
    """Gains (P, K, 4) whose Tf is derivative_tau everywhere score exactly as (P, K, 3), on the
    NumPy loop and the native loop."""
    tau = cycle_task.control.derivative_tau
    gains = np.stack([BASE, 2.0 * BASE])
    four = _with_tau(gains, np.full(3, tau))
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:200])
    loops = [False, True] if native.available() else [False]
    for native_loop in loops:
        three_itae = rollout_mujoco.evaluate(short, gains, native_loop=native_loop)
        four_itae = rollout_mujoco.evaluate(short, four, native_loop=native_loop)
        np.testing.assert_array_equal(four_itae, three_itae)


@pytest.mark.skipif(not native.available(), reason="the native loop does not load")
def test_native_equals_numpy_with_distinct_per_joint_tau(cycle_task):
    """With a distinct Tf per joint (K = 6) the native loop scores as the NumPy loop to 1e-9,
    and differently from the shared derivative_tau (the column is read)."""
    gains = np.concatenate([BASE, 1.5 * BASE])
    taus6 = np.array([0.001, 0.004, 0.015, 0.002, 0.008, 0.0005])
    four = _with_tau(gains[None], taus6)
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:300])
    numpy_itae = rollout_mujoco.evaluate(short, four, native_loop=False)
    native_itae = rollout_mujoco.evaluate(short, four, native_loop=True)
    np.testing.assert_allclose(native_itae, numpy_itae, rtol=1e-9, atol=0)
    plain = rollout_mujoco.evaluate(short, gains[None], native_loop=True)
    assert not np.allclose(plain, native_itae, rtol=1e-6)


def test_mjx_equals_the_c_engine_with_distinct_per_joint_tau(cycle_task):
    """MJX reads the Tf column as the C engine does: ITAE to 1e-3 relative over 150 steps with
    a distinct Tf per group (two sets, one compile)."""
    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:150])
    four = np.stack([_with_tau(BASE, TAUS), _with_tau(2.0 * BASE, TAUS[::-1])])
    c_itae = rollout_mujoco.evaluate(short, four)
    mjx_itae = rollout_mjx.evaluate(short, four)
    np.testing.assert_allclose(mjx_itae, c_itae, rtol=1e-3)
    assert not np.allclose(c_itae[0], rollout_mujoco.evaluate(short, BASE[None])[0], rtol=1e-4)
