"""A gain schedule: log-gains as a linear function of a few features of the patient.

Every gain g (Kp, Ki, Kd of each group) is modelled apart on the training patients' own tuned
gains: log g = c_0 + c_1 log h + c_2 log m + c_3 log T over the features (h height, m mass, T
gait period). Log-gains keep every prediction positive and make the fit one of power laws (g
proportional to h^c1 m^c2 T^c3), the form scaling arguments give for gains of limbs whose
inertia grows with mass and length.

A single tune's optimum is noisy (ITAE is flat along some gains, so a short swarm's answer wanders
along them), and a full power law through a handful of such optima fits the noise. So each gain
chooses, by leave-one-out cross-validation over the training patients, among nested models: the
intercept alone (the geometric mean of the patients' gains), the intercept and each single
feature, and every feature (`candidates`, `choose`: the one-standard-error rule). A chosen term
is kept only where the whole procedure, choosing and fitting with each patient left out of both
(`selection_errors`), beats the geometric mean's own LOO error: on six patients the chosen
model's LOO error is optimistic, having won on those very errors. Subset selection rather than
ridge: it yields the geometric mean exactly when no feature earns its place, recovers an exact
power law exactly, and says in schedule.json which features each gain uses. Outside the
training patients' range each feature is clamped to the range's edge (`predict`) rather than
the power law extrapolated; `outside` names such a patient's values in one line (the caller
warns).

schedule.json holds the features, the coefficients (zero where a gain does not use a feature),
each gain's chosen features and LOO RMS (log units), the whole procedure's LOO RMS, every
candidate's LOO RMS, the residuals and
the fit range. Files written before the selection (no `selected`, no `beyond_fit_range`) still
read and predict as they did, extrapolating.

Pure: `from_json` checks a parsed schedule.json; nothing here reads or writes a file.
"""

from __future__ import annotations

import json
import math

import numpy as np

from exojax.core import gainset
from exojax.core.joints import GAIN_NAMES

FEATURE_OF = {"log_height": "height", "log_mass": "mass", "log_period": "period"}
# Leave-one-out mean squared errors (log units squared) closer than this are round-off apart: an
# exact power law fits to about 1e-14 by every model that contains it.
ROUND_OFF_MSE = 1e-18
# A gain the swarm left at its bound of 0 enters the log fit at this floor, not as -inf.
GAIN_FLOOR = 1e-9


class ScheduleError(ValueError):
    """A schedule that cannot be fitted or read; one line for the user."""


def design(features, height, mass, period) -> np.ndarray:
    """The fit's design matrix (n, 1 + F): the intercept, then each feature."""
    values = {"height": height, "mass": mass, "period": period}
    columns = [np.ones_like(np.asarray(height, float))]
    columns += [np.log(np.asarray(values[FEATURE_OF[f]], float)) for f in features]
    return np.stack(columns, axis=-1)


def candidates(features) -> list[tuple[str, ...]]:
    """The nested models each gain chooses among, simplest first: the intercept alone (the
    training patients' geometric mean), the intercept and each single feature, then every
    feature (the full power law)."""
    features = tuple(features)
    singles = [(f,) for f in features]
    return [(), *singles, *([features] if len(features) > 1 else [])]


def loo_errors(x: np.ndarray, y: np.ndarray) -> np.ndarray | None:
    """Each patient's leave-one-out error (n,): y_i minus the least-squares fit on the others,
    or None where the others cannot determine the model (fewer than its coefficients)."""
    n, coefficients = x.shape
    if n - 1 < coefficients:
        return None
    errors = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        beta, *_ = np.linalg.lstsq(x[keep], y[keep], rcond=None)
        errors[i] = y[i] - x[i] @ beta
    return errors


def choose(scores: list[np.ndarray | None]) -> int:
    """The candidate (index into `candidates`' order) the one-standard-error rule picks: the
    simplest whose leave-one-out mean squared error lies within one standard error of the
    lowest (Breiman et al. 1984, Classification and Regression Trees; Hastie, Tibshirani &
    Friedman 2009, The Elements of Statistical Learning, sec. 7.10). With six patients the LOO
    errors are noisy themselves: on gains of noise alone the plain minimum gives about half of
    them a feature, this rule a quarter (docs/cohort.md). Candidates come simplest first, so the
    earliest within the bound wins."""
    mse = [np.inf if e is None else float(np.mean(e**2)) for e in scores]
    best = int(np.argmin(mse))
    if not np.isfinite(mse[best]):
        return 0
    errors = scores[best] ** 2
    se = float(np.std(errors, ddof=1)) / math.sqrt(len(errors))
    bound = mse[best] + max(se, ROUND_OFF_MSE)
    return next(i for i, m in enumerate(mse) if m <= bound)


def selection_errors(x: np.ndarray, y: np.ndarray, columns) -> np.ndarray:
    """Each patient's error (n,) when the whole procedure, the choice among `columns` included,
    runs without it: the honest estimate of the error on a new patient within the range (the
    chosen model's own LOO error is optimistic, since it won on those very errors)."""
    n = len(y)
    errors = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        c = columns[choose([loo_errors(x[keep][:, c], y[keep]) for c in columns])]
        beta, *_ = np.linalg.lstsq(x[keep][:, c], y[keep], rcond=None)
        errors[i] = y[i] - x[i, c] @ beta
    return errors


def fit(features, height, mass, period, gains, default_period: float) -> dict:
    """The schedule of gains (n, K, 3) over n patients; schedule.json's content.

    Each gain chooses its model among `candidates(features)` by leave-one-out cross-validation
    over the patients (`choose`), falls back to the geometric mean where the whole procedure's
    own LOO error (`selection_errors`) does not beat the mean's, and the model is refitted on
    them all. The coefficients
    keep the shape (1 + F, K, 3) of the full model, with 0 for the features a gain does not
    use, so that a reader of the full model predicts the same gains.

    Raises:
        ScheduleError: fewer patients than the full model's coefficients.
    """
    gains = np.asarray(gains, float)
    features = list(features)
    x = design(features, height, mass, period)
    n, coefficients = x.shape
    if n < coefficients:
        raise ScheduleError(
            f"a schedule on {', '.join(['1', *features])} needs at least {coefficients} training "
            f"patients, got {n}: add patients or drop cohort.schedule_features"
        )
    groups = gains.shape[1]
    y = np.log(np.maximum(gains.reshape(n, -1), GAIN_FLOOR))
    models = candidates(features)
    columns = [[0, *(1 + features.index(f) for f in model)] for model in models]
    beta = np.zeros((coefficients, y.shape[1]))
    residual = np.zeros_like(y)
    chosen, loo_rms, by_candidate = [], np.zeros(y.shape[1]), []
    selection_rms = np.zeros(y.shape[1])
    for j in range(y.shape[1]):
        scores = [loo_errors(x[:, c], y[:, j]) for c in columns]
        pick = choose(scores)
        # The whole procedure judged without each patient in turn (nan: too few to leave one
        # out). A feature is kept only where that honest error beats the geometric mean's own
        # LOO error: a term that won by chance on six patients rarely survives this.
        honest = selection_errors(x, y[:, j], columns) if n > 1 else np.full(n, np.nan)
        selection_rms[j] = math.sqrt(np.mean(honest**2))
        mean_rms = np.inf if scores[0] is None else math.sqrt(np.mean(scores[0] ** 2))
        if pick != 0 and not selection_rms[j] < mean_rms:
            pick = 0
        c = columns[pick]
        beta[c, j], *_ = np.linalg.lstsq(x[:, c], y[:, j], rcond=None)
        residual[:, j] = y[:, j] - x[:, c] @ beta[c, j]
        chosen.append(list(models[pick]))
        # Undetermined only where no candidate could be judged (a single patient).
        loo_rms[j] = np.nan if scores[pick] is None else math.sqrt(np.mean(scores[pick] ** 2))
        by_candidate.append(
            [None if e is None else math.sqrt(float(np.mean(e**2))) for e in scores]
        )
    values = {"height": height, "mass": mass, "period": period}
    return {
        "model": (
            "log gain = coefficients . [1, features]; each gain's features chosen by "
            "leave-one-out cross-validation (one-standard-error rule) among candidates, "
            "kept where the whole procedure's LOO error beats the geometric mean's, then "
            "fitted by least squares; features clamped to fit_range"
        ),
        "features": features,
        "groups": list(gainset.group_names(groups)),
        "gains": list(GAIN_NAMES),
        # (1 + F, K, 3): coefficients[i][k][g] multiplies feature i (0: the intercept).
        "coefficients": beta.reshape(coefficients, groups, 3).tolist(),
        "residual_rms_log": np.sqrt((residual**2).mean(axis=0)).reshape(groups, 3).tolist(),
        # (K, 3): the features each gain's chosen model uses ([] is the geometric mean).
        "selected": [chosen[k * 3 : (k + 1) * 3] for k in range(groups)],
        "loo_rms_log": [[_finite_or_none(v) for v in row] for row in loo_rms.reshape(groups, 3)],
        # (K, 3): the LOO RMS of choosing and fitting together, each patient left out of both.
        "selection_loo_rms_log": [
            [_finite_or_none(v) for v in row] for row in selection_rms.reshape(groups, 3)
        ],
        "candidates": [list(m) for m in models],
        # (K, 3, candidates): each candidate's LOO RMS (None: too few patients to judge it).
        "candidates_loo_rms_log": [by_candidate[k * 3 : (k + 1) * 3] for k in range(groups)],
        "beyond_fit_range": "clamp",
        "patients": n,
        "fit_range": {name: [float(np.min(v)), float(np.max(v))] for name, v in values.items()},
        "default_period": default_period,
    }


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def clamps(schedule: dict) -> bool:
    """Whether the schedule predicts outside its fit range at the range's edge: every schedule
    fitted since `beyond_fit_range` was recorded; an older one extrapolates its power law, as
    it did when its gains were reported."""
    return schedule.get("beyond_fit_range") == "clamp"


def predict(schedule: dict, height: float, mass: float, period: float | None = None) -> np.ndarray:
    """Gains (K, 3) for one patient; `period` None takes the schedule's default.

    Outside the fit range a clamping schedule (`clamps`) takes each feature at the range's
    nearer edge: a power law fitted to a handful of patients is not evidence of how gains go
    beyond them, and its extrapolation grows without bound (a coefficient of -19 on log height
    is a factor of 2 for 4 % of height).

    Raises:
        ScheduleError: gains that overflow (coefficients too large for exp).
    """
    period = schedule["default_period"] if period is None else period
    values = {"height": height, "mass": mass, "period": period}
    if clamps(schedule):
        values = {
            name: float(np.clip(v, *schedule["fit_range"][name])) for name, v in values.items()
        }
    x = design(schedule["features"], values["height"], values["mass"], values["period"])
    beta = np.asarray(schedule["coefficients"], float)
    with np.errstate(over="ignore", invalid="ignore"):  # refused below, not warned about
        gains = np.exp(np.einsum("f,fkg->kg", x, beta))
    if not np.all(np.isfinite(gains)):
        raise ScheduleError(
            "the schedule gives non-finite gains for this patient (its coefficients are too "
            "large for exp)"
        )
    return gains


def outside(schedule: dict, height: float, mass: float, period: float | None = None) -> str | None:
    """Which of the patient's values lie outside the fit range, in one line; None if none do.

    Every feature the schedule was offered counts, even one no gain's model chose: the training
    patients are the only evidence that the chosen model holds, and they did not reach there.
    """
    period = schedule["default_period"] if period is None else period
    values = {"height": height, "mass": mass, "period": period}
    used = {FEATURE_OF[f] for f in schedule["features"]}
    out = [
        f"{name} {values[name]:g} outside {lo:g}-{hi:g}"
        for name, (lo, hi) in schedule["fit_range"].items()
        if name in used and not lo <= values[name] <= hi
    ]
    if not out:
        return None
    if clamps(schedule):
        return "outside the fit range: " + ", ".join(out) + " (predicted at the range's edge)"
    return "extrapolating: " + ", ".join(out) + " (the fit's range)"


def _names_features(selected, groups: int, features) -> bool:
    """Whether `selected` is (groups, 3) lists of some of `features`."""
    rows = isinstance(selected, list) and len(selected) == groups
    if not rows or any(not isinstance(r, list) or len(r) != 3 for r in selected):
        return False
    return all(
        isinstance(c, list) and all(isinstance(f, str) and f in features for f in c)
        for r in selected
        for c in r
    )


def _is_number(value) -> bool:
    """A JSON number: an int or a float, not a bool (which Python counts as an int)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def _numbers(value) -> bool:
    """Whether `value` is nested lists whose leaves are all numbers (`_is_number`)."""
    if isinstance(value, list):
        return all(_numbers(v) for v in value)
    return _is_number(value)


def _check_features(features) -> None:
    if not isinstance(features, list) or not all(isinstance(f, str) for f in features):
        raise ScheduleError("schedule features must be a list of names")
    unknown = [f for f in features if f not in FEATURE_OF]
    if unknown:
        raise ScheduleError(
            f"unknown schedule feature {unknown[0]!r} (known: {', '.join(FEATURE_OF)})"
        )
    if len(set(features)) != len(features):
        raise ScheduleError("schedule features must not repeat a name")


def _coefficients(raw, features) -> np.ndarray:
    """The coefficients as an array (1 + F, K, 3), checked."""
    shape = f"(1 + {len(features)} features) x (3 or 6 groups) x 3"
    value = raw["coefficients"]
    if not isinstance(value, list) or not _numbers(value):
        raise ScheduleError(f"schedule coefficients must be a {shape} array of numbers")
    try:
        beta = np.asarray(value, float)
    except ValueError:  # nested lists of unequal lengths
        raise ScheduleError(f"schedule coefficients must be a {shape} array, not ragged") from None
    if beta.ndim != 3 or beta.shape[0] != 1 + len(features) or beta.shape[2] != 3:
        raise ScheduleError(f"schedule coefficients of shape {beta.shape} do not fit its features")
    if beta.shape[1] not in (3, 6) or not np.all(np.isfinite(beta)):
        raise ScheduleError("schedule coefficients must be finite, for 3 or 6 gain groups")
    return beta


def _check_fit_range(fit_range) -> None:
    names = tuple(FEATURE_OF.values())
    if not isinstance(fit_range, dict):
        raise ScheduleError(f"schedule fit_range must map {', '.join(names)} to [low, high]")
    for name in names:
        if name not in fit_range:
            raise ScheduleError(f"schedule fit_range lacks {name}")
    unknown = [k for k in fit_range if k not in names]
    if unknown:
        raise ScheduleError(f"schedule fit_range has unknown key {unknown[0]!r}")
    for name in names:
        bounds = fit_range[name]
        pair = isinstance(bounds, list) and len(bounds) == 2 and all(map(_is_number, bounds))
        # Positive: a clamped value's log enters the design matrix.
        if not pair or not all(math.isfinite(b) for b in bounds) or not 0 < bounds[0] <= bounds[1]:
            raise ScheduleError(
                f"schedule fit_range {name} must be [low, high] with 0 < low <= high, "
                f"got {json.dumps(bounds)}"
            )


def from_json(raw) -> dict:
    """A schedule read back from schedule.json's parsed content, checked: everything `predict`
    and `outside` use, so that a schedule that reads also predicts.

    Raises:
        ScheduleError: a missing key; features that are not distinct known names; coefficients
            that are not a finite (1 + features, 3 or 6 groups, 3) array of numbers; a fit_range
            without each of height, mass and period as [low, high], 0 < low <= high; a
            default_period that is not a positive number; `selected` naming other features;
            `beyond_fit_range` other than "clamp".
    """
    keys = ("features", "coefficients", "fit_range", "default_period")
    if not isinstance(raw, dict) or any(k not in raw for k in keys):
        raise ScheduleError(f"not a schedule: needs the keys {', '.join(keys)}")
    _check_features(raw["features"])
    beta = _coefficients(raw, raw["features"])
    _check_fit_range(raw["fit_range"])
    selected = raw.get("selected")
    if selected is not None and not _names_features(selected, beta.shape[1], raw["features"]):
        raise ScheduleError("schedule selected must name, per gain, some of its features")
    if raw.get("beyond_fit_range", "clamp") != "clamp":
        raise ScheduleError("schedule beyond_fit_range must be 'clamp'")
    period = raw["default_period"]
    if not _is_number(period) or not math.isfinite(period) or period <= 0:
        raise ScheduleError(
            f"schedule default_period must be a positive number, got {json.dumps(period)}"
        )
    return raw
