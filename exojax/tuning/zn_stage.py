"""The Z-N stage's record: a folder's zn.json read where it is kept, else computed and written.

A tune keeps its Z-N result in its run directory's zn.json, a cohort one per patient, a methods
study one per problem; a comparison keeps beside it zn_wall.json (the stage's seconds and what it
was computed for: the model and the [zn] settings), and refuses a zn.json computed for another
model. A resumed run reads the result it started from instead of searching again.
"""

from __future__ import annotations

import json
import pathlib
import time
from collections.abc import Callable

import numpy as np

from exojax import zn
from exojax.core import gainset

NAME = "zn.json"
WALL = "zn_wall.json"


def kept(folder: pathlib.Path) -> bool:
    """Whether `folder` holds a Z-N result."""
    return (pathlib.Path(folder) / NAME).exists()


def read(folder: pathlib.Path) -> dict:
    """`folder`'s Z-N result."""
    return json.loads((pathlib.Path(folder) / NAME).read_text())


def write(folder: pathlib.Path, result: dict) -> None:
    """`result` as `folder`'s zn.json (the folder made where it is missing)."""
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / NAME).write_text(json.dumps(result, indent=2) + "\n")


def cached(folder: pathlib.Path, compute: Callable[[], dict]) -> dict:
    """`folder`'s Z-N result: its zn.json's where it has one, else `compute()`'s, written."""
    if kept(folder):
        return read(folder)
    result = compute()
    write(folder, result)
    return result


def cached_for(
    folder: pathlib.Path,
    inputs: dict,
    compute: Callable[[], dict],
    refuse: Callable[[str], Exception],
) -> tuple[dict, float]:
    """(Z-N result, the stage's seconds): zn.json's and zn_wall.json's where `folder` holds them
    for the same `inputs` (what the stage depends on), else computed and both written.

    Raises:
        `refuse(message)`: a zn.json without a record of its inputs, or computed for others.
    """
    folder = pathlib.Path(folder)
    if kept(folder):
        result = read(folder)
        wall = folder / WALL
        stage = json.loads(wall.read_text()) if wall.exists() else {}
        if "inputs" not in stage:
            raise refuse(
                f"{folder}/zn.json has no record of what it was computed for (zn_wall.json): "
                "use --force"
            )
        if stage["inputs"] != json.loads(json.dumps(inputs)):
            raise refuse(
                f"{folder}/zn.json was computed for another model (subject, [exo], [model]) "
                "or [zn] settings: use --force"
            )
        return result, stage["wall_s"]
    tick = time.perf_counter()
    result = compute()
    seconds = time.perf_counter() - tick
    write(folder, result)
    (folder / WALL).write_text(json.dumps({"wall_s": seconds, "inputs": inputs}, indent=2) + "\n")
    return result, seconds


def zn_centre(zn_result: dict, groups: int) -> np.ndarray:
    """(K, 3) the Z-N gains a run's swarms are centred on: per joint kind (K = 3), or with the
    sides tuned apart each kind's gains on both sides (K = 6)."""
    return gainset.GainSet(zn.zn_array(zn_result)).as_groups(groups).values


def with_tau(centre: np.ndarray, control) -> np.ndarray:
    """The search's centre (K, 3), with each group's filter Tf, `derivative_tau`, as a fourth
    column where `[control] tune_derivative_tau` is on (K, 4); else unchanged."""
    if not control.tune_derivative_tau:
        return centre
    column = np.full((len(centre), 1), float(control.derivative_tau))
    return np.concatenate([np.asarray(centre, float), column], axis=1)
