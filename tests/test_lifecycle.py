"""The run directory's lifecycle and the one line for bad input, written once for every command:
refusals before any write, --force removes the run's files only, every user error is one line
and exit status 2."""

import importlib
import json
import logging
import math
import subprocess
import sys

import numpy as np
import pytest

from exojax import config
from exojax.experiments import compare
from exojax.runs import command, lifecycle, run_dir
from exojax.runs.args import OneLineParser, UsageError

FILES = ("result.json", "checkpoints")


def _run(tmp_path, **kwargs) -> lifecycle.RunDir:
    return lifecycle.RunDir(tmp_path / "out", FILES, **kwargs)


def _holding_a_run(tmp_path, **kwargs) -> lifecycle.RunDir:
    run = _run(tmp_path, **kwargs)
    (run.path / "checkpoints").mkdir(parents=True)
    (run.path / "checkpoints" / "3").write_text("state")
    (run.path / "config.json").write_text("{}")
    return run


@pytest.mark.parametrize(
    "resume, force, expect",
    [
        (False, False, "already holds a cohort: pass --resume to continue it or --force"),
        (True, True, "--resume and --force contradict each other: choose one"),
    ],
)
def test_a_run_present_is_refused_unless_asked(tmp_path, resume, force, expect):
    """A directory holding a run is refused without --resume or --force, and with both."""
    run = _holding_a_run(tmp_path, kind="cohort")
    with pytest.raises(lifecycle.RunError, match=expect):
        run.check(resume, force)
    run.check(resume=True, force=False)
    run.check(resume=False, force=True)


def test_nothing_to_resume_is_refused_where_a_run_must_exist(tmp_path):
    """--resume of an empty directory is refused where the kind names its resume file, and
    starts afresh where it names none (a comparison)."""
    with pytest.raises(lifecycle.RunError, match="nothing to resume in .*: it holds no run"):
        _run(tmp_path).check(resume=True, force=False)
    _run(tmp_path, resume_from=None).check(resume=True, force=False)


def test_a_file_in_the_way_is_refused(tmp_path):
    """An --out that is a file is one error, whatever else was asked."""
    (tmp_path / "out").write_text("mine")
    for resume in (False, True):
        with pytest.raises(lifecycle.RunError, match="exists and is not a directory"):
            _run(tmp_path).check(resume, force=False)


def test_article_follows_the_kind(tmp_path):
    """The message reads "an evaluation", "a run"."""
    run = _holding_a_run(tmp_path, kind="evaluation")
    with pytest.raises(lifecycle.RunError, match="already holds an evaluation"):
        run.check(resume=False, force=False)


def test_force_removes_the_runs_files_and_nothing_else(tmp_path):
    """start(force=True) clears exactly the kind's files; a user's own file stays; the new run's
    manifest is written."""
    run = _holding_a_run(tmp_path)
    (run.path / "result.json").write_text("{}")
    (run.path / "notes.txt").write_text("mine")
    run.start(force=True)
    names = sorted(p.name for p in run.path.iterdir())
    assert names == [lifecycle.MANIFEST, "config.json", "notes.txt"]
    fresh = _run(tmp_path / "new")
    fresh.start(force=False)
    assert fresh.path.is_dir() and not fresh.holds_run()


def test_stored_files_round_trip_and_refuse_garbage(tmp_path):
    """write_json keeps strict JSON (+inf as null); read_json refuses what is not an object."""
    run = _run(tmp_path)
    run.start(force=False)
    run.write_json("a.json", {"itae": [1.0, math.inf], "n": 2})
    assert json.loads((run.path / "a.json").read_text()) == {"itae": [1.0, None], "n": 2}
    assert run.read_json("a.json") == {"itae": [1.0, None], "n": 2}
    (run.path / "list.json").write_text("[1]")
    (run.path / "bad.json").write_text("{oops")
    with pytest.raises(lifecycle.RunError, match="its list.json is not a JSON object"):
        run.read_json("list.json")
    with pytest.raises(lifecycle.RunError, match="its bad.json is unreadable"):
        run.read_json("bad.json")
    with pytest.raises(lifecycle.RunError, match="its missing.json is unreadable"):
        run.read_json("missing.json")


def test_checkpoints_are_saved_and_closed(tmp_path):
    """The checkpoints context finishes its saves on the way out: the next one restores them."""
    run = _run(tmp_path)
    run.start(force=False)
    state = {"x": np.arange(3.0)}
    with run.checkpoints() as checkpoints:
        checkpoints.save(0, state, {"best": [1.0]})
    with run.checkpoints() as checkpoints:
        assert checkpoints.latest() == 0
        restored, history = checkpoints.restore(0, state)
    np.testing.assert_array_equal(restored["x"], state["x"])
    assert history == {"best": [1.0]}


def test_the_tune_and_the_comparison_share_the_lifecycle(tmp_path):
    """`tune`'s and the comparison's refusals are the one RunDir's, with their own files."""
    for directory, kind in ((run_dir.directory, "run"), (compare.directory, "comparison")):
        out = tmp_path / kind
        out.mkdir()
        (out / directory(out).files[0]).write_text("{}")
        with pytest.raises(lifecycle.RunError, match=f"already holds a {kind}"):
            directory(out).check(resume=False, force=False)
    assert issubclass(compare.CompareError, lifecycle.RunError)
    assert run_dir.RunError is lifecycle.RunError


def _failing(err: BaseException):
    def main(argv):
        assert argv == ["--x"]
        raise err

    return main


@pytest.mark.parametrize(
    "err, line",
    [
        (config.ConfigError("c.toml: unknown key a"), "exojax cmd: error: c.toml: unknown key a"),
        (lifecycle.RunError("out holds a run"), "exojax cmd: error: out holds a run"),
        (UsageError("prog: bad flag"), "exojax cmd: error: prog: bad flag"),
        (UsageError("exojax tune: --config is required"), "exojax tune: error: --config is"),
        (
            FileNotFoundError(2, "No such file or directory", "x.csv"),
            "exojax cmd: error: No such file or directory: x.csv",
        ),
    ],
)
def test_user_errors_are_one_line_and_exit_2(capsys, err, line):
    """Every kind of bad input is one line on stderr naming the command, and exit status 2."""
    assert command.run_command(_failing(err), ["--x"], command="exojax cmd") == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(line), captured.err
    assert captured.out == ""


def test_parser_errors_and_a_commands_own_errors_are_one_line(capsys):
    """A OneLineParser's refusal and an error class the command adds are one line too."""

    class CohortError(ValueError):
        pass

    def main(argv):
        p = OneLineParser(prog="exojax cohort")
        p.add_argument("--n", type=int)
        args = p.parse_args(argv)
        raise CohortError(f"a cohort of {args.n} leaves no one to train on")

    assert command.run_command(main, ["--n", "x"], command="exojax") == 2
    assert "exojax cohort: error: argument --n: invalid int value" in capsys.readouterr().err
    with pytest.raises(CohortError):
        command.run_command(main, ["--n", "1"], command="exojax")
    assert command.run_command(main, ["--n", "1"], command="exojax", errors=(CohortError,)) == 2
    assert capsys.readouterr().err == "exojax: error: a cohort of 1 leaves no one to train on\n"


def test_a_bug_keeps_its_traceback_and_the_status_passes_through():
    """What is not bad input propagates; a command's own status comes back unchanged."""
    with pytest.raises(ZeroDivisionError):
        command.run_command(_failing(ZeroDivisionError()), ["--x"], command="exojax cmd")
    assert command.run_command(lambda argv: 1, None, command="exojax cmd") == 1


def test_interrupt_is_one_line_and_130_where_a_hint_is_given(capsys):
    """Ctrl-C is `<command>: interrupted (<hint>)` and status 130; without a hint it propagates."""
    stop = _failing(KeyboardInterrupt())
    assert command.run_command(stop, ["--x"], command="exojax", interrupted="resume it") == 130
    assert capsys.readouterr().err == "exojax: interrupted (resume it)\n"
    with pytest.raises(KeyboardInterrupt):
        command.run_command(stop, ["--x"], command="exojax")


def test_every_user_error_named_exists():
    """Each (module, class) of USER_ERRORS names a real exception class: a rename cannot
    silently turn bad input back into a traceback."""
    for module, name in command.USER_ERRORS:
        cls = getattr(importlib.import_module(module), name)
        assert issubclass(cls, Exception), (module, name)


def test_user_errors_import_nothing():
    """Asking for the user errors imports no module (a bad MUJOCO_GL fails MuJoCo's import)."""
    code = (
        "import sys; from exojax.runs import command; command.user_errors(); "
        "print(sorted(m for m in sys.modules if m.startswith('exojax')), 'mujoco' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    loaded = "['exojax', 'exojax.core', 'exojax.core.joints', 'exojax.runs', 'exojax.runs.args', "
    loaded += "'exojax.runs.command', 'exojax.runs.lock'] False"
    assert out.strip() == loaded


@pytest.mark.parametrize("waiting_in", ["close", "save"])
def test_ctrl_c_while_a_save_finishes_is_not_logged(tmp_path, caplog, waiting_in):
    """Ctrl-C while orbax waits for a pending save (in close, or in the next save): the
    KeyboardInterrupt goes on to the command's one line, with no ERROR record (orbax's traceback)
    on the way, and the checkpoint saved before it still restores."""
    from exojax.runs import checkpoint  # noqa: PLC0415

    state = {"x": np.arange(3.0)}
    store = checkpoint.Checkpoints(tmp_path / "checkpoints")
    store.save(0, state, {"best": [1.0]})
    # The save still finishing when Ctrl-C lands: orbax's thread, alive, its join interrupted.
    thread = store._manager._finalize_thread.get_not_none()
    thread.is_alive = lambda: True

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    thread.join = interrupted

    caplog.set_level(logging.INFO)
    with pytest.raises(KeyboardInterrupt):
        if waiting_in == "close":
            store.close()
        else:
            store.save(1, state, {"best": [0.5]})
    del thread.is_alive, thread.join
    store.close()
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR] == []
    store = checkpoint.Checkpoints(tmp_path / "checkpoints")
    assert store.latest() == 0
    np.testing.assert_array_equal(store.restore(0, state)[0]["x"], state["x"])
    store.close()
