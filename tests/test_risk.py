"""The aggregates over patients: known answers for mean, max and CVaR."""

import numpy as np
import pytest

from exojax.core import risk


def test_cvar_known_answer():
    """CVaR_alpha is the mean of the worst alpha fraction, the boundary loss weighted by the
    fraction left: of 1..10, 0.1 gives 10, 0.25 gives (10 + 9 + 0.5 * 8) / 2.5 and 1 the mean."""
    losses = np.arange(1.0, 11.0)
    rng = np.random.default_rng(0)
    shuffled = rng.permutation(losses)
    assert risk.aggregate(shuffled, "cvar", 0.1) == pytest.approx(10.0)
    assert risk.aggregate(shuffled, "cvar", 0.25) == pytest.approx((10 + 9 + 0.5 * 8) / 2.5)
    assert risk.aggregate(shuffled, "cvar", 1.0) == pytest.approx(5.5)
    assert risk.aggregate(shuffled, "max") == 10.0
    assert risk.aggregate(shuffled, "mean") == pytest.approx(5.5)


def test_aggregates_over_an_axis_and_of_one_patient():
    """Aggregates reduce the patients' axis only, and over one patient return it exactly."""
    values = np.array([[1.0, 4.0], [3.0, 2.0]])  # (patients, groups)
    np.testing.assert_allclose(risk.aggregate(values, "max"), [3.0, 4.0])
    np.testing.assert_allclose(risk.aggregate(values, "cvar", 0.5), [3.0, 4.0])
    one = np.array([[0.1234567, 7.654321]])
    for how in risk.AGGREGATES:
        np.testing.assert_array_equal(risk.aggregate(one, how, 0.1), one[0])


def test_a_diverged_patient_is_not_hidden():
    """A +inf among the losses makes max and a CVaR whose tail holds it +inf, never NaN."""
    losses = np.array([1.0, np.inf, 2.0, 3.0])
    assert risk.aggregate(losses, "max") == np.inf
    assert risk.aggregate(losses, "cvar", 0.25) == np.inf
    assert risk.aggregate(np.array([1.0, 2.0, 3.0, np.inf]), "cvar", 0.1) == np.inf


def test_bad_alpha_and_aggregate_are_refused():
    with pytest.raises(ValueError, match="alpha"):
        risk.aggregate([1.0], "cvar", 0.0)
    with pytest.raises(ValueError, match="unknown aggregate"):
        risk.aggregate([1.0], "median")
