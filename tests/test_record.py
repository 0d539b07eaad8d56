"""Results recorded before the house was rearranged, held to the bit: each case's outputs (less
wall times and the run's own paths) equal `tests/record/<case>.json`.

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


@pytest.mark.parametrize("case", sorted(CASES))
def test_results_equal_the_record(case, tmp_path):
    """Every recorded case reproduces its outputs to the bit."""
    record = json.loads((RECORD / f"{case}.json").read_text())
    assert produce(case, tmp_path / "run") == record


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
