"""The Python API: `exojax.tune` and `exojax.evaluate` for notebooks; a light `import exojax`."""

import json
import os
import pathlib
import re
import subprocess
import sys
import tempfile

import numpy as np
import pytest

import exojax
from exojax import api
from exojax.core import gainset

ROOT = pathlib.Path(__file__).resolve().parent.parent
QUICK = ROOT / "experiments" / "quick.toml"


def _example() -> str:
    """The example in `exojax.api`'s docstring (the README's five lines)."""
    lines = [line[4:] for line in api.__doc__.splitlines() if line.startswith("    ")]
    assert len(lines) == 5, lines
    return "\n".join(lines)


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The five-line example run from the repository root, with its temporary files in a
    directory of the test's own: (the example's names, that directory)."""
    tmp = tmp_path_factory.mktemp("api")
    namespace = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(ROOT)
        patch.setattr(tempfile, "tempdir", str(tmp))
        exec(_example(), namespace)  # noqa: S102  (the documented example, verbatim)
    return namespace, tmp


def test_the_readme_example_runs_and_keeps_nothing_but_the_result(example):
    """The five-line example tunes in a temporary directory that is gone afterwards, and the
    evaluation of its Result reproduces the Result's ITAE."""
    namespace, tmp = example
    result, metrics = namespace["result"], namespace["metrics"]
    assert isinstance(result, exojax.Result) and isinstance(metrics, exojax.Metrics)
    assert result.out is None and list(tmp.iterdir()) == []
    assert isinstance(result.gains, exojax.GainSet) and result.gains.sides == "shared"
    assert result.itae["total"] == pytest.approx(sum(result.itae[k] for k in exojax.JOINT_KINDS))
    for kind in exojax.JOINT_KINDS:
        assert metrics.itae[kind] == pytest.approx(result.itae[kind], rel=1e-9)
    assert not metrics.diverged
    assert metrics.gains == result.gains


def test_result_and_metrics_are_the_files_content(example, tmp_path):
    """Result.to_dict() is result.json's content and Metrics.to_dict() metrics.json's, gains
    included; the traces come with the Metrics."""
    namespace, _ = example
    result, metrics = namespace["result"], namespace["metrics"]
    data = result.to_dict()
    assert set(data["gains"]) == set(exojax.JOINT_KINDS) and "controller" in data
    assert json.loads(json.dumps(data)) == data  # strict JSON, as the file
    assert metrics.to_dict()["gains"] == data["gains"]
    assert metrics.traces["q"].shape == (200, 6)
    out = tmp_path / "run"
    kept = exojax.tune(QUICK, out)
    assert kept.out == out and api.Result.load(out).to_dict() == kept.to_dict()
    assert kept.gains == result.gains  # same config and seed: the same tune


def test_evaluate_takes_a_path_a_table_an_array_or_a_result(example, tmp_path):
    """evaluate gives the same metrics for a Result, its gains file, its table and its array."""
    namespace, _ = example
    result = namespace["result"]
    path = tmp_path / "g.json"
    path.write_text(json.dumps({"gains": result.to_dict()["gains"]}))
    config = exojax.api.load_config(QUICK)
    expected = namespace["metrics"].itae
    for given in (path, result.to_dict()["gains"], result.gains.values):
        assert exojax.evaluate(given, config).itae == expected


def test_separate_gains_evaluate_per_joint():
    """A separate gain set is reported per joint; with both sides equal to a shared set its
    ITAE per joint sums, side by side, to the shared set's ITAE per kind."""
    shared = gainset.from_array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
    by_kind = exojax.evaluate(shared, QUICK)
    by_joint = exojax.evaluate(shared.as_groups(6), QUICK)
    assert set(by_joint.itae) == {*exojax.JOINT_NAMES, "total"}
    assert by_joint.data["sides"] == "separate"
    for kind in exojax.JOINT_KINDS:
        pair = by_joint.itae[f"{kind}_l"] + by_joint.itae[f"{kind}_r"]
        assert pair == pytest.approx(by_kind.itae[kind], rel=1e-12)


def test_bad_input_is_one_line_errors():
    """A config that is neither a Config nor a path, and gains of the wrong shape, are refused."""
    with pytest.raises(exojax.api.cfg.ConfigError, match="must be a Config or a path"):
        exojax.evaluate(np.ones((3, 3)), {"run": {}})
    with pytest.raises(gainset.GainsError, match=re.escape("(3, 3) or (6, 3)")):
        exojax.evaluate(np.ones((4, 3)), QUICK)


def test_import_exojax_stays_light_and_names_both_forms():
    """`import exojax` loads neither jax nor MuJoCo; `exojax.tune` and `exojax.evaluate` are the
    API's functions, beside the driver and evaluation modules."""
    code = (
        "import sys, exojax\n"
        "heavy = [m for m in ('jax', 'mujoco', 'numpy', 'yaml') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "from exojax import api, evaluation, tuning\n"
        "assert exojax.tune is api.tune and exojax.evaluate is api.evaluate\n"
        "assert hasattr(tuning, 'run') and hasattr(evaluation, 'simulate')\n"
    )
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr
