"""Command-line options the benchmark shares with `exojax.experiments.parity` and
`exojax.experiments.step_cost`: MJX's implementation (`--impl`) and a speed variant's solver
options (`--option NAME=VALUE`), each checked while the arguments are read."""

from __future__ import annotations

import argparse

from exojax import config as cfg

# The solver's options, the ones a speed variant changes, with their type and the least each
# may be: others (the timestep, say) would change the task the rows are compared on.
SOLVER_OPTIONS = {
    "iterations": (int, 1),
    "ls_iterations": (int, 1),
    "tolerance": (float, 0.0),
    "ls_tolerance": (float, 0.0),
    "noslip_iterations": (int, 0),
    "noslip_tolerance": (float, 0.0),
}


def solver_option(text: str) -> tuple[str, int | float]:
    """An argparse type: `NAME=VALUE`, a solver option checked while the arguments are read."""
    name, sep, value_text = text.partition("=")
    if not sep or name not in SOLVER_OPTIONS:
        raise argparse.ArgumentTypeError(
            f"--option {text!r}: NAME=VALUE with NAME one of {', '.join(SOLVER_OPTIONS)}"
        )
    kind, least = SOLVER_OPTIONS[name]
    try:
        value = kind(value_text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--option {name} must be {kind.__name__}, got {value_text!r}"
        ) from None
    if not value >= least:
        raise argparse.ArgumentTypeError(f"--option {name} must be at least {least}, got {text!r}")
    return name, value


def set_options(opt, options: list[tuple[str, int | float]]) -> list[str]:
    """Checked solver options onto `mj_model.opt`; returns them as `NAME=VALUE` for the record."""
    for name, value in options:
        setattr(opt, name, value)
    return [f"{name}={value}" for name, value in options]


def mjx_impl(text: str) -> str:
    """An argparse type: one of MJX's implementations, refused while the arguments are read where
    its optional package is missing, so nothing is built first."""
    if text not in cfg.MJX_IMPLS:
        raise argparse.ArgumentTypeError(
            f"--impl must be one of {', '.join(cfg.MJX_IMPLS)}, got {text!r}"
        )
    try:
        cfg.require_mjx_impl(text)
    except cfg.ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from None
    return text


def impl_argument(p, help_text: str = "MJX's implementation") -> None:
    p.add_argument("--impl", type=mjx_impl, default="jax", metavar="jax|warp", help=help_text)


def option_argument(p) -> None:
    p.add_argument(
        "--option",
        type=solver_option,
        nargs="*",
        default=[],
        metavar="NAME=VALUE",
        help="solver options for a speed variant (e.g. iterations=4 ls_iterations=8)",
    )
