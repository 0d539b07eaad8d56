"""A run directory's lifecycle (refuse, force, resume, checkpoint) and its kinds.

Every command that writes a run directory (`exojax tune`, `exojax cohort`,
`exojax.experiments.compare`, and any new one) goes through `RunDir`; every entry point ends
through `exojax.runs.command.run_command`, so that bad input is one line on stderr and exit
status 2, never a traceback, whatever module raised it.

A run directory has one writer: `check` (and `start`, `starting`, for a command that skips
`check`) takes its lock (`exojax.runs.lock`) before it refuses or removes anything, held until
the command ends (`command.run_command`), so a second run into the directory meanwhile is
refused in one line naming the holder, touching nothing.

Every run records its kind first, in DIR/.exojax-run.json (kind, the files it writes, exojax's
version); `check` refuses a directory holding a run of another kind, told by that manifest or,
for a run from before it, by its files (`kind_on_disk`).

A new command, start to end::

    from exojax.runs import command, lifecycle
    from exojax.runs.args import OneLineParser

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
        with run.checkpoints() as checkpoints:  # exojax.runs.checkpoint.Checkpoints, closed after
            ...
        run.write_json("cohort.json", results)  # +inf as null: strict JSON
        return 0

    def main(argv=None) -> int:
        return command.run_command(
            _main, argv, command="exojax cohort", interrupted="continue with --resume"
        )
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import pathlib
import shutil
import sys
from collections.abc import Iterator, Sequence

from exojax.runs import jsonio, lock
from exojax.runs.command import user_errors

# The hidden folder, inside a run directory, where a new run keeps the files of the run it
# replaces until its first stage has succeeded (`RunDir.starting`).
SET_ASIDE = ".replaced"
# The manifest every run writes first: its kind, its files and exojax's version.
MANIFEST = ".exojax-run.json"

# The kinds of run a directory holds (as a manifest records them): the command named in the
# lock's holder, and the one that resumes such a run.
COMMANDS = {
    "tune": ("exojax tune", "exojax tune"),
    "cohort": ("exojax cohort", "exojax cohort"),
    "comparison": ("exojax compare", "python -m exojax.experiments.compare"),
    "methods study": ("exojax methods", "python -m exojax.experiments.methods"),
}
# RunDir.kind in messages -> the kind a manifest records ("a run" is what a tune's messages say).
_KIND_NAMES = {"run": "tune"}


class RunError(ValueError):
    """A run directory that cannot be used as asked; one line for the user."""


@dataclasses.dataclass(frozen=True)
class RunDir:
    """A run directory and the files a run of one kind writes there.

    Attributes:
        path: the directory (`--out`).
        files: the names (files or folders) a run of this kind writes: one of them present means
            the directory holds a run, and `--force` removes exactly these (with the run's
            `MANIFEST` and the files it lists), nothing else. `SET_ASIDE` is added to them: a
            replaced run kept there is part of the run.
        kind: the run's name in messages ("run" for a tune, "cohort", "comparison", ...);
            its manifest records it as `kind_name`.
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

    @property
    def kind_name(self) -> str:
        """The kind as a manifest records it and the kind refusals name it ("tune", "cohort")."""
        return _KIND_NAMES.get(self.kind, self.kind)

    def holds_run(self) -> bool:
        """Whether the directory holds (part of) a run of this kind."""
        return self.path.is_dir() and any((self.path / f).exists() for f in self.files)

    def check(self, resume: bool, force: bool) -> None:
        """Refuse to overwrite a run unless asked, to resume what is not there, to write into a
        directory another run is writing, or to replace or resume a run of another kind.

        Within a command (`run_command`, `ownership`) it first takes the directory's lock, held
        until the command ends; it writes nothing else (a directory made for the lock is removed
        again when the command ends, where nothing else was written there).

        Raises:
            RunError: --resume with --force; a path that is a file; the directory in use by
                another process; a run of another kind there; --resume with no run to resume
                (where `resume_from` is set); a run present without --resume or --force.
        """
        out, article = self.path, _article(self.kind)
        if resume and force:
            raise RunError("--resume and --force contradict each other: choose one")
        if out.exists() and not out.is_dir():
            raise RunError(f"{out} exists and is not a directory")
        nothing = f"nothing to resume in {out}: it holds no {self.kind}"
        if resume and self.resume_from is not None and not out.exists():
            raise RunError(nothing)
        self._lock()
        self._check_kind()
        if resume and self.resume_from is not None and not (out / self.resume_from).exists():
            raise RunError(nothing)
        if self.holds_run() and not (resume or force):
            raise RunError(
                f"{out} already holds {article} {self.kind}: pass --resume to continue it or "
                "--force to start over"
            )

    def kind_on_disk(self) -> str | None:
        """The kind of run the directory holds: its manifest's, else told by the files of a run
        from before manifests (cohort.json, schedule.json or patients/: a cohort; methods.json: a
        methods study; results.json and report.md, or runs/ or batch/: a comparison; result.json,
        zn.json or history.json: a tune); None where neither tells."""
        manifest = self._manifest()
        if manifest is not None:
            return manifest["kind"]
        if not self.path.is_dir():
            return None
        names = {entry.name for entry in self.path.iterdir()}
        if names & {"cohort.json", "schedule.json", "patients"}:
            return "cohort"
        if "methods.json" in names or any(
            (self.path / problem / "settings.json").exists() for problem in ("paper", "hardware")
        ):
            return "methods study"
        if {"results.json", "report.md"} <= names or names & {"zn_wall.json", "runs", "batch"}:
            return "comparison"
        if names & {"result.json", "zn.json", "history.json", "gains.yaml"}:
            return "tune"
        return None

    def _check_kind(self) -> None:
        theirs, ours = self.kind_on_disk(), self.kind_name
        if theirs is None or theirs == ours:
            return
        how = (
            f"use `{COMMANDS[theirs][1]} --resume`, or another --out"
            if theirs in COMMANDS
            else "choose another --out"
        )
        raise RunError(
            f"{self.path} holds {_article(theirs)} {theirs}, not {_article(ours)} {ours}: {how}"
        )

    def _manifest(self) -> dict | None:
        """The directory's manifest, where it has a readable one naming a kind."""
        try:
            manifest = json.loads((self.path / MANIFEST).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(manifest, dict) or not isinstance(manifest.get("kind"), str):
            return None
        return manifest

    def _owned(self) -> list[str]:
        """The names exojax wrote here: the kind's files and those the manifest of a run of
        this kind lists (plain names only: a manifest cannot point outside the directory)."""
        names = [*self.files, MANIFEST]
        manifest = self._manifest()
        if manifest is not None and manifest["kind"] == self.kind_name:
            listed = manifest.get("files")
            for name in listed if isinstance(listed, list) else ():
                if _plain_name(name) and name not in names and name != lock.LOCK:
                    names.append(name)
        return names

    def _write_manifest(self) -> None:
        """The run's manifest, the first file a run writes (none in a directory of a run this
        process holds: that run's manifest covers it)."""
        if lock.held_above(self.path):
            return
        files = [name for name in self.files if name != SET_ASIDE]
        jsonio.write_json(
            self.path / MANIFEST, {"kind": self.kind_name, "files": files, "exojax": _version()}
        )

    def _lock(self) -> None:
        """Take the directory's lock for the rest of the command (`lock.ownership`); nothing
        outside one, nor where this process holds the directory or one above it.

        Raises:
            RunError: another process holds the directory (or one above it).
            OSError: the directory cannot be made.
        """
        if not lock.active() or lock.held(self.path):
            return
        command = COMMANDS.get(self.kind_name, (f"exojax {self.kind}",))[0]
        try:
            lock.take(self.path, command)
        except lock.InUse as err:
            raise RunError(str(err)) from None

    def clear(self) -> None:
        """Remove the run's files (`files`, and those its manifest lists) and only those: a
        user's own files stay."""
        for name in self._owned():
            _remove(self.path / name)

    def start(self, force: bool) -> None:
        """Make the directory ready to write: cleared first with `force`, then created, its
        manifest written. Call it after `check` and after every other input is checked, so bad
        input writes nothing. A command whose first stage can still refuse the run once it has
        written starts with `starting` instead."""
        self._lock()
        if force:
            self.clear()
        self.path.mkdir(parents=True, exist_ok=True)
        if force or not (self.path / MANIFEST).exists():
            self._write_manifest()

    @contextlib.contextmanager
    def starting(self, resume: bool, errors: Sequence[type[Exception]] = ()) -> Iterator[None]:
        """A run's start up to the end of its first stage, undone where that stage refuses it.

        Some bad input shows only once a run has begun writing (Z-N finds no sustained
        oscillation after config.json and run.json are written), too late for `check`. So a new
        run does not clear the run it replaces (`--force`): it moves that run's files into
        `SET_ASIDE`, and writes its manifest. Where the block raises a user error
        (`user_errors(errors)`), the files it wrote are removed and the old ones moved back: the
        directory is as it was, and a folder this call created is removed again. Once the block
        ends, the old files are deleted.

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
        created = [p for p in (self.path, *self.path.parents) if not p.exists()]
        self._lock()
        if resume:
            yield
            self._drop_set_aside()
            return
        self.path.mkdir(parents=True, exist_ok=True)
        # Files a start interrupted earlier set aside were replaced by the run present: it is
        # that run which the new one replaces, and which is put back if the new one is refused.
        self._drop_set_aside()
        present = [name for name in self._owned() if (self.path / name).exists()]
        if present:
            (self.path / SET_ASIDE).mkdir()
            for name in present:
                (self.path / name).rename(self.path / SET_ASIDE / name)
        try:
            self._write_manifest()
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
        for name in self._owned():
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

    @contextlib.contextmanager
    def owned(self) -> Iterator[RunDir]:
        """The directory's lock held for the block (`ownership` with the lock taken first), for a
        run started from Python rather than through a command.

        Raises:
            RunError: another process holds the directory.
        """
        with lock.ownership():
            self._lock()
            yield self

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
        """The run's `exojax.runs.checkpoint.Checkpoints` in folder `name`, closed (its pending
        saves finished) on the way out, also when the run stops with an error or Ctrl-C."""
        from exojax.runs import checkpoint  # noqa: PLC0415  (orbax loads only where a run checkpoints)

        store = checkpoint.Checkpoints(self.path / name)
        try:
            yield store
        finally:
            store.close()


def _article(noun: str) -> str:
    return "an" if noun[:1] in "aeiou" else "a"


def _plain_name(name) -> bool:
    """A file's name in the directory itself (no folder, no parent)."""
    return (
        isinstance(name, str)
        and name not in ("", ".", "..")
        and "/" not in name
        and "\\" not in name
    )


def _version() -> str:
    try:
        from importlib import metadata  # noqa: PLC0415

        return metadata.version("exojax")
    except Exception:  # noqa: BLE001  (not installed: the package's own)
        return getattr(sys.modules.get("exojax"), "__version__", "unknown")


def _remove(path: pathlib.Path) -> None:
    """A file or a folder (with what it holds), where it exists."""
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
