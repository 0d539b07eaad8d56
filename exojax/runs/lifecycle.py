"""A run directory's lifecycle (refuse, force, resume, checkpoint) and the one line for bad input.

Every command that writes a run directory (`exojax tune`, `exojax cohort`,
`exojax.experiments.compare`, and any new one) goes through `RunDir`; every entry point ends
through `run_command`, so that bad input is one line on stderr and exit status 2, never a
traceback, whatever module raised it.

A new command, start to end::

    from exojax import lifecycle
    from exojax.args import OneLineParser

    FILES = ("config.json", "zn.json", "cohort.json", "report.md", "checkpoints")

    def _main(argv) -> int:
        args = parser().parse_args(argv)  # OneLineParser: a bad flag is a UsageError
        run = lifecycle.RunDir(args.out, FILES, kind="cohort")
        run.check(args.resume, args.force)  # refusals, before anything is written
        config = load_and_check_everything(args)  # bad input raises here, still before a write
        with run.starting(args.resume):  # --force: the old run's files set aside, not deleted
            if not args.resume:
                run.write_json("config.json", config_dict)
            zn_result = first_stage(run.path)  # bad input seen only now: the old run put back
        # past the first stage: the old run's files are deleted
        with run.checkpoints() as checkpoints:  # exojax.checkpoint.Checkpoints, closed after
            ...
        run.write_json("cohort.json", results)  # +inf as null: strict JSON
        return 0

    def main(argv=None) -> int:
        return lifecycle.run_command(
            _main, argv, command="exojax cohort", interrupted="continue with --resume"
        )

`run_command` maps every user error (`user_errors()`: bad flags, config, gains, gait file, model,
run directory, Z-N, scenarios; plus the `errors` a command adds) and an OSError (a folder that
cannot be made, a file in the way) to `<command>: error: <message>` and exit status 2, and
Ctrl-C to `<command>: interrupted (<hint>)` and 130. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import pathlib
import shutil
import sys
from collections.abc import Callable, Iterator, Sequence

from exojax.runs import jsonio
from exojax.runs.args import UsageError

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

# The exceptions that mean bad input, by module and name rather than imported: an error whose
# module was never imported cannot have been raised, and importing one here could itself fail
# (MuJoCo reads MUJOCO_GL once, at import, and refuses a bad value with a RuntimeError).
USER_ERRORS = (
    ("exojax.runs.args", "UsageError"),
    ("exojax.config", "ConfigError"),
    ("exojax.core.gainset", "GainsError"),
    ("exojax.body.gait_file", "GaitError"),
    ("exojax.body.model", "ModelError"),
    ("exojax.runs.lifecycle", "RunError"),
    ("exojax.zn", "ZNError"),
    ("exojax.engines.scenarios", "ScenarioError"),
    ("exojax.experiments.render", "RenderError"),
)


# The hidden folder, inside a run directory, where a new run keeps the files of the run it
# replaces until its first stage has succeeded (`RunDir.starting`).
SET_ASIDE = ".replaced"


class RunError(ValueError):
    """A run directory that cannot be used as asked; one line for the user."""


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A run directory and the files a run of one kind writes there.

    Attributes:
        path: the directory (`--out`).
        files: the names (files or folders) a run of this kind writes: one of them present means
            the directory holds a run, and `--force` removes exactly these, nothing else.
            `SET_ASIDE` is added to them: a replaced run kept there is part of the run.
        kind: the run's name in messages ("run", "comparison", ...).
        resume_from: the file a run has written once it can be resumed; `--resume` without it
            is refused. None: a resume of a directory with no run starts a fresh one.
    """

    path: pathlib.Path
    files: Sequence[str]
    kind: str = "run"
    resume_from: str | None = "config.json"

    def __post_init__(self):
        object.__setattr__(self, "path", pathlib.Path(self.path))
        if SET_ASIDE not in self.files:
            object.__setattr__(self, "files", (*self.files, SET_ASIDE))

    def holds_run(self) -> bool:
        """Whether the directory holds (part of) a run of this kind."""
        return self.path.is_dir() and any((self.path / f).exists() for f in self.files)

    def check(self, resume: bool, force: bool) -> None:
        """Refuse to overwrite a run unless asked, or to resume what is not there. Writes nothing.

        Raises:
            RunError: --resume with --force; a path that is a file; --resume with no run to
                resume (where `resume_from` is set); a run present without --resume or --force.
        """
        out, article = self.path, "an" if self.kind[:1] in "aeiou" else "a"
        if resume and force:
            raise RunError("--resume and --force contradict each other: choose one")
        if out.exists() and not out.is_dir():
            raise RunError(f"{out} exists and is not a directory")
        if resume and self.resume_from is not None and not (out / self.resume_from).exists():
            raise RunError(f"nothing to resume in {out}: it holds no {self.kind}")
        if self.holds_run() and not (resume or force):
            raise RunError(
                f"{out} already holds {article} {self.kind}: pass --resume to continue it or "
                "--force to start over"
            )

    def clear(self) -> None:
        """Remove the run's files (`files`) and only those: a user's own files stay."""
        for name in self.files:
            _remove(self.path / name)

    def start(self, force: bool) -> None:
        """Make the directory ready to write: cleared first with `force`, then created. Call it
        after `check` and after every other input is checked, so bad input writes nothing. A
        command whose first stage can still refuse the run once it has written starts with
        `starting` instead."""
        if force:
            self.clear()
        self.path.mkdir(parents=True, exist_ok=True)

    @contextlib.contextmanager
    def starting(self, resume: bool, errors: Sequence[type[Exception]] = ()) -> Iterator[None]:
        """A run's start up to the end of its first stage, undone where that stage refuses it.

        Some bad input shows only once a run has begun writing (Z-N finds no sustained
        oscillation after config.json and run.json are written), too late for `check`. So a new
        run does not clear the run it replaces (`--force`): it moves that run's files into
        `SET_ASIDE`. Where the block raises a user error (`user_errors(errors)`), the files it
        wrote are removed and the old ones moved back: the directory is as it was, and a folder
        this call created is removed again. Once the block ends, the old files are deleted.

        Ctrl-C, a kill or a bug in the block leaves both: the new run resumes as any interrupted
        run does, and its old files stay in `SET_ASIDE` until the next start or resume gets past
        its first stage, or `--force` clears them. A resume sets nothing aside: its first stage
        failing leaves the run as it was.

        Call it after `check` and every other check of the input, in place of `start`.

        Args:
            resume: the run present is continued, not replaced.
            errors: the command's own exception classes for bad input, beyond `user_errors()`.

        Raises:
            OSError: the directory cannot be made, or the old files cannot be moved.
        """
        if resume:
            yield
            self._drop_set_aside()
            return
        created = [p for p in (self.path, *self.path.parents) if not p.exists()]
        self.path.mkdir(parents=True, exist_ok=True)
        # Files a start interrupted earlier set aside were replaced by the run present: it is
        # that run which the new one replaces, and which is put back if the new one is refused.
        self._drop_set_aside()
        present = [name for name in self.files if (self.path / name).exists()]
        if present:
            (self.path / SET_ASIDE).mkdir()
            for name in present:
                (self.path / name).rename(self.path / SET_ASIDE / name)
        try:
            yield
        except Exception as err:
            if isinstance(err, user_errors(errors)):
                self._put_back(created)
            raise
        self._drop_set_aside()

    def _put_back(self, created: Sequence[pathlib.Path]) -> None:
        """Undo a refused start: the new run's files removed, the set-aside ones moved back, the
        folders the start made (`created`, innermost first) removed where they are empty."""
        aside = self.path / SET_ASIDE
        for name in self.files:
            if name != SET_ASIDE:
                _remove(self.path / name)
        if aside.is_dir():
            for entry in aside.iterdir():
                entry.rename(self.path / entry.name)
            aside.rmdir()
        for folder in created:
            with contextlib.suppress(OSError):  # a user's own file put there meanwhile
                folder.rmdir()

    def _drop_set_aside(self) -> None:
        shutil.rmtree(self.path / SET_ASIDE, ignore_errors=True)

    def read_json(self, name: str) -> dict:
        """A JSON object the run wrote earlier (to resume it).

        Raises:
            RunError: the file is missing, unreadable, not JSON or not an object.
        """
        try:
            value = json.loads((self.path / name).read_text())
        except (OSError, ValueError) as err:
            raise RunError(f"cannot resume {self.path}: its {name} is unreadable ({err})") from None
        if not isinstance(value, dict):
            raise RunError(f"cannot resume {self.path}: its {name} is not a JSON object")
        return value

    def write_json(self, name: str, value) -> None:
        """`value` as strict JSON (a non-finite float as null), indented, into `name`."""
        jsonio.write_json(self.path / name, value)

    @contextlib.contextmanager
    def checkpoints(self, name: str = "checkpoints") -> Iterator:
        """The run's `exojax.runs.checkpoint.Checkpoints` in folder `name`, closed (its pending saves
        finished) on the way out, also when the run stops with an error or Ctrl-C."""
        from exojax.runs import checkpoint  # noqa: PLC0415  (orbax loads only where a run checkpoints)

        store = checkpoint.Checkpoints(self.path / name)
        try:
            yield store
        finally:
            store.close()


def _remove(path: pathlib.Path) -> None:
    """A file or a folder (with what it holds), where it exists."""
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def user_errors(extra: Sequence[type[Exception]] = ()) -> tuple[type[Exception], ...]:
    """The exception classes that mean bad input (those of `USER_ERRORS` already imported, and
    `extra`): reported in one line with exit status 2, no traceback."""
    known = tuple(
        getattr(sys.modules[module], name) for module, name in USER_ERRORS if module in sys.modules
    )
    return (*known, *extra)


def error_line(command: str, err: BaseException) -> str:
    """`<command>: error: <message>`; a usage error whose message names its own command
    (`exojax tune: --config is required`) reads `exojax tune: error: --config is required`."""
    if isinstance(err, OSError):
        return f"{command}: error: {err.strerror or err}: {err.filename or ''}".rstrip(": ")
    text = str(err)
    named, _, rest = text.partition(": ")
    if isinstance(err, UsageError) and named.startswith("exojax ") and rest:
        return f"{named}: error: {rest}"
    return f"{command}: error: {text}"


def run_command(
    main: Callable[[list[str] | None], int],
    argv: list[str] | None,
    *,
    command: str,
    interrupted: str | None = None,
    errors: Sequence[type[Exception]] = (),
) -> int:
    """`main(argv)`'s exit status, with bad input as one line on stderr and status 2.

    Args:
        main: the command itself: parses `argv` and runs; returns its exit status.
        argv: the arguments (None: sys.argv[1:], as argparse takes it).
        command: the name the error line starts with ("exojax", "exojax compare").
        interrupted: the hint printed on Ctrl-C (`<command>: interrupted (<hint>)`, status 130);
            None lets the KeyboardInterrupt through.
        errors: the command's own exception classes for bad input, beyond `user_errors()`.

    Returns:
        `main`'s status, 2 for bad input (and for an OSError), 130 when interrupted.
    """
    try:
        return main(argv)
    except Exception as err:
        if not isinstance(err, (*user_errors(errors), OSError)):
            raise
        print(error_line(command, err), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        if interrupted is None:
            raise
        print(f"{command}: interrupted ({interrupted})", file=sys.stderr)
        return EXIT_INTERRUPTED
