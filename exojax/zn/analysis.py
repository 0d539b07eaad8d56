"""Ziegler-Nichols analysis: whether a trace's oscillation decays, the search for Ku and Tu.

Ziegler, J. G. and Nichols, N. B. (1942), "Optimum settings for automatic controllers",
Trans. ASME 64, 759-768: with integral and derivative action off, raise the proportional gain
until the loop oscillates without decaying; that gain is Ku, the oscillation's period is Tu,
and a table turns them into PID gains. As in the paper's Algorithm 1, Kp climbs a ladder of
fixed steps after a small step in the reference, a batch of rungs side by side; k-section then
narrows the bracket [last decaying, first sustained] to a stated relative precision.

The search sees only `simulate(kps (n,)) -> traces (n, [c,] T)`, so it does not depend on the
model. It is written once, as a generator (`gain_search`: it yields each call's gains and is
sent their traces); `ultimate_gain` drives one search through `simulate`, and
`exojax.zn.search.run_zn_many` drives many in lockstep.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import NamedTuple

import numpy as np

from exojax.control.rig import Simulate, ZNConfig, ZNError
from exojax.core import gainset


class Oscillation(NamedTuple):
    sustained: np.ndarray  # (...,) bool
    ratio: np.ndarray  # (...,) fitted amplitude ratio over one period; 0 without oscillation
    period: np.ndarray  # (...,) s, mean time between successive peaks; nan without two


def analyse(
    y: np.ndarray,
    dt: float,
    decay_ratio: float = 0.998,
    settle: float = 0.25,
    floor: float = 1e-3,
) -> Oscillation:
    """Whether the oscillation in each trace decays, and its period.

    Extrema are where the slope changes sign (a flat stretch, as in a clipped trace, keeps the
    sign before it). A half-cycle's amplitude is the rise or fall between successive extrema,
    which needs no estimate of the offset and cancels a slow trend over a cycle. A line fitted
    to log(amplitude) against time gives the ratio over one period. Half-cycles under `floor`
    times the whole trace's range are numerical ripple; with fewer than three others left (no
    oscillation) the trace decays. A trace that is not finite has diverged: sustained.

    Args:
        y: (..., T) responses.
        dt: sample period, s.
        decay_ratio: ratio over one period below which an oscillation decays.
        settle: fraction of the trace, from its start, left out.
        floor: relative amplitude below which a half-cycle is ignored.

    Returns:
        Oscillation, each field (...,).
    """
    y = np.asarray(y, dtype=float)
    finite = np.isfinite(y).all(axis=-1)
    y = np.where(finite[..., None], y, 0.0)
    scale = np.ptp(y, axis=-1, keepdims=True)
    y = y[..., int(settle * y.shape[-1]) :]
    n = y.shape[-1]
    t = np.arange(n) * dt
    sign = np.sign(np.diff(y, axis=-1))
    before = np.maximum.accumulate(np.where(sign != 0, np.arange(n - 1), 0), axis=-1)
    sign = np.take_along_axis(sign, before, axis=-1)
    turn = np.zeros(y.shape, dtype=bool)
    turn[..., 1:-1] = sign[..., :-1] * sign[..., 1:] < 0
    last = np.maximum.accumulate(np.where(turn, np.arange(n), -1), axis=-1)
    prev = np.concatenate([np.full(y.shape[:-1] + (1,), -1), last[..., :-1]], axis=-1)
    y_prev = np.take_along_axis(y, np.maximum(prev, 0), axis=-1)
    valid = turn & (prev >= 0) & (np.abs(y - y_prev) > floor * scale)
    count = valid.sum(axis=-1)
    # Least squares of log(amplitude) on t over the valid half-cycles.
    w = valid / np.maximum(count, 1)[..., None]
    log_amp = np.log(np.where(valid, np.abs(y - y_prev), 1.0))
    tc = t - (w * t).sum(axis=-1, keepdims=True)
    slope = (w * tc * log_amp).sum(axis=-1) / np.maximum((w * tc**2).sum(axis=-1), 1e-300)
    peaks = valid & (y > y_prev)
    n_peaks = peaks.sum(axis=-1)
    first = np.argmax(peaks, axis=-1)
    final = n - 1 - np.argmax(peaks[..., ::-1], axis=-1)
    period = np.where(n_peaks >= 2, (final - first) * dt / np.maximum(n_peaks - 1, 1), np.nan)
    oscillates = (count >= 3) & (n_peaks >= 2)
    ratio = np.where(oscillates, np.exp(slope * np.nan_to_num(period)), 0.0)
    return Oscillation(sustained=(ratio >= decay_ratio) | ~finite, ratio=ratio, period=period)


# A search as a generator: it yields the gains of its next call, (n,), is sent their traces,
# (n, T) or (n, c, T), and returns (ku, tu). `ultimate_gain` drives one through `simulate`;
# `run_zn_many` drives many in lockstep, every search's call of a round in one engine call.
Search = Generator[np.ndarray, np.ndarray, tuple[float, float]]


def gain_search(dt: float, kp_start: float, kp_step: float, config: ZNConfig) -> Search:
    """The search of `ultimate_gain`, one call's gains at a time: see there.

    Yields:
        kps (n,): the gains of the next call; send their traces back.

    Returns:
        (ku, tu), as `ultimate_gain`.

    Raises:
        ZNError: as `ultimate_gain`.
    """

    def verdict(kps, traces):
        traces = np.asarray(traces)
        osc = analyse(
            traces.reshape(len(kps), -1, traces.shape[-1]), dt, config.decay_ratio, config.settle
        )
        hit = osc.sustained.any(axis=-1)
        i = int(np.argmax(hit))
        # The period of the least damped channel: the mode that went unstable.
        return hit, i, osc.period[i, np.argmax(osc.ratio[i])]

    n, lo, hi, tu, rung = config.candidates, 0.0, None, None, 0
    while hi is None or hi - lo > config.precision * hi:
        if hi is not None:  # k-section of the bracket
            kps = np.linspace(lo, hi, n + 2)[1:-1]
        elif rung < config.max_rungs:  # the next rungs of the ladder
            kps = kp_start + kp_step * np.arange(rung, min(rung + n, config.max_rungs))
            rung += n
        else:
            raise ZNError(
                f"no sustained oscillation up to Kp = {lo:g}: "
                "raise zn.max_rungs, zn.rung or zn.kp_step"
            )
        hit, i, period = verdict(kps, (yield kps))
        if hit.any():
            lo, hi, tu = (kps[i - 1] if i else lo), kps[i], period
        else:
            lo = kps[-1]
    if not np.isfinite(tu):  # the bracket closed on a simulation that blew up: no period
        raise ZNError(f"the P loop at Kp = {hi:g} diverged before its period could be measured")
    return float(hi), float(tu)


def ultimate_gain(
    simulate: Simulate, dt: float, kp_start: float, kp_step: float, config: ZNConfig
) -> tuple[float, float]:
    """Ku and Tu of a P loop: the paper's Algorithm 1, then k-section of the bracket.

    Args:
        simulate: kps (n,) -> responses (n, T), or (n, c, T) for c channels (modes) of which
            any one sustaining counts.
        dt: the responses' sample period, s.
        kp_start: the ladder's first gain.
        kp_step: the ladder's fixed step.
        config: candidates per call, ladder length, precision, decay criterion.

    Returns:
        (ku, tu): the lowest gain seen to sustain oscillation, within `precision` of the
        highest seen to decay, and the period there, s.

    Raises:
        ZNError: no rung up to the ladder's maximum sustains oscillation.
    """
    search = gain_search(dt, kp_start, kp_step, config)
    kps = next(search)
    while True:
        try:
            kps = search.send(simulate(kps))
        except StopIteration as done:
            return done.value


def zn_gains(ku: float, tu: float) -> tuple[float, float, float]:
    """Ziegler and Nichols' classic PID row: Kp = 0.6 Ku, Ki = 1.2 Ku/Tu, Kd = 0.075 Ku Tu."""
    return 0.6 * ku, 1.2 * ku / tu, 0.075 * ku * tu


def zn_array(result: dict) -> np.ndarray:
    """run_zn's result as gains (3, 3): hip, knee, ankle x Kp, Ki, Kd."""
    return gainset.from_table(result, where="zn").values
