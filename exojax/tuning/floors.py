"""The margin floors of a batch of runs (`exojax.tuning.loop`): each scenario's floor or none,
the factor of a run's gain sets on its scenarios (over several, their worst, or their mean or
CVaR by `Run.floor_over`), and the fitness the swarms read, the rollouts' ITAE weighted by it.

A batch's floors are evaluated side by side (`margin_floor.factors`: each floor's eigenvalues on
a thread of the host's), a cohort's patients and a robust run's worlds alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from exojax.control import margin_floor
from exojax.core import risk
from exojax.tuning.state import Run


class Floors:
    """The scenarios' margin floors: the weighted ITAE of a run's gain sets on its scenarios."""

    def __init__(self, floors, backend: str):
        self.floors = None if floors is None or not any(floors) else list(floors)
        # MJX's float32 scores are weighed in float32 (on the host, as the fused MJX program of a
        # single tune did on the device); the C engine's float64 scores are weighed as such.
        self.fitness_dtype = np.float32 if backend == "mjx" else np.float64

    def holds(self, r: Run) -> bool:
        """Whether a floor holds run `r` (then on every one of its scenarios: `check`)."""
        return self.floors is not None and any(self.floors[s] for s in r.scenarios)

    def factors(self, r: Run, gains) -> np.ndarray | None:
        """(scenarios, n, K) each floor's factor of the sets `gains` (n, K, 3); None: no floor.
        A run of several scenarios takes, on each of them, their worst (largest) factor, or their
        factors' mean or CVaR (`Run.floor_over`)."""
        if self.floors is None:
            return None
        return self._held(r, gains, {s: self.floors[s].factor(gains) for s in self._floored(r)})

    def factors_of_runs(self, runs: Sequence[Run], gains: Sequence) -> list:
        """`factors` of every run's sets `gains[i]`, each floor's call one task of a pool of
        threads (NumPy's eigenvalues, most of a factor's time, run outside the GIL): a cohort's
        or a robust run's 256 floors a call each, where one thread took them in turn."""
        if self.floors is None:
            return [None] * len(runs)
        jobs = [(i, s) for i, r in enumerate(runs) for s in self._floored(r)]
        done = margin_floor.factors([(self.floors[s], gains[i]) for i, s in jobs])
        found: list = [{} for _ in runs]
        for (i, s), factor in zip(jobs, done, strict=True):
            found[i][s] = factor
        return [self._held(r, gains[i], found[i]) for i, r in enumerate(runs)]

    def _floored(self, r: Run) -> list[int]:
        """Run `r`'s scenarios that have a floor, each once."""
        return [s for s in dict.fromkeys(r.scenarios) if self.floors[s] is not None]

    @staticmethod
    def _held(r: Run, gains, found: dict) -> np.ndarray:
        """`factors`' answer from each floored scenario's factor `found` (1 on the others)."""
        each = np.stack(
            [
                found[s] if s in found else np.ones((len(gains), np.shape(gains)[1]))
                for s in r.scenarios
            ]
        )
        if len(r.scenarios) == 1:
            return each
        if r.floor_over == "max":
            return np.broadcast_to(each.max(axis=0), each.shape)
        return np.broadcast_to(risk.aggregate(each, r.floor_over, r.alpha), each.shape)

    @staticmethod
    def weighted(itae, factors) -> np.ndarray:
        """`itae` (scenarios, n, K) times the factors; unchanged (the same array) without."""
        return itae if factors is None else itae * factors

    def fitness(self, itae, factors) -> np.ndarray:
        """The swarms' input: the rollouts' ITAE weighted as the engine weighs them."""
        if factors is None:
            return itae
        dtype = self.fitness_dtype
        return (itae.astype(dtype) * factors.astype(dtype)).astype(np.float64)


def all_or_none(floors, r: Run) -> bool:
    """Whether every scenario of run `r` has a floor, or none has."""
    held = [floors[s] is not None for s in r.scenarios]
    return all(held) or not any(held)
