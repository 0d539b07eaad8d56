"""JSON as exojax writes it: strict (a non-finite float, such as a diverged score's +inf, is
null), indented, one file at a time."""

from __future__ import annotations

import json
import math
import pathlib


def json_safe(value):
    """Non-finite floats (a diverged score is +inf) as null: strict JSON has no Infinity."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: pathlib.Path, value) -> None:
    """`value` as strict, indented JSON in `path`."""
    path.write_text(json.dumps(json_safe(value), indent=2) + "\n")
