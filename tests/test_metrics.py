"""Tests of the tracking metrics (exojax.metrics): ITAE and the Table 5 figures as known answers
on synthetic traces."""

import numpy as np
import pytest

from exojax.core import metrics
from exojax.core.joints import JOINT_KINDS


@pytest.mark.parametrize(("duration", "samples"), [(1.0, 2), (3.0, 301), (8.0, 4001)])
def test_itae_of_a_unit_error_is_half_t_squared(duration, samples):
    """ITAE of e(t) = 1 on [0, T] is T^2 / 2, exactly: the trapezoid integrates t exactly."""
    t = np.linspace(0.0, duration, samples)
    itae = metrics.itae(t, np.ones((samples, 2)))
    np.testing.assert_allclose(itae, duration**2 / 2, rtol=1e-12)


def test_itae_uses_absolute_error_and_is_per_column():
    """ITAE weighs |e|: e = -c gives c T^2 / 2, column by column."""
    t = np.linspace(0.0, 2.0, 201)
    error = np.tile([-0.5, 0.25, 0.0], (201, 1))
    np.testing.assert_allclose(metrics.itae(t, error), [1.0, 0.5, 0.0], rtol=1e-12, atol=0)


def test_itae_of_a_ramp_error_converges_to_t_cubed_over_three():
    """ITAE of e = t on [0, T] is T^3 / 3 plus the trapezoid's known error T dt^2 / 6."""
    duration = 2.0
    for samples in (201, 2001):
        t = np.linspace(0.0, duration, samples)
        dt = t[1] - t[0]
        itae = metrics.itae(t, t[:, None])[0]
        # Trapezoid on f = t^2: exact integral + (T / 12) dt^2 f'' with f'' = 2.
        np.testing.assert_allclose(itae, duration**3 / 3 + duration * dt**2 / 6, rtol=1e-12)


def test_itae_increments_sum_to_itae():
    """The rollouts' step-by-step trapezoids add up to metrics.itae over the same samples."""
    rng = np.random.default_rng(0)
    dt = 0.002
    t = np.arange(500) * dt
    error = rng.normal(size=(500, 6))
    total = np.zeros(6)
    for k in range(1, 500):
        total += metrics.itae_increment(t[k - 1], np.abs(error[k - 1]), t[k], np.abs(error[k]), dt)
    np.testing.assert_allclose(total, metrics.itae(t, error), rtol=1e-12)


def test_per_kind_sums_left_and_right():
    """per_kind adds the left and right joint of each kind: (..., 6) -> (..., 3)."""
    values = np.arange(12.0).reshape(2, 6)
    np.testing.assert_array_equal(metrics.per_kind(values), [[3, 5, 7], [15, 17, 19]])


def _synthetic_trace(samples=1001, dt=0.002):
    """A reference, a trace offset by known constants (left c, right 2c per kind), and torques."""
    t = np.arange(samples) * dt
    phase = 2 * np.pi * t / t[-1]
    qref = np.stack([0.3 * np.sin(phase + j) for j in range(6)], axis=-1)
    c = np.radians([1.0, 2.0, 0.5])  # per kind, rad
    offset = np.concatenate([c, -2 * c])
    q = qref - offset  # error = qref - q = offset
    amplitude = np.array([50.0, 40.0, 20.0, 50.0, 40.0, 20.0])
    # Whole periods over the samples without the last, so the RMS is amplitude / sqrt(2).
    tau = amplitude * np.sin(2 * np.pi * np.arange(samples) / (samples - 1) * 5)[:, None]
    return t, qref, q, tau, c


def test_trace_metrics_on_a_synthetic_trace():
    """max, mean and RMS |e| (deg), R^2, ITAE and torques equal their closed forms."""
    t, qref, q, tau, c = _synthetic_trace()
    out = metrics.trace_metrics(t, qref, q, tau)
    deg = np.degrees(c)  # left |e| = deg, right |e| = 2 deg, pooled
    duration = t[-1]
    for i, kind in enumerate(JOINT_KINDS):
        assert out["max_error_deg"][kind] == pytest.approx(2 * deg[i], rel=1e-12)
        assert out["mean_error_deg"][kind] == pytest.approx(1.5 * deg[i], rel=1e-12)
        assert out["rmse_deg"][kind] == pytest.approx(np.sqrt(2.5) * deg[i], rel=1e-12)
        # Left c, right 2c: ITAE = 3 c T^2 / 2.
        assert out["itae"][kind] == pytest.approx(3 * c[i] * duration**2 / 2, rel=1e-12)
        # R^2 = 1 - mean squared residual / variance of the pooled reference.
        pooled_ref = np.concatenate([qref[:, i], qref[:, i + 3]])
        r2 = 1 - (c[i] ** 2 + 4 * c[i] ** 2) / 2 / pooled_ref.var()
        assert out["r2"][kind] == pytest.approx(r2, rel=1e-12)
        amplitude = tau[:, i].max()
        assert out["peak_torque_nm"][kind] == pytest.approx(amplitude, rel=1e-12)
        assert out["rms_torque_nm"][kind] == pytest.approx(amplitude / np.sqrt(2), rel=2e-3)
    assert set(out) == {
        "max_error_deg",
        "mean_error_deg",
        "rmse_deg",
        "r2",
        "itae",
        "iae",
        "peak_torque_nm",
        "rms_torque_nm",
    }
    assert all(isinstance(v, float) for m in out.values() for v in m.values())


def test_trace_metrics_of_a_perfect_track():
    """Tracking the reference exactly gives zero errors, ITAE and IAE, and R^2 = 1."""
    t, qref, _, tau, _ = _synthetic_trace()
    out = metrics.trace_metrics(t, qref, qref.copy(), tau)
    for kind in JOINT_KINDS:
        assert out["r2"][kind] == 1.0
        for name in ("max_error_deg", "mean_error_deg", "rmse_deg", "itae", "iae"):
            assert out[name][kind] == 0.0


def test_iae_of_a_unit_error_is_t():
    """IAE of e(t) = 1 on [0, T] is T, on the same samples and quadrature as ITAE's T^2 / 2."""
    t = np.arange(1001) * 0.002  # [0, 2 s]
    qref = np.tile(np.sin(t)[:, None], (1, 6))
    q = qref - 1.0
    out = metrics.trace_metrics(t, qref, q, np.zeros((1001, 6)))
    assert out["itae"]["hip"] == pytest.approx(2 * 2.0**2 / 2, rel=1e-12)  # both legs
    assert out["iae"]["hip"] == pytest.approx(2 * 2.0, rel=1e-12)


def test_iae_sums_left_and_right_absolute_errors():
    """IAE per kind is the sum over legs of the trapezoid of |e| over [0, t_end]."""
    t, qref, q, tau, c = _synthetic_trace()
    out = metrics.trace_metrics(t, qref, q, tau)
    for i, kind in enumerate(JOINT_KINDS):
        assert out["iae"][kind] == pytest.approx(3 * c[i] * t[-1], rel=1e-12)


def test_ankle_point_error_summary():
    """With point errors given, trace_metrics reports their max and mean in metres."""
    t, qref, q, tau, _ = _synthetic_trace(samples=5)
    point = np.array([[0.0, 0.01], [0.02, 0.0], [0.0, 0.0], [0.01, 0.01], [0.0, 0.03]])
    out = metrics.trace_metrics(t, qref, q, tau, point_error=point)
    assert out["ankle_point_error_m"] == pytest.approx({"max": 0.03, "mean": 0.008})
