"""One writer per run directory: an OS lock (`fcntl.flock`) on DIR/.exojax-lock, which names
the holder's pid, host, command and start time, held until the command (or the Python caller's
`ownership()`) ends.

A second run into a held directory is refused by `take` with a line naming the holder. The kernel
drops the lock of a process that dies, so a lock file left by a dead run is taken over. A
directory inside one this process holds (a comparison's runs/ and batch/) needs no lock of its
own; one inside a directory another process holds is refused. The lock file is removed when the
run ends, with the folders made only to hold it where they are still empty.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import fcntl
import functools
import json
import os
import pathlib
import socket
import time
from collections.abc import Callable, Iterator

# The lock file a running run holds (flock) and which names it; removed when the run ends.
LOCK = ".exojax-lock"


class InUse(Exception):
    """Another process holds the directory, or one above it; the message names the holder."""


# The locks this process holds, by directory (resolved), and the scopes that release them: a
# lock is held until the innermost `ownership()` open when it was taken ends.
@dataclasses.dataclass(frozen=True)
class _Held:
    fd: int
    file: pathlib.Path
    created: tuple[pathlib.Path, ...]  # the folders made for the lock, innermost first


_HELD: dict[pathlib.Path, _Held] = {}
_SCOPES: list[list[pathlib.Path]] = []


@contextlib.contextmanager
def ownership() -> Iterator[None]:
    """A command's (or a Python caller's) hold on the run directories it writes: a lock a
    `RunDir` takes within the block is released when the block ends, its lock file removed and
    the folders made for it removed where they are still empty. `run_command` opens one around
    every command."""
    _SCOPES.append([])
    try:
        yield
    finally:
        for key in reversed(_SCOPES.pop()):
            _release(key)


def owning(function: Callable) -> Callable:
    """`function` run within an `ownership()`: for an entry point called from Python (a tune
    from a notebook) that should hold its run directory while it runs."""

    @functools.wraps(function)
    def owned(*args, **kwargs):
        with ownership():
            return function(*args, **kwargs)

    return owned


def _release(key: pathlib.Path) -> None:
    held = _HELD.pop(key, None)
    if held is None:
        return
    with contextlib.suppress(OSError):  # gone with its directory (a temporary one)
        held.file.unlink()  # while still locked: a run waiting on it retries on the new file
    os.close(held.fd)
    for folder in held.created:
        with contextlib.suppress(OSError):  # not empty: the run wrote there
            folder.rmdir()


def _key(path: pathlib.Path) -> pathlib.Path:
    return pathlib.Path(os.path.abspath(path)).resolve()


def held_above(path: pathlib.Path) -> bool:
    """Whether this process holds a directory above `path` (a comparison's, for its runs/)."""
    return any(above in _HELD for above in _key(path).parents)


def _refuse_if_held_elsewhere(above: pathlib.Path, path: pathlib.Path) -> None:
    """Refuse `path` where another process holds the run directory `above` it."""
    try:
        fd = os.open(above / LOCK, os.O_RDONLY)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise InUse(_in_use(path, _holder(fd), inside=above)) from None
    finally:
        os.close(fd)


def _is_at(fd: int, path: pathlib.Path) -> bool:
    """Whether the open file `fd` is the one at `path` now."""
    try:
        there = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (mine.st_dev, mine.st_ino) == (there.st_dev, there.st_ino)


def _holder(fd: int) -> dict:
    """What a lock file says of the run holding it ({} where it cannot tell): read a few times,
    as a run that has just taken the lock writes it a moment later."""
    for _ in range(10):
        try:
            holder = json.loads(os.pread(fd, 4096, 0).decode())
        except (OSError, ValueError):
            holder = None
        if isinstance(holder, dict) and "pid" in holder:
            return holder
        time.sleep(0.05)
    return {}


def _in_use(path: pathlib.Path, holder: dict, inside: pathlib.Path | None = None) -> str:
    """`DIR is in use by pid 1234 (exojax tune, started ...); wait for it or choose another
    --out` (`DIR is inside RUN, in use by ...` where the holder holds RUN, a folder above)."""
    wait = "wait for it or choose another --out"
    subject = f"{path} is in use" if inside is None else f"{path} is inside {inside}, in use"
    if not holder:
        return f"{subject} by another process; {wait}"
    host = holder.get("host")
    where = "" if host in (None, socket.gethostname()) else f" on {host}"
    started = holder.get("started")
    parts = [str(holder["command"])] if holder.get("command") else []
    parts += [f"started {started}"] if started else []
    what = f" ({', '.join(parts)})" if parts else ""
    return f"{subject} by pid {holder['pid']}{where}{what}; {wait}"


def active() -> bool:
    """Whether an `ownership()` is open: outside one no lock is taken."""
    return bool(_SCOPES)


def held(path: pathlib.Path) -> bool:
    """Whether this process holds `path` or a directory above it."""
    return _key(path) in _HELD or held_above(path)


def take(path: pathlib.Path, command: str) -> None:
    """Lock `path` (made where missing) until the innermost open `ownership()` ends, writing the
    holder (this pid, host, `command`, the time) into its lock file.

    Raises:
        InUse: another process holds `path` or a directory above it.
        OSError: the directory cannot be made.
    """
    key = _key(path)
    for above in key.parents:
        _refuse_if_held_elsewhere(above, path)
    created = [p for p in (path, *path.parents) if not p.exists()]
    for _ in range(20):
        path.mkdir(parents=True, exist_ok=True)
        try:
            fd = os.open(path / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except FileNotFoundError:  # the directory removed meanwhile by a run that ended
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise InUse(_in_use(path, holder)) from None
        if not _is_at(fd, path / LOCK):  # unlinked by the run that just ended
            os.close(fd)
            continue
        now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        info = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": command,
            "started": now,
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        _HELD[key] = _Held(fd, path / LOCK, tuple(created))
        _SCOPES[-1].append(key)
        return
    raise InUse(f"{path}: its lock could not be taken; try again")
