"""A run directory has one writer, of one kind: a second run into a directory a run is writing is
refused in one line naming the holder, touching nothing; a lock left by a dead run is taken over;
a tune's directory is not resumed or replaced by a cohort, nor the reverse; --force removes the
files exojax wrote and no other; a refused resume names the key that differs."""

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import time

import pytest

from exojax import cli, tuning
from exojax import config as cfg
from exojax.cohort import pipeline as cohort
from exojax.experiments import compare, methods
from exojax.runs import lifecycle, lock, run_dir

ROOT = pathlib.Path(__file__).resolve().parent.parent
TINY = "[run]\nsteps = 100\nbackend = 'mujoco'\n[swarm]\nparticles = 3\niterations = 1\n"
PATIENTS = "id,height,mass\na,1.62,58\nb,1.80,85\n"
HELD = "id,height,mass\nc,1.70,66\n"
COHORT = "[cohort]\nfile = 'patients.csv'\nholdout_file = 'held.csv'\nmodes = ['per_patient']\n"
STARTED = r"started \d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ"

pytestmark = pytest.mark.usefixtures("zn_once")


def _write(folder, name: str, text: str) -> pathlib.Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)
    return folder / name


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny tune and a finished tiny cohort: {kind: (directory, config file)}."""
    folder = tmp_path_factory.mktemp("runs")
    tune_config = _write(folder, "tune.toml", TINY)
    _write(folder, "patients.csv", PATIENTS)
    _write(folder, "held.csv", HELD)
    cohort_config = _write(folder, "cohort.toml", TINY + COHORT)
    runs = {"tune": (folder / "tune", tune_config), "cohort": (folder / "cohort", cohort_config)}
    for kind, (out, config) in runs.items():
        assert cli.main([kind, "--config", str(config), "--out", str(out)]) == 0
    return runs


def _copy(finished, kind, tmp_path, manifest=True) -> pathlib.Path:
    """A finished run copied (bytes and times), with a file of the user's own beside it; without
    its manifest, as a run from before manifests."""
    copy = shutil.copytree(finished[kind][0], tmp_path / kind)
    (copy / "notes.txt").write_text("mine")
    if not manifest:
        (copy / lifecycle.MANIFEST).unlink()
    return copy


def _state(folder) -> dict:
    """Every file's bytes and modification time (a folder: its time) under `folder`, hidden ones
    included, by path."""
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else None, p.stat().st_mtime_ns)
        for p in sorted(folder.rglob("*"))
    }


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def _subprocess(code: str, *args, **kwargs):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    return subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        env=env,
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        **kwargs,
    )


# Two runs at once into one directory.


def _argv(kind, finished, out, *extra) -> list[str]:
    return [kind, "--config", str(finished[kind][1]), "--out", str(out), *extra]


@pytest.mark.parametrize(
    "kind, extra", [("tune", ["--force", "--seed", "1"]), ("cohort", ["--force"])]
)
def test_a_run_started_while_one_runs_is_refused_touching_nothing(finished, tmp_path, kind, extra):
    """This process holds the directory as a run does (its lock taken as `check` takes it); a
    second run started into it (`python -m exojax tune --force --seed 1`, `cohort --force`) ends
    with one line naming the holder, exit 2, and every file of the first (bytes and times) as it
    was. Once the holder ends, its lock file is gone."""
    out = _copy(finished, kind, tmp_path)
    directory = run_dir.directory(out) if kind == "tune" else cohort.directory(out)
    with lock.ownership():
        directory.check(resume=False, force=True)
        holder = json.loads((out / lock.LOCK).read_text())
        assert holder["pid"] == os.getpid() and holder["command"] == f"exojax {kind}"
        before = _state(out)
        code = "import sys; from exojax import cli; sys.exit(cli.main(sys.argv[1:]))"
        second = _subprocess(code, *_argv(kind, finished, out, *extra))
        _, err = second.communicate(timeout=300)
        assert second.returncode == 2, err
        line = err.strip()
        assert re.fullmatch(
            rf"exojax: error: {re.escape(str(out))} is in use by pid {os.getpid()} "
            rf"\(exojax {kind}, {STARTED}\); wait for it or choose another --out",
            line,
        ), line
        assert _state(out) == before
    assert not (out / lock.LOCK).exists()
    assert (out / "notes.txt").read_text() == "mine"


# The run started first, in its own process: held in its Z-N stage until the test lets it go.
HOLDER = """
import pathlib, sys, time
from exojax import cli, zn
ready, go = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
real = zn.run_zn

def paused(*args, **kwargs):
    ready.write_text("in Z-N")
    while not go.exists():
        time.sleep(0.05)
    return real(*args, **kwargs)

zn.run_zn = paused
sys.exit(cli.main(sys.argv[3:]))
"""


def test_a_running_tune_refuses_a_forced_tune_and_cohort_and_ends_as_its_own(
    finished, tmp_path, capsys
):
    """`exojax tune --force` runs (in another process, held in Z-N); `tune --force --seed 1`
    and `cohort --force` into its directory meanwhile are each refused in one line naming it,
    exit 2, touching none of its files; then it finishes, exit 0, and its result is its own
    (seed 0)."""
    out = _copy(finished, "tune", tmp_path)
    ready, go = tmp_path / "ready", tmp_path / "go"
    first = _subprocess(HOLDER, ready, go, *_argv("tune", finished, out, "--force"))
    try:
        deadline = time.monotonic() + 240
        while not ready.exists() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready.exists(), first.communicate()[1] if first.poll() is not None else "late"
        before = _state(out)
        in_use = (
            rf"exojax: error: {re.escape(str(out))} is in use by pid {first.pid} "
            rf"\(exojax tune, {STARTED}\); wait for it or choose another --out"
        )
        second_tune = _argv("tune", finished, out, "--force", "--seed", "1")
        for argv in (second_tune, _argv("cohort", finished, out, "--force")):
            assert cli.main(argv) == 2
            line = _one_line(capsys)
            assert re.fullmatch(in_use, line), line
            assert _state(out) == before
        go.write_text("")
        _, err = first.communicate(timeout=300)
    finally:
        first.kill()
        first.wait()
    assert first.returncode == 0, err
    assert json.loads((out / "config.json").read_text())["run"]["seed"] == 0
    assert json.loads((out / "result.json").read_text())["seed"] == 0
    assert not (out / lock.LOCK).exists() and (out / "notes.txt").read_text() == "mine"


def test_two_locks_in_one_directory_one_wins(tmp_path):
    """Two processes taking one new directory's lock at once: exactly one holds it, the other is
    refused naming it."""
    out = tmp_path / "new" / "run"
    code = """
import sys
from exojax.runs import lifecycle, lock, run_dir
with lock.ownership():
    try:
        run_dir.directory(sys.argv[1]).check(resume=False, force=True)
    except lifecycle.RunError as err:
        print("refused", err, flush=True)
        sys.exit(2)
    print("held", flush=True)
    sys.stdin.readline()
"""
    procs = [_subprocess(code, out, stdin=subprocess.PIPE) for _ in range(2)]
    first_lines = [p.stdout.readline().strip() for p in procs]
    for p in procs:
        p.communicate("\n", timeout=60)
    assert sorted(line.split()[0] for line in first_lines) == ["held", "refused"], first_lines
    holder = procs[first_lines.index("held")]
    refused = next(x for x in first_lines if x.startswith("refused"))
    assert f"is in use by pid {holder.pid} (exojax tune, started" in refused
    assert sorted(p.returncode for p in procs) == [0, 2]
    assert not (tmp_path / "new").exists()  # made for the lock, removed as the holder ended


# A lock left by a dead run.


def test_the_lock_of_a_dead_run_is_taken_over(finished, tmp_path, capsys):
    """A lock file left by a run killed with -9 (its pid dead, no OS lock held) does not stop the
    next run: it is taken over (naming the new holder while it runs) and removed at the end."""
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    stale = {
        "pid": int(dead.stdout),
        "host": "here",
        "command": "exojax tune",
        "started": "2026-01-01T00:00:00Z",
    }
    out = tmp_path / "run"
    _write(out, lock.LOCK, json.dumps(stale))
    with run_dir.directory(out).owned():
        holder = json.loads((out / lock.LOCK).read_text())
        assert holder["pid"] == os.getpid() and holder["started"] != stale["started"]
    assert list(out.iterdir()) == []
    _write(out, lock.LOCK, json.dumps(stale))
    assert cli.main(_argv("tune", finished, out)) == 0
    assert (out / "result.json").exists() and not (out / lock.LOCK).exists()


# Runs of another kind.


@pytest.mark.parametrize("manifest", [True, False], ids=["manifest", "before-manifests"])
@pytest.mark.parametrize(
    "kind, argv, theirs",
    [
        ("cohort", ["tune", "--resume"], "a cohort, not a tune: use `exojax cohort --resume`"),
        ("cohort", ["tune", "--force", "--config", "T"], "a cohort, not a tune: use `exojax c"),
        ("tune", ["cohort", "--resume"], "a tune, not a cohort: use `exojax tune --resume`"),
        ("tune", ["cohort", "--force", "--config", "C"], "a tune, not a cohort: use `exojax t"),
    ],
)
def test_a_run_of_another_kind_is_refused(finished, tmp_path, capsys, manifest, kind, argv, theirs):
    """`tune --resume` (no --config) or `tune --force` on a cohort's directory, and `cohort` on a
    tune's, are refused in one line naming both kinds before anything is written, told by the
    manifest or, for a run from before manifests, by its files."""
    out = _copy(finished, kind, tmp_path, manifest)
    configs = {"T": str(finished["tune"][1]), "C": str(finished["cohort"][1])}
    before = _state(out)
    assert cli.main([configs.get(a, a) for a in argv] + ["--out", str(out)]) == 2
    line = _one_line(capsys)
    assert line.startswith(f"exojax: error: {out} holds {theirs}"), line
    assert line.endswith(", or another --out"), line
    assert _state(out) == before


def test_the_comparison_and_the_study_refuse_other_kinds(finished, tmp_path):
    """A comparison's and a methods study's directory refuse a tune's, and each other's."""
    tune_out = _copy(finished, "tune", tmp_path)
    with pytest.raises(lifecycle.RunError, match="holds a tune, not a comparison: use `exojax t"):
        compare.directory(tune_out).check(resume=True, force=False)
    study = tmp_path / "study"
    _write(study, "methods.json", "{}")
    with pytest.raises(
        lifecycle.RunError,
        match="holds a methods study, not a comparison: use `python -m exojax.experiments.methods",
    ):
        compare.directory(study).check(resume=False, force=True)
    comparison = tmp_path / "comparison"
    _write(comparison, "results.json", "{}")
    _write(comparison, "report.md", "")
    with pytest.raises(lifecycle.RunError, match="holds a comparison, not a methods study"):
        methods.directory(comparison).check(resume=False, force=True)


# --force removes exojax's files only.


def test_force_removes_the_files_exojax_wrote_and_no_other(finished, tmp_path):
    """A forced tune over a tune whose manifest lists a file beyond today's (written by
    another exojax version) removes it with the others; the user's notes.txt stays; the new
    run's manifest names its kind and files."""
    out = _copy(finished, "tune", tmp_path)
    manifest = json.loads((out / lifecycle.MANIFEST).read_text())
    assert manifest["kind"] == "tune" and "result.json" in manifest["files"]
    manifest["files"].append("extra.json")
    (out / lifecycle.MANIFEST).write_text(json.dumps(manifest))
    (out / "extra.json").write_text("{}")
    zn_result = json.loads((out / "zn.json").read_text())
    config = cfg.load(finished["tune"][1])
    assert tuning.run(config, out, force=True, stop_after=0, zn_result=zn_result) == {}
    assert not (out / "extra.json").exists() and not (out / "result.json").exists()
    assert (out / "notes.txt").read_text() == "mine"
    written = json.loads((out / lifecycle.MANIFEST).read_text())
    assert written["kind"] == "tune" and written["files"] == list(run_dir.RUN_FILES)
    assert written["exojax"]


# A refused resume names what differs.


def test_a_refused_resume_names_the_key_that_differs(finished, tmp_path, capsys):
    """`tune --resume --particles 4` of a run of 3 particles: one line naming swarm.particles
    and both values, nothing touched."""
    out = _copy(finished, "tune", tmp_path)
    before = _state(out)
    assert cli.main(["tune", "--out", str(out), "--resume", "--particles", "4"]) == 2
    assert _one_line(capsys) == (
        f"exojax: error: {out} was started with another configuration (swarm.particles: 3 in "
        "the run, 4 now); resume it with the same config and options, or --force to start over"
    )
    assert _state(out) == before
