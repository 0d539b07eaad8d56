"""Checkpoints of a tuning run: the swarm state, the PRNG key and the history, every iteration.

orbax's CheckpointManager saves asynchronously, so the next iteration's rollout runs while the
last one is written. A checkpoint is committed by renaming its directory, so a run killed in the
middle of a save leaves only a temporary directory that restore ignores.

Ctrl-C while a save is finishing interrupts orbax's wait for it, which orbax logs at ERROR with
a traceback before re-raising; the command then reports the interrupt in its own one line, so
those records are dropped (`_QuietInterrupt`). The checkpoints stay safe: one is committed only
once its save has finished, so a resume starts from the last that did.
"""

from __future__ import annotations

import contextlib
import logging
import pathlib

import jax
import numpy as np


def _ocp():
    import absl.logging  # noqa: PLC0415
    import orbax.checkpoint as ocp  # noqa: PLC0415  (slow import: only runs that checkpoint pay it)

    absl.logging.set_verbosity("error")
    return ocp


class _QuietInterrupt(logging.Filter):
    """Drops a log record that carries a KeyboardInterrupt: orbax logs an interrupted wait for a
    save at ERROR with its traceback, and the command reports the interrupt itself in one line.
    Every other record, errors included, passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt))


@contextlib.contextmanager
def _quiet_interrupt():
    """`_QuietInterrupt` on absl's logger (orbax logs through it) for the block's duration."""
    import absl.logging  # noqa: PLC0415

    logger, quiet = absl.logging.get_absl_logger(), _QuietInterrupt()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)


class Checkpoints:
    """Save and restore `(state pytree, history dict)` pairs by iteration."""

    def __init__(self, directory: pathlib.Path, max_to_keep: int = 2):
        ocp = self._ocp = _ocp()
        options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
        self._manager = ocp.CheckpointManager(
            pathlib.Path(directory).absolute(), options=options, item_names=("state", "history")
        )

    def latest(self) -> int | None:
        return self._manager.latest_step()

    def save(self, iteration: int, state, history: dict) -> None:
        ocp = self._ocp
        with _quiet_interrupt():  # save first waits for the previous save to finish
            self._manager.save(
                iteration,
                args=ocp.args.Composite(
                    state=ocp.args.StandardSave(state),
                    # The save completes in the background: a copy keeps the next iteration's
                    # appends out of this checkpoint.
                    history=ocp.args.JsonSave(frozen(history)),
                ),
            )

    def restore(self, iteration: int, template):
        """The state (same pytree structure as `template`) and history saved at `iteration`."""
        ocp = self._ocp
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, template)
        out = self._manager.restore(
            iteration,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract), history=ocp.args.JsonRestore()
            ),
        )
        return out.state, dict(out.history)

    def close(self) -> None:
        """Finish the pending save and close. Ctrl-C during the wait stops it quietly (see
        `_QuietInterrupt`) and propagates; a save it leaves unfinished is not committed."""
        with _quiet_interrupt():
            self._manager.wait_until_finished()
        self._manager.close()


def frozen(value):
    """A copy of a JSON value that later appends to `value` leave as it is: its dicts and lists
    copied, their numbers, strings and Nones shared (immutable). A history is lists of floats
    that only grow, so this is a copy of pointers per list, where `copy.deepcopy` visited (and
    memoised) every float, each iteration, of a history that grows with the iterations."""
    if isinstance(value, dict):
        return {k: frozen(v) for k, v in value.items()}
    if isinstance(value, list):
        if set(map(type, value)) <= _SCALARS:  # the types read in C: no Python loop per float
            return list(value)
        return [frozen(v) for v in value]
    return value


_SCALARS = {float, int, bool, str, type(None)}


def key_data(key) -> np.ndarray:
    """A typed PRNG key as plain uint32 data, the portable form to checkpoint."""
    return np.asarray(jax.random.key_data(key))
