"""Command-line pieces shared by every entry point: argparse that fails with one line.

Imports nothing heavy, so an entry point can build its parser before MuJoCo is loaded (MuJoCo
reads MUJOCO_GL once, at import).
"""

from __future__ import annotations

import argparse
import sys


class UsageError(Exception):
    pass


class OneLineParser(argparse.ArgumentParser):
    def error(self, message):  # one line, not argparse's usage block
        raise UsageError(f"{self.prog}: {message}")


def int_at_least(name: str, minimum: int):
    """An argparse type: an integer no smaller than `minimum`, else one line naming `name`."""

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{name} must be at least {minimum}, got {value}")
        return value

    return parse


def positive_int(name: str):
    return int_at_least(name, 1)


def positive_float(name: str):
    """An argparse type: a finite number above 0, else one line naming `name`."""

    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not value > 0 or value == float("inf"):
            raise argparse.ArgumentTypeError(f"{name} must be a positive number, got {text}")
        return value

    return parse


def check_output_file(path, flag: str = "--out") -> None:
    """Before the work, not after it: a file to write whose folder exists and that is no folder."""
    import pathlib  # noqa: PLC0415

    path = pathlib.Path(path)
    if path.is_dir():
        raise UsageError(f"{flag} {path} is a directory; name a file")
    if not path.parent.is_dir():
        raise UsageError(f"{flag} {path}: its folder {path.parent} does not exist")


def parse_with_output_file(parser: argparse.ArgumentParser, argv, command: str):
    """Arguments with an optional `--out` file checked before any work, or None once the one
    line for bad input is printed (the caller then exits with status 2)."""
    try:
        args = parser.parse_args(argv)
        if args.out is not None:
            check_output_file(args.out)
    except UsageError as err:
        print(f"exojax {command}: error: {err}", file=sys.stderr)
        return None
    return args
