"""Gait files: one walking cycle as CSV, read and checked into a `trajectory.GaitCycle`.

The format (the built-in `models/normative_gait.csv` uses it too):

- Lines starting with `#` are comments; blank lines are skipped. The first other line is the
  header; column names are exact, in any order; unknown columns are refused.
- `phase` (fractions of the cycle, in [0, 1), 0 = left heel strike) or `time` (s). A time
  column's first row starts the cycle and its last row ends it (the last row closes the cycle,
  as below: a recording does not say where its cycle ends otherwise); the times are then
  rescaled to the cycle, and the cycle runs at `[gait] period` like every gait. Set `period`
  to the file's own cycle length to play it at the recorded pace.
- `hip`, `knee`, `ankle`: degrees, flexion and dorsiflexion positive, the left leg. Optional
  `hip_r`, `knee_r`, `ankle_r` (all three or none): the right leg at the same instants, for an
  asymmetric gait; without them the right leg is the left half a cycle behind.
- Phases increase strictly. A last row at phase 1 (or, with `time`, at the cycle's end) closes
  the cycle; it must repeat the first row within `CLOSURE_TOLERANCE_DEG` and is then dropped,
  so the spline through the rows is exactly periodic.
- At least `MIN_ROWS` rows in the cycle (the closing row not counted).

Every failed check is a `GaitError` of one line naming the file and the line or column.

Plausibility (`plausibility`, run wherever a `GaitConfig` comes with the file: a config's
`[gait] file`, and every task built from one): a file can parse and still describe no walking.
Each check below refuses in one line naming the check's `[gait]` key that turns it off (`check =
false` turns all of them off):

- `check_units`: every column swings less than `RADIAN_SPAN_DEG` over the cycle, while walking's
  hip and knee swing tens of degrees (about 40 and 60, the normative cycle's): angles in
  radians, read as degrees, would tune a standing reference.
- `check_coverage`: two neighbouring rows (the last and the first across the cycle's end
  included) further apart than `MAX_GAP` of the cycle: the spline would invent that part.
- `check_walking`: an angle outside `WALKING_RANGE_DEG`. An assumption, stated: normal walking's
  sagittal angles stay within about hip -20..+35, knee 0..+70, ankle -25..+15 deg (Winter,
  "Biomechanics and Motor Control of Human Movement", 4th ed. 2009; Perry and Burnfield, "Gait
  Analysis", 2nd ed. 2010); the bounds are those widened by 25-35 deg each way, so that only
  another sign convention, another zero or a wrong unit goes past them.
- `check_period`: a `time` column whose cycle is more than `MAX_PERIOD_MISMATCH` away from
  `[gait] period`, which would stretch (or squeeze) the recorded pace without a word.
"""

from __future__ import annotations

import csv
import functools
import math
import pathlib

import numpy as np

from exojax.body import trajectory
from exojax.core.joints import JOINT_NAMES

NORMATIVE_PATH = pathlib.Path(__file__).resolve().parents[1] / "models" / "normative_gait.csv"
CLOSURE_TOLERANCE_DEG = 0.5
# A cubic has four coefficients: fewer rows per cycle cannot describe a gait's shape.
MIN_ROWS = 4
LEFT = ("hip", "knee", "ankle")
RIGHT = ("hip_r", "knee_r", "ankle_r")
CLOCKS = ("phase", "time")
# Where the interpolated cycle is checked against the joint ranges (a spline can overshoot
# between rows).
RANGE_SAMPLES = 2000
# Plausibility (see the module docstring): below this swing in every column a file is in radians.
RADIAN_SPAN_DEG = 5.0
MAX_GAP = 0.1  # of the cycle, between neighbouring rows
WALKING_RANGE_DEG = {"hip": (-45.0, 70.0), "knee": (-15.0, 100.0), "ankle": (-50.0, 40.0)}
MAX_PERIOD_MISMATCH = 0.10  # a time column's cycle against [gait] period, relative


class GaitError(ValueError):
    """A gait file that cannot be used; the message is one line for the user."""


def _rows(path: pathlib.Path) -> list[tuple[int, list[str]]]:
    """(line number, fields) of every non-comment, non-blank line."""
    try:
        # utf-8-sig: a spreadsheet's "CSV UTF-8" export starts with a byte-order mark, which
        # would otherwise become part of the first column's name.
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise GaitError(f"gait file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise GaitError(f"cannot read gait file {path}: {err}") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.strip() and not line.lstrip().startswith("#"):
            fields = next(csv.reader([line]))
            rows.append((number, [f.strip() for f in fields]))
    return rows


def _columns(path: pathlib.Path, header: list[str], line: int) -> tuple[str, tuple[str, ...]]:
    """The clock column and the angle columns, after checking the header."""
    where = f"{path} line {line}"
    seen = set()
    for name in header:
        if name in seen:
            raise GaitError(f"{where}: column {name!r} appears twice")
        seen.add(name)
    known = (*CLOCKS, *LEFT, *RIGHT)
    unknown = [n for n in header if n not in known]
    if unknown:
        raise GaitError(f"{where}: unknown column {unknown[0]!r} (known: {', '.join(known)})")
    clocks = [c for c in CLOCKS if c in seen]
    if len(clocks) != 1:
        raise GaitError(f"{where}: needs exactly one of the columns 'phase' or 'time'")
    for name in LEFT:
        if name not in seen:
            raise GaitError(f"{where}: missing column {name!r}")
    right = [n for n in RIGHT if n in seen]
    if right and len(right) != len(RIGHT):
        missing = next(n for n in RIGHT if n not in seen)
        raise GaitError(
            f"{where}: missing column {missing!r} (give hip_r, knee_r, ankle_r or none)"
        )
    return clocks[0], LEFT + (RIGHT if right else ())


def _numbers(path, header, rows) -> np.ndarray:
    """The table as floats: (rows, columns), every cell checked."""
    table = np.empty((len(rows), len(header)))
    for i, (line, fields) in enumerate(rows):
        if len(fields) != len(header):
            raise GaitError(
                f"{path} line {line}: {len(fields)} values, the header has {len(header)}"
            )
        for j, (name, cell) in enumerate(zip(header, fields, strict=True)):
            try:
                value = float(cell)
            except ValueError:
                raise GaitError(
                    f"{path} line {line}, column {name}: {cell!r} is not a number"
                ) from None
            if not math.isfinite(value):
                raise GaitError(f"{path} line {line}, column {name}: {cell!r} is not finite")
            table[i, j] = value
    return table


def _phases(path, clock: str, x: np.ndarray, lines: list[int]) -> tuple[np.ndarray, bool]:
    """Phases in [0, 1] from the clock column, and whether the last row closes the cycle."""
    for i in range(1, len(x)):
        if x[i] <= x[i - 1]:
            raise GaitError(
                f"{path} line {lines[i]}: {clock} {x[i]:g} does not increase "
                f"(the row before has {x[i - 1]:g})"
            )
    if clock == "time":
        return (x - x[0]) / (x[-1] - x[0]), True
    if x[0] < 0.0:
        raise GaitError(f"{path} line {lines[0]}: phase {x[0]:g} is below 0")
    beyond = np.flatnonzero(x > 1.0 + 1e-9)
    if beyond.size:
        i = beyond[0]
        raise GaitError(f"{path} line {lines[i]}: phase {x[i]:g} is beyond 1 (one cycle)")
    closes = abs(x[-1] - 1.0) <= 1e-9
    if closes:
        if x[0] > 1e-9:
            raise GaitError(
                f"{path} line {lines[-1]}: a closing row at phase 1 needs a first row at phase 0"
            )
        x = np.append(x[:-1], 1.0)
    return x, closes


def _check_closure(path, clock: str, names, angles: np.ndarray, line: int) -> None:
    gap = np.abs(angles[-1] - angles[0])
    worst = int(np.argmax(gap))
    if gap[worst] > CLOSURE_TOLERANCE_DEG:
        # With a time column every file has a closing row: say so, it may come as a surprise.
        which = "the last row ends the cycle and" if clock == "time" else "the closing row"
        raise GaitError(
            f"{path} line {line}: {which} must repeat the first within "
            f"{CLOSURE_TOLERANCE_DEG:g} deg, column {names[worst]} differs by {gap[worst]:.3g} deg"
        )


def read_cycle(
    path: str | pathlib.Path,
    ranges: np.ndarray | None = None,
    gait: trajectory.GaitConfig | None = None,
) -> trajectory.GaitCycle:
    """Read and check a gait file.

    Args:
        path: the CSV file.
        ranges: (6, 2) rad, the model's joint ranges in `exojax.JOINT_NAMES` order (e.g.
            `mj_model.jnt_range[addresses.joint]`); None skips the range check.
        gait: the `[gait]` section the file is played with: its period and its plausibility
            keys (`plausibility`); None skips the plausibility checks.

    Returns:
        The cycle, angles in radians.

    Raises:
        GaitError: one line naming the file and the line or column at fault.
    """
    path = pathlib.Path(path)
    rows = _rows(path)
    if not rows:
        raise GaitError(f"{path}: no header row (columns phase or time, hip, knee, ankle)")
    (header_line, header), rows = rows[0], rows[1:]
    clock, angle_names = _columns(path, header, header_line)
    if len(rows) < MIN_ROWS:
        raise GaitError(
            f"{path}: {len(rows)} rows in the cycle, a spline through it needs at least {MIN_ROWS}"
        )
    table = _numbers(path, header, rows)
    lines = [line for line, _ in rows]
    x = table[:, header.index(clock)]
    angles = table[:, [header.index(n) for n in angle_names]]
    phase, closes = _phases(path, clock, x, lines)
    in_cycle = len(phase) - closes
    if in_cycle < MIN_ROWS:
        raise GaitError(
            f"{path}: {in_cycle} rows in the cycle, a spline through it needs at least {MIN_ROWS}"
        )
    if closes:
        _check_closure(path, clock, angle_names, angles, lines[-1])
        phase, angles, lines = phase[:-1], angles[:-1], lines[:-1]
    radians = np.radians(angles)
    radians.setflags(write=False)  # a cycle may be shared (the built-in one is read once)
    phase.setflags(write=False)
    cycle = trajectory.GaitCycle(
        phase=phase,
        left=radians[:, :3],
        right=radians[:, 3:] if len(angle_names) == 6 else None,
        recorded_period=float(x[-1] - x[0]) if clock == "time" else None,
    )
    if gait is not None:
        plausibility(cycle, gait, str(path), lines)
    if ranges is not None:
        check_ranges(cycle, ranges, str(path), lines)
    return cycle


def check_ranges(
    cycle: trajectory.GaitCycle,
    ranges: np.ndarray,
    source: str,
    lines: list[int] | None = None,
) -> None:
    """Refuse a cycle that leaves the joint ranges, at a row or between rows.

    Args:
        cycle: the cycle to check.
        ranges: (6, 2) rad, lower and upper limits in `exojax.JOINT_NAMES` order.
        source: the file's name, for the message.
        lines: the file's line number of each row, for the message (None: row indices).

    Raises:
        GaitError: naming the row (or the phase) and the column.
    """
    ranges = np.degrees(np.asarray(ranges, dtype=float))
    # Without right columns the right leg plays the left's angles, so they must fit its joints'
    # ranges too (a model's two sides may have different ranges).
    right_columns = RIGHT if cycle.right is not None else LEFT
    right = cycle.right if cycle.right is not None else cycle.left
    sides = [(cycle.left, LEFT, ranges[:3], JOINT_NAMES[:3])]
    sides.append((right, right_columns, ranges[3:], JOINT_NAMES[3:]))
    eps = 1e-9
    for values, names, limits, joints in sides:
        degrees = np.degrees(values)
        found = _first_outside(degrees, limits, lines, eps)
        if found:
            row, i, j = found
            lo, hi = limits[j]
            raise GaitError(
                f"{source} {row}, column {names[j]}: {degrees[i, j]:g} deg is outside the "
                f"model's {joints[j]} range [{lo:.1f}, {hi:.1f}] deg"
            )
    phase = np.linspace(0.0, 1.0, RANGE_SAMPLES, endpoint=False)
    dense = np.degrees(trajectory.cycle_angles(phase, cycle))
    outside = (dense < ranges[:, 0] - eps) | (dense > ranges[:, 1] + eps)
    if outside.any():
        i, j = np.argwhere(outside)[0]
        names = LEFT + right_columns
        lo, hi = ranges[j]
        raise GaitError(
            f"{source}, column {names[j]}: the interpolated cycle reaches {dense[i, j]:.1f} deg "
            f"at phase {phase[i]:.3f}, outside the model's {JOINT_NAMES[j]} range "
            f"[{lo:.1f}, {hi:.1f}] deg"
        )


def _override(key: str) -> str:
    return f"or set [gait] {key} = false (check = false turns every plausibility check off)"


def plausibility(
    cycle: trajectory.GaitCycle,
    gait: trajectory.GaitConfig,
    source: str,
    lines: list[int] | None = None,
) -> None:
    """Refuse a cycle that parses but describes no plausible walking (the module docstring's
    checks), unless `gait.check` or the check's own key is off.

    Args:
        cycle: the cycle read.
        gait: the `[gait]` section: its period and its check keys.
        source: the file's name, for the message.
        lines: the file's line number of each row (None: row indices).

    Raises:
        GaitError: one line naming the check, what it found and the key that turns it off.
    """
    if not gait.check:
        return
    names = LEFT + (RIGHT if cycle.right is not None else ())
    degrees = np.degrees(
        cycle.left if cycle.right is None else np.concatenate([cycle.left, cycle.right], axis=1)
    )
    if gait.check_units:
        span = np.ptp(degrees, axis=0)
        widest = int(np.argmax(span))
        if span[widest] < RADIAN_SPAN_DEG:
            raise GaitError(
                f"{source}: the angles look like radians, not degrees: the widest swing is "
                f"{span[widest]:.3g} deg (column {names[widest]}), and every column swings less "
                f"than {RADIAN_SPAN_DEG:g} deg, while walking swings the hip and knee by tens of "
                f"degrees; write degrees (radians x 57.3), {_override('check_units')}"
            )
    if gait.check_coverage:
        phase = np.asarray(cycle.phase, dtype=float)
        gaps = np.diff(np.append(phase, phase[0] + 1.0))
        i = int(np.argmax(gaps))
        if gaps[i] > MAX_GAP + 1e-9:
            start, end = phase[i], (phase[0] + 1.0 if i == len(phase) - 1 else phase[i + 1])
            raise GaitError(
                f"{source}: no row between phases {start:.3g} and {end:.3g}, a gap of "
                f"{gaps[i]:.3g} of the cycle (at most {MAX_GAP:g}): the spline would "
                f"invent that part of the gait; give rows over the whole cycle, "
                f"{_override('check_coverage')}"
            )
    if gait.check_walking:
        kinds = [n.removesuffix("_r") for n in names]
        limits = np.array([WALKING_RANGE_DEG[k] for k in kinds])
        found = _first_outside(degrees, limits, lines)
        if found:
            row, i, j = found
            lo, hi = limits[j]
            raise GaitError(
                f"{source} {row}, column {names[j]}: {degrees[i, j]:g} deg is far outside "
                f"walking's {kinds[j]} angles (assumed within [{lo:g}, {hi:g}] deg); check the "
                f"units, the zero and the sign (flexion, dorsiflexion positive), "
                f"{_override('check_walking')}"
            )
    recorded = cycle.recorded_period
    if gait.check_period and recorded is not None:
        mismatch = (recorded - gait.period) / gait.period
        if abs(mismatch) > MAX_PERIOD_MISMATCH:
            raise GaitError(
                f"{source}: the time column records a cycle of {recorded:g} s, but [gait] period "
                f"is {gait.period:g} s ({mismatch:+.0%}, at most {MAX_PERIOD_MISMATCH:.0%}), which "
                f"would play the recording at another pace: set [gait] period = {recorded:g}, "
                f"{_override('check_period')}"
            )


@functools.cache
def _normative() -> trajectory.GaitCycle:
    return read_cycle(NORMATIVE_PATH)


def cycle_for(
    gait: trajectory.GaitConfig, ranges: np.ndarray | None = None
) -> trajectory.GaitCycle:
    """The cycle a gait configuration names: its `file`, or the built-in normative cycle.

    Args:
        gait: the configuration; a relative `file` is taken from the working directory
            (`exojax.config.load` has already made it absolute for a config file's gait).
        ranges: (6, 2) rad, the model's joint ranges; None skips the range check.

    Raises:
        GaitError: the file cannot be read, is implausible (`plausibility`) or leaves `ranges`.
    """
    if not gait.file:
        cycle = _normative()
        plausibility(cycle, gait, str(NORMATIVE_PATH))
        if ranges is not None:
            check_ranges(cycle, ranges, str(NORMATIVE_PATH))
        return cycle
    return read_cycle(gait.file, ranges, gait)


def _first_outside(degrees: np.ndarray, limits: np.ndarray, lines, eps: float = 0.0):
    """(where, row, column) of the first angle (rows, columns) outside its column's [lo, hi]
    (less/more `eps`), `where` the file's line (or the row) for a message; None where all fit."""
    outside = (degrees < limits[:, 0] - eps) | (degrees > limits[:, 1] + eps)
    if not outside.any():
        return None
    i, j = np.argwhere(outside)[0]
    return (f"line {lines[i]}" if lines is not None else f"row {i + 1}"), i, j
