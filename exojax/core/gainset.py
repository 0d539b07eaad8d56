"""A gain set, and its pure conversions: arrays, per-joint tables and a gains file's content.

A gain set is K groups x (Kp, Ki, Kd): K = 3 joint kinds (hip, knee, ankle; the left and right
joint of a kind share gains, sides "shared") or K = 6 joints in `exojax.JOINT_NAMES` order (sides
"separate"). Its table form is the one result.json, zn.json and the gains files of
`exojax evaluate --gains` hold: `{"hip": {"kp", "ki", "kd"}, ...}` or `{"hip_l": {...}, ...}`.
gains.yaml, the robot's file in ros2_controllers' `pid_controller` names, is
`exojax.runs.export`'s; reading a gains file from a path is `exojax.runs.gains_files`'.

Where the derivative filter's time constant was tuned with the gains (`[control]
tune_derivative_tau`) a set carries each group's Tf (s) as a fourth column (K, 4); its table form
keeps kp, ki, kd per group and result.json holds the Tf beside it, `{"derivative_tau_s": {"hip":
..., ...}}` (`TAU_KEY`), so that a reader of the gains alone reads them as before.

Parsing checks every value and raises `GainsError` with one line for the user. Nothing here reads
a file.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from exojax.core.joints import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES

SIDES = ("shared", "separate")
# result.json's key of each group's tuned filter time constant, beside "gains".
TAU_KEY = "derivative_tau_s"


class GainsError(ValueError):
    """Gains that cannot be used; one line for the user."""


def group_names(groups: int) -> tuple[str, ...]:
    """The names of K gain groups: the joint kinds (K = 3) or the joints (K = 6)."""
    if groups == 3:
        return JOINT_KINDS
    if groups == 6:
        return JOINT_NAMES
    raise ValueError(f"a gain set has 3 (joint kinds) or 6 (joints) groups, got {groups}")


def groups_of(sides: str) -> int:
    """K for a run's `[run] sides`: 3 shared gain sets, or 6 with the sides tuned apart."""
    if sides not in SIDES:
        raise ValueError(f"sides must be one of {SIDES}, got {sides!r}")
    return 3 if sides == "shared" else 6


def named(values, groups: int | None = None, total: bool = False) -> dict:
    """One number per group as a dict by group name, optionally with their "total".

    Args:
        values: (K,) numbers, one per group (ITAE, say).
        groups: K; by default the length of `values`.
        total: add the sum under "total".
    """
    values = [float(v) for v in values]
    out = dict(zip(group_names(groups or len(values)), values, strict=True))
    if total:
        out["total"] = float(sum(values))
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class GainSet:
    """PID gains of the exoskeleton's joints: `values` (K, 3), K = 3 or 6, Kp, Ki, Kd across;
    (K, 4) with each group's tuned filter Tf (s) in the fourth column."""

    values: np.ndarray

    def __post_init__(self):
        values = np.array(self.values, dtype=float)  # a copy: the set never aliases an input
        if values.ndim != 2 or values.shape[1] not in (3, 4) or values.shape[0] not in (3, 6):
            raise GainsError(
                f"gains must be (3, 3) or (6, 3) (or (K, 4) with a Tf column), got shape "
                f"{values.shape}"
            )
        values.flags.writeable = False
        object.__setattr__(self, "values", values)

    @property
    def groups(self) -> int:
        """K: 3 (one set per joint kind) or 6 (one per joint)."""
        return self.values.shape[0]

    @property
    def sides(self) -> str:
        """ "shared" (3 sets, one per joint kind) or "separate" (6, one per joint)."""
        return "shared" if self.groups == 3 else "separate"

    @property
    def names(self) -> tuple[str, ...]:
        """The groups' names, row by row (`group_names`)."""
        return group_names(self.groups)

    @property
    def derivative_tau(self) -> np.ndarray | None:
        """(K,) each group's tuned filter Tf, s; None where the set has none."""
        return self.values[:, 3] if self.values.shape[1] == 4 else None

    def with_tau(self, taus) -> GainSet:
        """This set's gains with each group's Tf (K,) s as the fourth column."""
        taus = np.asarray(taus, dtype=float).reshape(-1, 1)
        return GainSet(np.concatenate([self.values[:, :3], taus], axis=1))

    def tau_dict(self) -> dict | None:
        """{group: Tf s} (result.json's `TAU_KEY`), None where the set has none."""
        taus = self.derivative_tau
        return None if taus is None else named(taus)

    def per_joint(self) -> np.ndarray:
        """(6, 3) gains per joint (`exojax.JOINT_NAMES` order): a shared set on both sides."""
        return self.values if self.groups == 6 else np.concatenate([self.values, self.values])

    def as_groups(self, groups: int) -> GainSet:
        """This set with K = `groups`: shared -> separate copies each kind onto both sides;
        separate -> shared only where the two sides are equal (else `GainsError`)."""
        if groups == self.groups:
            return self
        if groups == 6:
            return GainSet(self.per_joint())
        left, right = self.values[:3], self.values[3:]
        if not np.array_equal(left, right):
            raise GainsError("the left and right gains differ: they cannot be one shared set")
        return GainSet(left)

    def to_dict(self) -> dict:
        """The table form: {"hip": {"kp", "ki", "kd"}, ...} or {"hip_l": {...}, ...} (a Tf is
        `tau_dict`'s)."""
        return {
            name: dict(zip(GAIN_NAMES, map(float, row[:3]), strict=True))
            for name, row in zip(self.names, self.values, strict=True)
        }

    def __eq__(self, other) -> bool:
        return isinstance(other, GainSet) and np.array_equal(self.values, other.values)

    __hash__ = None


def from_array(values) -> GainSet:
    """A gain set from an array (3, 3) or (6, 3) (rows by group, Kp, Ki, Kd across; a fourth
    column the groups' filter Tf), checked."""
    values = np.asarray(values, dtype=float)
    gain_set = GainSet(values)
    if not np.all(np.isfinite(values)) or np.any(values < 0):
        raise GainsError("gains must be finite and not negative")
    return gain_set


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{where} must be a number, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise GainsError(f"{where} must be finite and not negative, got {value!r}")
    return float(value)


def _gain(where: str, entry: dict, name: str, names: tuple[str, ...]) -> float:
    """Gain `name` of a group's entry, checked; a missing key is named with the keys found (p, i,
    d where kp, ki, kd are asked, say)."""
    if name not in entry:
        absent = [n for n in names if n not in entry]
        found = ", ".join(map(str, entry)) or "none"
        raise GainsError(
            f"{where} must have the keys {', '.join(names)}: missing {', '.join(absent)}, found "
            f"{found}"
        )
    return _number(f"{where}.{name}", entry[name])


def from_table(table, names: tuple[str, ...] = GAIN_NAMES, where: str = "gains") -> GainSet:
    """A gain set from its table form, checked; extra keys in an entry (Z-N's ku, tu) are ignored.

    Args:
        table: {"hip": {"kp", "ki", "kd"}, ...} (shared) or {"hip_l": {...}, ...} (separate;
            taken as soon as one joint name is a key).
        names: the keys of Kp, Ki, Kd in each entry (ros2's "p", "i", "d" in gains.yaml).
        where: the prefix of the keys named in an error.

    Raises:
        GainsError: a missing group or gain (named with the keys found), or a value that is not
            a finite number >= 0.
    """
    if not isinstance(table, dict):
        raise GainsError(f"{where} must be a table of joints")
    separate = any(name in table for name in JOINT_NAMES)
    rows = []
    for group in JOINT_NAMES if separate else JOINT_KINDS:
        entry = table.get(group)
        if not isinstance(entry, dict):
            side = "" if separate else "the "
            raise GainsError(f"gains file has no gains for {side}{group}")
        rows.append([_gain(f"{where}.{group}", entry, name, names) for name in names])
    return GainSet(np.array(rows))


def from_json(raw) -> GainSet:
    """A gain set from a gains file's content: result.json, or `{"gains": {...}}`; with each
    group's tuned Tf where it holds `TAU_KEY` beside the gains."""
    if not isinstance(raw, dict) or not isinstance(raw.get("gains"), dict):
        raise GainsError('gains file must hold {"gains": {"hip": {"kp", "ki", "kd"}, ...}}')
    gain_set = from_table(raw["gains"])
    if TAU_KEY not in raw:
        return gain_set
    return gain_set.with_tau(tau_values(raw[TAU_KEY], gain_set.names))


def tau_values(table, names: tuple[str, ...], where: str = TAU_KEY) -> np.ndarray:
    """(K,) the filter Tf of each group `names` from {group: Tf s}, checked (finite, >= 0)."""
    if not isinstance(table, dict):
        raise GainsError(f"{where} must be a table of the groups' filter time constants")
    missing = [n for n in names if n not in table]
    if missing:
        raise GainsError(f"{where} has no time constant for {', '.join(missing)}")
    return np.array([_number(f"{where}.{n}", table[n]) for n in names])


def coerce(gains) -> GainSet:
    """A gain set from what a notebook holds: a GainSet, a table or file content (dict), an
    array (3, 3) or (6, 3), or anything with a `.gains` gain set (a tuning `Result`). A gains
    file's path is read by `exojax.runs.gains_files.coerce`."""
    if isinstance(gains, GainSet):
        return gains
    if isinstance(getattr(gains, "gains", None), GainSet):
        return gains.gains
    if isinstance(gains, str | pathlib.Path):
        raise GainsError(f"{gains}: a gains file is read by exojax.runs.gains_files, not here")
    if isinstance(gains, dict):
        return from_json(gains) if "gains" in gains else from_table(gains)
    return from_array(gains)
