"""Every entry point's one line for bad input: `run_command` runs a command and maps every user
error to `<command>: error: <message>` and exit status 2, never a traceback.

`run_command` maps every user error (`user_errors()`: bad flags, config, gains, gait file, model,
run directory, Z-N, scenarios; plus the `errors` a command adds) and an OSError (a folder that
cannot be made, a file in the way) to `<command>: error: <message>` and exit status 2, and
Ctrl-C to `<command>: interrupted (<hint>)` and 130. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from exojax.runs import lock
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
    ("exojax.control.rig", "ZNError"),
    ("exojax.engines.batch", "ScenarioError"),
    ("exojax.experiments.render", "RenderError"),
)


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
        with lock.ownership():  # the run directories the command locks, released as it ends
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
