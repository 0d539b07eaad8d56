"""What the benchmark times and how: gain sets that track the gait, spread so particles differ,
and the median of repeated calls (alone, or interleaved so two calls see the same spells)."""

from __future__ import annotations

import statistics
import time

import numpy as np

# Gains that track the gait (Z-N-like magnitudes), spread so particles differ.
BASE_GAINS = np.array([[110.0, 260.0, 11.0], [85.0, 360.0, 5.0], [30.0, 280.0, 0.8]])


def particle_gains(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return BASE_GAINS[None] * rng.uniform(0.5, 1.5, size=(n, 3, 3))


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved_medians(calls, repeats: int) -> list[float]:
    """Median wall time of each call, timed in turn (a, b, a, b, ...): on a machine whose speed
    wanders (other work on its cores) both see the same spells, so their ratio holds."""
    times = [[] for _ in calls]
    for _ in range(repeats):
        for call, record in zip(calls, times, strict=True):
            start = time.perf_counter()
            call()
            record.append(time.perf_counter() - start)
    return [statistics.median(t) for t in times]
