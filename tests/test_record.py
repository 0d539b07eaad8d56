"""Results recorded before the house was rearranged, held to the bit: each case's outputs (less
wall times and the run's own paths) hold `tests/record/<case>.json`.

Outputs grow by adding keys, never by renaming or changing one: every key a recorded dict holds
must be present and equal to the bit (at any depth, lists element by element, of equal length),
while keys the record does not hold (added since it was written) are allowed.

Regenerate only when a change is meant to alter results, and say so in its commit:
`python tests/test_record.py --write`.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
RECORD = HERE / "record"

# case -> (command line as (entry point, arguments), the files whose contents are recorded).
CASES = {
    "quick_mujoco": (
        ("exojax", ["tune", "--config", "{root}/experiments/quick.toml", "--backend", "mujoco"]),
        ["result.json"],
    ),
    "quick_mjx": (
        ("exojax", ["tune", "--config", "{root}/experiments/quick.toml", "--backend", "mjx"]),
        ["result.json"],
    ),
    "quick_sides": (
        ("exojax", ["tune", "--config", "{record}/quick_sides.toml"]),
        ["result.json"],
    ),
    "hardware_floor": (
        ("exojax", ["tune", "--config", "{record}/hardware_floor.toml"]),
        ["result.json"],
    ),
    "compare": (
        ("compare", ["--config", "{record}/compare.toml", "--seeds", "2"]),
        ["results.json"],
    ),
    "cohort": (
        ("exojax", ["cohort", "--config", "{record}/cohort.toml"]),
        ["cohort.json", "schedule.json", "patients/a/result.json"],
    ),
}

VOLATILE = {"wall_s", "date"}
# MJX's float32 sums are compiled by XLA for the host's CPU, whose vector width changes their
# rounding: on a CPU with AVX-512 the quick MJX case's ITAE differed from the record by up to
# 6e-7 relative (0.01452587359 against 0.01452587452) while every gain and margin held to the
# bit. Its numbers are held to this relative tolerance; every other case to the bit.
FLOAT32_CASES = {"quick_mjx": 2e-6}


def _strip(value, out: str):
    """The value less its wall times and dates, with the run's and the checkout's paths written
    as `{out}` and `{root}`."""
    if isinstance(value, dict):
        return {k: _strip(v, out) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_strip(v, out) for v in value]
    if isinstance(value, str):
        return value.replace(out, "{out}").replace(str(ROOT), "{root}")
    return value


def produce(case: str, out: pathlib.Path) -> dict:
    """Run one case into `out` and return its recorded outputs."""
    (entry, argv), files = CASES[case]
    argv = [a.format(root=ROOT, record=RECORD) for a in argv] + ["--out", str(out)]
    if entry == "exojax":
        from exojax import cli  # noqa: PLC0415  (jax and MuJoCo load only when a case runs)

        code = cli.main(argv)
    else:
        from exojax.experiments import compare  # noqa: PLC0415

        code = compare.main(argv)
    assert code == 0, f"{case} exited {code}"
    return {name: _strip(json.loads((out / name).read_text()), str(out)) for name in files}


def differences(record, produced, where: str = "", rtol: float = 0.0) -> list[str]:
    """Where `produced` fails to hold `record`: a recorded key absent or a value not equal (a
    dict may hold keys the record does not), numbers within `rtol` relative of the record's
    (0: equal to the bit); [] where it holds it."""
    if isinstance(record, dict):
        if not isinstance(produced, dict):
            return [f"{where or 'the output'}: {produced!r}, recorded a dict"]
        found = []
        for key, value in record.items():
            at = f"{where}.{key}" if where else key
            if key not in produced:
                found.append(f"{at}: absent")
            else:
                found += differences(value, produced[key], at, rtol)
        return found
    if isinstance(record, list):
        if not isinstance(produced, list) or len(produced) != len(record):
            return [f"{where}: {produced!r}, recorded {record!r}"]
        return [
            d
            for i, (r, p) in enumerate(zip(record, produced, strict=True))
            for d in differences(r, p, f"{where}[{i}]", rtol)
        ]
    if rtol and _numbers(record, produced):
        if abs(produced - record) <= rtol * abs(record):
            return []
    if record != produced:
        return [f"{where}: {produced!r}, recorded {record!r}"]
    return []


def _numbers(*values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def test_differences_allow_added_keys_only():
    """An added key is allowed at any depth; a missing or changed one is not."""
    record = {"a": 1, "b": {"c": [1.5, {"d": "x"}]}}
    assert (
        differences(record, {"a": 1, "b": {"c": [1.5, {"d": "x", "new": 2}], "e": 0}, "f": 3}) == []
    )
    assert differences(record, {"b": {"c": [1.5, {"d": "x"}]}}) == ["a: absent"]
    assert differences(record, {"a": 2, "b": {"c": [1.5, {"d": "x"}]}}) == ["a: 2, recorded 1"]
    assert differences(record, {"a": 1, "b": {"c": [1.5]}}) != []
    assert differences(record, {"a": 1, "b": {"c": [1.5, {"d": "y"}]}}) == [
        "b.c[1].d: 'y', recorded 'x'"
    ]
    # A tolerance admits numbers near the record's, never a changed string or flag.
    near = {"a": 1, "b": {"c": [1.5 * (1 + 1e-7), {"d": "x"}]}}
    assert differences(record, near) != [] and differences(record, near, rtol=1e-6) == []
    assert differences(record, {"a": 1, "b": {"c": [1.5 * (1 + 1e-5), {"d": "x"}]}}, rtol=1e-6)
    assert differences({"f": True}, {"f": False}, rtol=1.0) == ["f: False, recorded True"]


@pytest.mark.parametrize("case", sorted(CASES))
def test_results_equal_the_record(case, tmp_path):
    """Every recorded case reproduces its recorded outputs to the bit (added keys allowed); the
    MJX case's numbers to float32's rounding across CPUs."""
    record = json.loads((RECORD / f"{case}.json").read_text())
    rtol = FLOAT32_CASES.get(case, 0.0)
    assert differences(record, produce(case, tmp_path / "run"), rtol=rtol) == []


if __name__ == "__main__":
    import os

    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/test_record.py --write")
    scratch = RECORD / "_scratch"
    for name in sorted(CASES):
        shutil.rmtree(scratch, ignore_errors=True)
        outputs = produce(name, scratch)
        (RECORD / f"{name}.json").write_text(json.dumps(outputs, indent=1, sort_keys=True) + "\n")
        print(name, "recorded")
    shutil.rmtree(scratch, ignore_errors=True)
