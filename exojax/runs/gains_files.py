"""Gains files read from a path: JSON (result.json, `{"gains": ...}`, metrics.json, the file of
`exojax cohort predict`) or the robot's gains.yaml (`exojax.runs.export`).

The parsing of their content is pure (`exojax.core.gainset.from_json`, `export.from_yaml`,
`made_for`); this module reads the file and tells an error with the file it is in.
"""

from __future__ import annotations

import json
import math
import pathlib

from exojax.core import gainset
from exojax.core.gainset import GainsError
from exojax.runs import export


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


def load(path: str | pathlib.Path) -> gainset.GainSet:
    """The gain set of a file: JSON (result.json, `{"gains": ...}`) or gains.yaml (.yaml, .yml)."""
    path = pathlib.Path(path)
    raw = _content(path)
    parse = export.from_yaml if _is_yaml(path) else gainset.from_json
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


def coerce(gains) -> gainset.GainSet:
    """`exojax.core.gainset.coerce`, and the path of a gains file (`load`)."""
    if isinstance(gains, str | pathlib.Path):
        return load(gains)
    return gainset.coerce(gains)
