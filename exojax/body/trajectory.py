"""Reference gait for the six joints: one walking cycle, interpolated and time-scaled.

A cycle is a table of sagittal joint angles at phases of the gait cycle (0 = left heel strike,
1 = the next one): the built-in normative cycle (`exojax/models/normative_gait.csv`, normal
walking from published data; its source is in `models/README.md`) or a user's own file
(`exojax.body.gait_file`). Between the tabulated phases the angles follow a periodic cubic spline
(`scipy.interpolate.CubicSpline(bc_type="periodic")`), so value, slope and curvature are
continuous, across the cycle's end too. The cycle is time-scaled to `GaitConfig.period`. The
right leg is the left half a cycle behind unless the cycle gives its own angles.

This module is pure: it takes arrays, never reads files.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.interpolate import CubicSpline


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Which walking cycle, how fast, and the horizon."""

    period: float = 2.0  # s per cycle: slow gait on parallel bars
    cycles: float = 4.0  # horizon = cycles * period
    file: str = ""  # a gait CSV (exojax.body.gait_file); "" = the built-in normative cycle
    # Plausibility checks of the cycle (`exojax.body.gait_file.plausibility`), each refusing a
    # parseable but implausible file in one line that names the key turning it off. `check =
    # false` turns all four off; each narrower key one of them:
    check: bool = True
    check_units: bool = True  # angles that look like radians (every joint swings < 5 "deg")
    check_coverage: bool = True  # a gap between rows of more than a tenth of the cycle
    check_walking: bool = True  # an angle far outside normal walking's (WALKING_RANGE_DEG)
    # a `time` column whose cycle differs from `period` by more than 10 %
    check_period: bool = True
    # Close the cycle on the subject's built-in model (`exojax.body.gait_closure`): the least
    # change to its angles (within 5 deg) that gives heel strike, a flat stance foot without
    # slip, toe-off and a swing foot `clearance` (m) above the floor in mid-swing.
    close: bool = False
    clearance: float = 0.02

    @property
    def duration(self) -> float:
        return self.period * self.cycles


def default_gait_config() -> GaitConfig:
    return GaitConfig()


@dataclasses.dataclass(frozen=True, eq=False)
class GaitCycle:
    """One walking cycle, tabulated.

    Attributes:
        phase: (N,) increasing, within [0, 1); 0 is the left heel strike.
        left: (N, 3) rad, hip knee ankle of the left leg at those phases (flexion and
            dorsiflexion positive).
        right: (N, 3) rad, the right leg at the same instants; None: the left leg's angles half
            a cycle later (a symmetric gait).
        recorded_period: s, the cycle's length as a file's `time` column recorded it (the cycle
            is still played at `GaitConfig.period`); None where the file gives phases.
    """

    phase: np.ndarray
    left: np.ndarray
    right: np.ndarray | None = None
    recorded_period: float | None = None  # s: a `time` column's own cycle length; None by phase

    @property
    def symmetric(self) -> bool:
        """Whether the right leg plays the left's angles half a cycle later (no right columns)."""
        return self.right is None


def _periodic_spline(phase: np.ndarray, values: np.ndarray) -> CubicSpline:
    """The periodic cubic spline through (phase, values) over one cycle of length 1."""
    knots = np.append(phase, phase[0] + 1.0)
    closed = np.concatenate([values, values[:1]], axis=0)
    return CubicSpline(knots, closed, axis=0, bc_type="periodic")


def cycle_angles(phase: np.ndarray, cycle: GaitCycle, nu: int = 0) -> np.ndarray:
    """Both legs' angles (rad) at gait phases: (len(phase), 6), hip_l knee_l ankle_l hip_r ...

    Args:
        phase: (T,) phases of the cycle, any real values (taken modulo 1).
        cycle: the tabulated cycle.
        nu: the derivative's order in phase (0: the angles; 1: rad per cycle, the spline's own
            derivative, exact: no finite difference).
    """
    phase = np.asarray(phase, dtype=float)
    start = cycle.phase[0]

    def wrap(p):
        # Into the spline's own interval [start, start + 1).
        return start + np.mod(p - start, 1.0)

    if cycle.right is None:
        leg = _periodic_spline(cycle.phase, cycle.left)
        return np.concatenate([leg(wrap(phase), nu), leg(wrap(phase - 0.5), nu)], axis=-1)
    both = _periodic_spline(cycle.phase, np.concatenate([cycle.left, cycle.right], axis=-1))
    return both(wrap(phase), nu)


def reference(t: np.ndarray, cycle: GaitCycle, period: float) -> np.ndarray:
    """Joint references (rad) at times t (s): (len(t), 6), in `exojax.JOINT_NAMES` order.

    The left leg strikes the heel at t = 0, and the cycle repeats every `period` seconds.
    """
    return cycle_angles(np.asarray(t, dtype=float) / period, cycle)


def velocity(t: np.ndarray, cycle: GaitCycle, period: float) -> np.ndarray:
    """The references' velocities (rad/s) at times t (s): (len(t), 6), d `reference` / dt, the
    spline's derivative in phase over the period."""
    return cycle_angles(np.asarray(t, dtype=float) / period, cycle, nu=1) / period


def horizon_steps(gait: GaitConfig, dt: float) -> int:
    return int(math.floor(gait.duration / dt + 0.5))


def reference_table(
    gait: GaitConfig, cycle: GaitCycle, dt: float, steps: int | None = None
) -> np.ndarray:
    """The reference sampled at every control step t_k = k dt: (steps, 6) rad."""
    steps = horizon_steps(gait, dt) if steps is None else steps
    return reference(np.arange(steps) * dt, cycle, gait.period)


def velocity_table(
    gait: GaitConfig, cycle: GaitCycle, dt: float, steps: int | None = None
) -> np.ndarray:
    """The reference's velocity at the samples of `reference_table`: (steps, 6) rad/s."""
    steps = horizon_steps(gait, dt) if steps is None else steps
    return velocity(np.arange(steps) * dt, cycle, gait.period)
