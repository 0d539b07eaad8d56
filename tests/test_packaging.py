"""The built wheel carries the model and its data: an installed exojax needs no checkout."""

import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "exojax" / "models"

# From the installed copy, with the working directory away from the checkout: the built-in
# model and the default gait load, and from the installed package's own files.
SMOKE = """
import pathlib, sys
import exojax
from exojax import config
from exojax.body import model
site = pathlib.Path(sys.argv[1]).resolve()
assert pathlib.Path(exojax.__file__).resolve().is_relative_to(site), exojax.__file__
assert model.MODEL_PATH.resolve().is_relative_to(site), model.MODEL_PATH
task = config.build_task(config.default_config())
print(task.mj_model.nu, task.qref.shape)
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    out = tmp_path_factory.mktemp("wheel")
    # Built from a copy of the sources: a build in place leaves build/ and egg-info behind.
    source = tmp_path_factory.mktemp("source") / "exojax"
    shutil.copytree(
        ROOT,
        source,
        symlinks=True,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            ".whl",
            ".gl",
            ".jax_cache",
            "runs",
            "build",
            "*.egg-info",
            "__pycache__",
        ),
    )
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(source)],
        check=True,
        capture_output=True,
    )
    (built,) = out.glob("exojax-*.whl")
    return built


def test_the_wheel_holds_every_data_file(wheel):
    """Every file of exojax/models (the MJCF, the gait tables, their sources) is in the wheel."""
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"exojax/models/{p.name}" for p in DATA.iterdir() if p.is_file()}
    assert {"exojax/models/exo_human.xml", "exojax/engines/throughput.json"} <= names
    assert expected <= names, sorted(expected - names)


def test_an_installed_wheel_loads_the_model_and_the_gait(wheel, tmp_path):
    """Installed (not editable) into a folder of its own, exojax builds the default task."""
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), wheel],
        check=True,
        capture_output=True,
    )
    run = subprocess.run(
        [sys.executable, "-c", SMOKE, str(site)],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "JAX_PLATFORMS": "cpu", "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[0] == "6"
