"""A run's start, up to the end of its first stage: refused there (Z-N finds no sustained
oscillation), the directory is left as it was, a run `--force` replaces included, for `exojax
tune` and `exojax cohort` alike (`lifecycle.RunDir.starting`); and a cohort's resume refuses
patients files that changed."""

import json
import shutil

import pytest

from exojax import cli, tuning, zn
from exojax import config as cfg
from exojax.cohort import pipeline as cohort
from exojax.runs import lifecycle

TINY = "[run]\nsteps = 100\nbackend = 'mujoco'\n[swarm]\nparticles = 3\niterations = 1\n"
# Z-N settings whose search gives up at Kp = 0.4, long before the joints oscillate.
NO_OSCILLATION = "[zn]\nrung = 0.001\ncandidates = 2\nmax_rungs = 2\n"
PATIENTS = "id,height,mass\na,1.62,58\nb,1.80,85\n"
HELD = "id,height,mass\nc,1.70,66\n"
FILES = ("config.json", "result.json", "checkpoints")


def _snapshot(folder) -> dict:
    """Every file's bytes (a folder: None) under `folder`, hidden ones included, by path."""
    return {
        str(p.relative_to(folder)): p.read_bytes() if p.is_file() else None
        for p in sorted(folder.rglob("*"))
    }


def _write(folder, name: str, text: str):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)
    return folder / name


def _cohort_config(folder, extra: str = ""):
    """A tiny cohort (two training patients, one held out, per-patient tunes) in `folder`."""
    _write(folder, "patients.csv", PATIENTS)
    _write(folder, "held.csv", HELD)
    cohort_table = (
        "[cohort]\nfile = 'patients.csv'\nholdout_file = 'held.csv'\nmodes = ['per_patient']\n"
    )
    return _write(folder, f"cohort{len(extra)}.toml", TINY + cohort_table + extra)


# Each subject's Z-N computed once for the module (conftest.zn_once).
pytestmark = pytest.mark.usefixtures("zn_once")


@pytest.fixture(scope="module")
def finished_tune(tmp_path_factory):
    """A finished tiny tune: its directory, and the config files it and a failing one read."""
    folder = tmp_path_factory.mktemp("tune")
    good, failing = (
        _write(folder, "good.toml", TINY),
        _write(folder, "bad.toml", TINY + NO_OSCILLATION),
    )
    out = folder / "run"
    assert cli.main(["tune", "--config", str(good), "--out", str(out)]) == 0
    return out, good, failing


@pytest.fixture(scope="module")
def finished_cohort(tmp_path_factory):
    """A finished tiny cohort: its directory, and the config files it and a failing one read."""
    folder = tmp_path_factory.mktemp("cohort")
    good, failing = _cohort_config(folder), _cohort_config(folder, NO_OSCILLATION)
    out = folder / "out"
    assert cli.main(["cohort", "--config", str(good), "--out", str(out)]) == 0
    return out, good, failing


def _copy(run, tmp_path):
    """The run copied (bytes and times), with a file of the user's own beside it."""
    copy = shutil.copytree(run, tmp_path / "copy")
    (copy / "notes.txt").write_text("mine")
    return copy


def _refused_by_zn(capsys) -> None:
    err = capsys.readouterr().err.strip()
    assert err.startswith("exojax: error: no sustained oscillation") and "\n" not in err, err


# The mechanism itself, on a RunDir of made-up files (no simulation).


def _holding_a_run(tmp_path) -> lifecycle.RunDir:
    run = lifecycle.RunDir(tmp_path / "out", FILES)
    _write(run.path / "checkpoints" / "3", "state", "old state")
    _write(run.path, "result.json", "{old}")
    _write(run.path, "notes.txt", "mine")
    return run


def _new_files(run: lifecycle.RunDir) -> None:
    _write(run.path, "config.json", "{new}")
    _write(run.path / "checkpoints", "tmp", "new state")


def test_a_refused_start_puts_the_old_run_back(tmp_path):
    """A user error in the first stage: the new files go, the old ones come back byte for byte,
    and the set-aside folder with them."""
    run = _holding_a_run(tmp_path)
    before = _snapshot(run.path)
    with pytest.raises(cfg.ConfigError), run.starting(resume=False):
        assert not (run.path / "result.json").exists()
        assert (run.path / lifecycle.SET_ASIDE / "result.json").read_text() == "{old}"
        assert (run.path / "notes.txt").exists()  # a user's own file is never moved
        _new_files(run)
        raise cfg.ConfigError("refused")
    assert _snapshot(run.path) == before


def test_a_refused_start_in_a_new_directory_leaves_none(tmp_path):
    """A directory the start made is removed again (every level it made); one that existed, empty,
    stays empty."""
    fresh = lifecycle.RunDir(tmp_path / "new" / "out", FILES)
    with pytest.raises(lifecycle.RunError), fresh.starting(resume=False):
        _new_files(fresh)
        raise lifecycle.RunError("refused")
    assert list(tmp_path.iterdir()) == []
    empty = lifecycle.RunDir(tmp_path / "empty", FILES)
    empty.path.mkdir()
    with pytest.raises(lifecycle.RunError), empty.starting(resume=False):
        _new_files(empty)
        raise lifecycle.RunError("refused")
    assert list(empty.path.iterdir()) == []


def test_a_start_past_its_first_stage_deletes_the_old_run(tmp_path):
    """Once the block ends, the replaced run's files are gone; the new ones and the user's stay."""
    run = _holding_a_run(tmp_path)
    with run.starting(resume=False):
        _new_files(run)
    names = sorted(p.name for p in run.path.iterdir())
    assert names == [lifecycle.MANIFEST, "checkpoints", "config.json", "notes.txt"]
    assert (run.path / "checkpoints" / "tmp").read_text() == "new state"


@pytest.mark.parametrize("stop", [KeyboardInterrupt, ZeroDivisionError])
def test_an_interrupted_start_keeps_both_until_a_start_gets_past(tmp_path, stop):
    """Ctrl-C (or a bug) in the first stage leaves the new run as written and the old one set
    aside, seen as part of the run; a resume past the first stage deletes the old one, as does
    --force (clear)."""
    run = _holding_a_run(tmp_path)
    with pytest.raises(stop), run.starting(resume=False):
        _new_files(run)
        raise stop
    assert (run.path / "config.json").read_text() == "{new}"
    assert (run.path / lifecycle.SET_ASIDE / "result.json").read_text() == "{old}"
    with run.starting(resume=True):
        pass
    assert not (run.path / lifecycle.SET_ASIDE).exists()
    assert (run.path / "config.json").read_text() == "{new}"
    (run.path / "config.json").unlink()
    shutil.rmtree(run.path / "checkpoints")
    (run.path / lifecycle.SET_ASIDE).mkdir()  # what is left once only the set-aside run remains
    assert run.holds_run()
    run.clear()
    assert not run.holds_run() and (run.path / "notes.txt").exists()


def test_a_second_refused_start_restores_the_interrupted_run(tmp_path):
    """After an interrupted start, a refused one puts back the run it found (the interrupted
    one, resumable); the run that one had replaced is dropped, as a start would."""
    run = _holding_a_run(tmp_path)
    with pytest.raises(KeyboardInterrupt), run.starting(resume=False):
        _new_files(run)
        raise KeyboardInterrupt
    with pytest.raises(lifecycle.RunError), run.starting(resume=False):
        _write(run.path, "config.json", "{third}")
        raise lifecycle.RunError("refused")
    assert (run.path / "config.json").read_text() == "{new}"
    assert not (run.path / lifecycle.SET_ASIDE).exists()


def _assert_forced_refusal_keeps(command, out, failing, tmp_path, capsys) -> None:
    """`command --config failing --force` over a copy of the finished run in `out`: exit 2, the
    Z-N refusal's one line, and every file of the copy byte for byte as before."""
    copy = _copy(out, tmp_path)
    before = _snapshot(copy)
    assert cli.main([*command, "--config", str(failing), "--out", str(copy), "--force"]) == 2
    _refused_by_zn(capsys)
    assert _snapshot(copy) == before


# exojax tune


def test_tune_refused_by_zn_with_force_leaves_the_finished_run_as_it_was(
    finished_tune, tmp_path, capsys
):
    """--force with Z-N settings that find no oscillation: exit 2, one line, and every file of
    the finished run (and the user's own) byte for byte as before."""
    out, _, failing = finished_tune
    _assert_forced_refusal_keeps(["tune"], out, failing, tmp_path, capsys)


def test_tune_refused_by_zn_in_a_new_directory_leaves_none_and_a_retry_starts(
    finished_tune, tmp_path, capsys
):
    """The same in a directory the tune would make: no directory left, so a retry with good
    settings starts without --force."""
    out, good, failing = finished_tune
    fresh = tmp_path / "new" / "run"
    assert cli.main(["tune", "--config", str(failing), "--out", str(fresh)]) == 2
    _refused_by_zn(capsys)
    assert not (tmp_path / "new").exists()
    zn_result = json.loads((out / "zn.json").read_text())
    assert tuning.run(cfg.load(good), fresh, stop_after=0, zn_result=zn_result) == {}
    assert (fresh / "zn.json").exists() and (fresh / "config.json").exists()


def test_a_forced_tune_leaves_no_set_aside_folder(finished_tune, tmp_path):
    """A --force whose first stage succeeds deletes the replaced run's files."""
    out, good, _ = finished_tune
    copy = _copy(out, tmp_path)
    zn_result = json.loads((out / "zn.json").read_text())
    assert tuning.run(cfg.load(good), copy, force=True, stop_after=0, zn_result=zn_result) == {}
    assert not (copy / lifecycle.SET_ASIDE).exists()
    assert not (copy / "result.json").exists() and (copy / "zn.json").exists()
    assert (copy / "notes.txt").read_text() == "mine"


def test_a_tune_interrupted_in_zn_resumes_and_then_drops_the_old_run(
    finished_tune, tmp_path, monkeypatch, capsys
):
    """Ctrl-C during Z-N of a --force: the new run is resumable (the old one kept aside until
    then), and the resume past Z-N deletes the old one."""
    out, good, _ = finished_tune

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    copy = _copy(out, tmp_path)
    monkeypatch.setattr(zn, "run_zn", interrupted)
    assert cli.main(["tune", "--config", str(good), "--out", str(copy), "--force"]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert (copy / "config.json").exists() and not (copy / "zn.json").exists()
    assert (copy / lifecycle.SET_ASIDE / "result.json").exists()
    monkeypatch.undo()
    zn_result = json.loads((out / "zn.json").read_text())
    assert tuning.run(cfg.load(good), copy, resume=True, stop_after=0, zn_result=zn_result) == {}
    assert not (copy / lifecycle.SET_ASIDE).exists() and (copy / "zn.json").exists()


# exojax cohort


def test_cohort_refused_by_zn_leaves_the_directory_as_it_was(finished_cohort, tmp_path, capsys):
    """A cohort: --force over a finished one with Z-N settings that find no oscillation leaves
    every file as it was; in a new directory it leaves none, and a retry starts without --force."""
    out, good, failing = finished_cohort
    _assert_forced_refusal_keeps(["cohort"], out, failing, tmp_path, capsys)
    fresh = tmp_path / "new"
    assert cli.main(["cohort", "--config", str(failing), "--out", str(fresh)]) == 2
    _refused_by_zn(capsys)
    assert not fresh.exists()
    assert cohort.run(cfg.load(good), fresh, stop_after=0) == {}
    assert (fresh / "patients" / "c" / "zn.json").exists()
    assert not (fresh / lifecycle.SET_ASIDE).exists()


def test_cohort_resume_refuses_a_changed_patients_file(tmp_path, capsys):
    """A patients file (training or held out) edited between an interrupt and --resume: one line,
    exit 2, nothing touched. A run recorded before the patients files were digested resumes."""
    config_path = _cohort_config(tmp_path)
    out = tmp_path / "out"
    assert cohort.run(cfg.load(config_path), out, stop_after=0) == {}
    for name, edited in (
        ("patients.csv", PATIENTS.replace("1.62,58", "1.90,95")),
        ("held.csv", HELD.replace("1.70", "1.71")),
    ):
        original = (tmp_path / name).read_text()
        (tmp_path / name).write_text(edited)
        before = _snapshot(out)
        argv = ["cohort", "--config", str(config_path), "--out", str(out), "--resume"]
        assert cli.main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert err == (
            f"exojax: error: {tmp_path / name} has changed since the run in {out} started: "
            "restore it, or --force to start over"
        )
        assert _snapshot(out) == before
        (tmp_path / name).write_text(original)
    record = json.loads((out / "run.json").read_text())
    assert {str(tmp_path / "patients.csv"), str(tmp_path / "held.csv")} <= set(record["inputs"])
    del record["inputs"]  # as a run recorded before the digests of the patients files
    (out / "run.json").write_text(json.dumps(record))
    assert cohort.run(cfg.load(config_path), out, resume=True, stop_after=0) == {}
