"""A gain set, and every conversion of one: arrays, per-joint tables, and the files that hold them.

A gain set is K groups x (Kp, Ki, Kd): K = 3 joint kinds (hip, knee, ankle; the left and right
joint of a kind share gains, sides "shared") or K = 6 joints in `exojax.JOINT_NAMES` order (sides
"separate"). Its table form is the one result.json, zn.json and the gains files of
`exojax evaluate --gains` hold: `{"hip": {"kp", "ki", "kd"}, ...}` or `{"hip_l": {...}, ...}`.
gains.yaml holds it in ros2_controllers' `pid_controller` names (`{p, i, d}` per joint; see
`exojax.runs.run_dir`), and an older gains.yaml in the `joint_trajectory_controller` block.

Parsing checks every value and raises `GainsError` with one line for the user. Only `load` reads
a file; everything else is pure.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from exojax.core.joints import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES

SIDES = ("shared", "separate")
# ros2_control's names for Kp, Ki, Kd.
ROS2_GAIN_NAMES = ("p", "i", "d")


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
    """PID gains of the exoskeleton's joints: `values` (K, 3), K = 3 or 6, Kp, Ki, Kd across."""

    values: np.ndarray

    def __post_init__(self):
        values = np.array(self.values, dtype=float)  # a copy: the set never aliases an input
        if values.ndim != 2 or values.shape[1] != 3 or values.shape[0] not in (3, 6):
            raise GainsError(f"gains must be (3, 3) or (6, 3), got shape {values.shape}")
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
        """The table form: {"hip": {"kp", "ki", "kd"}, ...} or {"hip_l": {...}, ...}."""
        return {
            name: dict(zip(GAIN_NAMES, map(float, row), strict=True))
            for name, row in zip(self.names, self.values, strict=True)
        }

    def __eq__(self, other) -> bool:
        return isinstance(other, GainSet) and np.array_equal(self.values, other.values)

    __hash__ = None


def from_array(values) -> GainSet:
    """A gain set from an array (3, 3) or (6, 3) (rows by group, Kp, Ki, Kd across), checked."""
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


def from_table(table, names: tuple[str, ...] = GAIN_NAMES, where: str = "gains") -> GainSet:
    """A gain set from its table form, checked; extra keys in an entry (Z-N's ku, tu) are ignored.

    Args:
        table: {"hip": {"kp", "ki", "kd"}, ...} (shared) or {"hip_l": {...}, ...} (separate;
            taken as soon as one joint name is a key).
        names: the keys of Kp, Ki, Kd in each entry (ros2's "p", "i", "d" in gains.yaml).
        where: the prefix of the keys named in an error.

    Raises:
        GainsError: a missing group or gain, or a value that is not a finite number >= 0.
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
        rows.append([_number(f"{where}.{group}.{name}", entry.get(name)) for name in names])
    return GainSet(np.array(rows))


def from_json(raw) -> GainSet:
    """A gain set from a gains file's content: result.json, or `{"gains": {...}}`."""
    if not isinstance(raw, dict) or not isinstance(raw.get("gains"), dict):
        raise GainsError('gains file must hold {"gains": {"hip": {"kp", "ki", "kd"}, ...}}')
    return from_table(raw["gains"])


def _check_joint_names(names) -> None:
    """gains.yaml's `exojax.joint_names` (absent, or role -> the robot's joint name), checked
    before the gains are looked up by its names (a list would be no dictionary key)."""
    if names is None:
        return
    if not isinstance(names, dict):
        raise GainsError(f"exojax.joint_names must map each joint to its name, got {names!r}")
    for role, name in names.items():
        if not isinstance(role, str) or not isinstance(name, str):
            raise GainsError(
                f"exojax.joint_names must map names to names (strings), got {role!r}: {name!r}"
            )


def from_yaml(raw) -> GainSet:
    """A gain set from gains.yaml's content: the `pid_controller` block, else the older
    `joint_trajectory_controller` one; six joints, collapsed to a shared set where the file's
    `exojax.sides` says "shared" (or, in the older form, where both sides are equal)."""
    if not isinstance(raw, dict):
        raise GainsError("gains.yaml must hold a pid_controller block")
    for controller in ("pid_controller", "joint_trajectory_controller"):
        block = raw.get(controller)
        if isinstance(block, dict):
            break
    else:
        raise GainsError("gains.yaml must hold a pid_controller block")
    params = block.get("ros__parameters")
    gains = params.get("gains") if isinstance(params, dict) else None
    info = raw.get("exojax")
    names = info.get("joint_names") if isinstance(info, dict) else None
    _check_joint_names(names)
    if controller == "pid_controller" and names and isinstance(gains, dict):
        # pid_controller's gains are keyed by the robot's joint names: back to exojax's roles.
        gains = {role: gains.get(name) for role, name in names.items()}
    where = f"{controller}.ros__parameters.gains"
    if not isinstance(gains, dict) or not any(name in gains for name in JOINT_NAMES):
        raise GainsError(f"gains.yaml has no {where} per joint ({', '.join(JOINT_NAMES)})")
    gain_set = from_table(gains, ROS2_GAIN_NAMES, where)
    sides = info.get("sides") if isinstance(info, dict) else None
    if sides == "separate":
        return gain_set
    left, right = gain_set.values[:3], gain_set.values[3:]
    return gain_set.as_groups(3) if sides == "shared" or np.array_equal(left, right) else gain_set


def to_ros2(gain_set: GainSet) -> dict:
    """{joint: {"p", "i", "d"}} for the six joints (a shared set on both sides)."""
    return {
        joint: dict(zip(ROS2_GAIN_NAMES, map(float, row), strict=True))
        for joint, row in zip(JOINT_NAMES, gain_set.per_joint(), strict=True)
    }


def made_for(raw) -> dict:
    """Whom a gains file of `exojax cohort predict` was predicted for: the patient's "subject"
    {"height", "mass"} and gait "period", which it writes beside the gains and the "schedule".

    Only such a file (one naming its "schedule") is read so: metrics.json also holds a
    "subject", the one an evaluation simulated, and evaluating it again keeps its --config's.

    Args:
        raw: the file's content.

    Returns:
        {"height", "mass", "period"}, those the file holds (m, kg, s); {} for any other file
        (result.json, metrics.json, a gains.yaml's content).

    Raises:
        GainsError: one of them that is not a positive finite number.
    """
    if not isinstance(raw, dict) or "schedule" not in raw:
        return {}
    subject = raw.get("subject", {})
    if not isinstance(subject, dict):
        raise GainsError(f'"subject" must be {{"height": m, "mass": kg}}, got {subject!r}')
    found = {k: _positive(f"subject.{k}", subject[k]) for k in ("height", "mass") if k in subject}
    if "period" in raw:
        found["period"] = _positive("period", raw["period"])
    return found


def _positive(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{where} must be a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise GainsError(f"{where} must be a positive finite number, got {value!r}")
    return float(value)


def _content(path: pathlib.Path):
    """A gains file's parsed content (JSON, or YAML for .yaml and .yml)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise GainsError(f"gains file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise GainsError(f"cannot read gains file {path}: {err}") from None
    if _is_yaml(path):
        import yaml  # noqa: PLC0415  (only a YAML gains file pays for it)

        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise GainsError(f"malformed YAML in {path}: {' '.join(str(err).split())}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise GainsError(f"malformed JSON in {path}: {err}") from None


def _is_yaml(path: pathlib.Path) -> bool:
    return path.suffix in (".yaml", ".yml")


def load(path: str | pathlib.Path) -> GainSet:
    """The gain set of a file: JSON (result.json, `{"gains": ...}`) or gains.yaml (.yaml, .yml)."""
    path = pathlib.Path(path)
    raw = _content(path)
    parse = from_yaml if _is_yaml(path) else from_json
    try:
        return parse(raw)
    except GainsError as err:  # the content's error, told with the file it is in
        raise GainsError(f"{path}: {err}") from None


def load_made_for(path: str | pathlib.Path) -> dict:
    """`made_for` of a gains file: {} for a gains.yaml (ros2's file holds no such keys).

    Raises:
        GainsError: the file cannot be read, or one of its values is bad (told with the file).
    """
    path = pathlib.Path(path)
    if _is_yaml(path):
        return {}
    raw = _content(path)
    try:
        return made_for(raw)
    except GainsError as err:
        raise GainsError(f"{path}: {err}") from None


def coerce(gains) -> GainSet:
    """A gain set from what a notebook holds: a GainSet, a path, a table or file content (dict),
    an array (3, 3) or (6, 3), or anything with a `.gains` gain set (a tuning `Result`)."""
    if isinstance(gains, GainSet):
        return gains
    if isinstance(getattr(gains, "gains", None), GainSet):
        return gains.gains
    if isinstance(gains, str | pathlib.Path):
        return load(gains)
    if isinstance(gains, dict):
        return from_json(gains) if "gains" in gains else from_table(gains)
    return from_array(gains)
