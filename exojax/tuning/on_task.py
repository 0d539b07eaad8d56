"""Tunes of one model iterated together and held to its margin floor: a comparison's and a
methods study's batch (`exojax.experiments.compare`, `exojax.experiments.methods`).

Every run is scored on the one task (scenario 0), its Z-N centre the task's own Z-N gains, and
each rollout's ITAE weighted by the configuration's margin floor (`exojax.control.margin_floor`)
before the swarms see it, as `exojax.tuning.run` holds a tune alone to it.
"""

from __future__ import annotations

from collections.abc import Sequence

from exojax.body.task import Task
from exojax.control import margin_floor
from exojax.runs import checkpoint, progress
from exojax.tuning import loop as tuning_loop


def run(
    task: Task,
    config,
    runs: Sequence[tuning_loop.Run],
    checkpoints: checkpoint.Checkpoints | None,
    backend: str,
    label: str,
    stop_after: int | None = None,
) -> list[tuning_loop.Outcome] | None:
    """`runs` on `task` in one engine call per iteration on `backend`, held to the margin floor
    of `config` (an `exojax.config.Config`: its [control], gait period and [zn]); progress lines
    under `label`. Their outcomes in run order, or None where `stop_after` ended them."""
    report = progress.callback(label)
    return tuning_loop.run(
        [task],
        runs,
        checkpoints,
        backend,
        config.run.mjx_impl,
        progress=lambda k, total, seconds, _bests: report(k, total, {}),
        stop_after=stop_after,
        floors=[margin_floor.MarginFloor.of_task(task, config.gait.period, config.zn)],
    )
