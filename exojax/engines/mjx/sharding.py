"""One batch over every JAX device: a 1-D mesh, and padding to a multiple of its size.

A batch of (scenario, particle) simulations is an array whose two leading axes are those two.
With several devices, one of the two axes is split over a 1-D mesh named "batch"
(`jax.sharding.NamedSharding`), and each device rolls its block out alone under
`jax.shard_map` (`exojax.engines.mjx.scenarios.split_program` says why not jit's own partitioning);
`collectives` counts the cross-device operations a compiled program holds. The axis split is
the one that needs fewer padded simulations to become a multiple of the device count (`plan`);
the padding rows are copies of a real row, scored and dropped.

The mesh's axis type is `AxisType.Auto`: with `Explicit` axes (`jax.make_mesh`'s default now)
MJX's own `x.at[i].set(...)` raises a sharding type error.

Several hosts (not run on several hosts so far; the single-host path is what the tests cover):
set `EXOJAX_DISTRIBUTED=1` in every process of the job. `initialize_distributed()`, which the
MJX scenario evaluator calls before it touches a device, then calls
`jax.distributed.initialize()`: that finds the coordinator under SLURM, Open MPI or on a TPU pod
by itself; elsewhere set `JAX_COORDINATOR_ADDRESS` (host:port), `JAX_NUM_PROCESSES` and
`JAX_PROCESS_ID`, which `jax.distributed.initialize` reads. It must run before anything else in
the process uses JAX. The mesh then spans every process's devices, each process passes the same
host arrays (every process computes the same swarm step from the same seed), and `to_host`
gathers the scored batch back to every process.
"""

from __future__ import annotations

import os
import re

import jax
import numpy as np
from jax.sharding import AxisType, NamedSharding, PartitionSpec

AXIS = "batch"
DISTRIBUTED_ENV = "EXOJAX_DISTRIBUTED"


def initialize_distributed() -> bool:
    """`jax.distributed.initialize()` where `EXOJAX_DISTRIBUTED=1`, once; whether it ran."""
    if os.environ.get(DISTRIBUTED_ENV, "0") != "1":
        return False
    if not jax.distributed.is_initialized():
        jax.distributed.initialize()
    return True


def batch_mesh(devices=None) -> jax.sharding.Mesh | None:
    """The 1-D "batch" mesh over `devices` (default: all of them); None for a single device."""
    devices = jax.devices() if devices is None else list(devices)
    if len(devices) < 2:
        return None
    return jax.make_mesh((len(devices),), (AXIS,), axis_types=(AxisType.Auto,), devices=devices)


def padded(length: int, devices: int) -> int:
    """The least multiple of `devices` not below `length`."""
    return -(-length // devices) * devices


def plan(shape: tuple[int, int], devices: int) -> tuple[int, int]:
    """(axis, its padded length): which of the two batch axes to split over `devices`.

    The one whose padding adds fewer simulations; the first on a tie.
    """
    a, b = shape
    cost_a, cost_b = padded(a, devices) * b, a * padded(b, devices)
    return (0, padded(a, devices)) if cost_a <= cost_b else (1, padded(b, devices))


def pad(x, axis: int, length: int):
    """`x` grown to `length` along `axis` with copies of its first row there (NumPy or JAX)."""
    extra = length - x.shape[axis]
    if extra <= 0:
        return x
    xp = np if isinstance(x, np.ndarray) else jax.numpy
    first = xp.take(x, xp.zeros(extra, dtype=int), axis=axis)
    return xp.concatenate([x, first], axis=axis)


def spec(ndim: int, axis: int | None) -> PartitionSpec:
    """An array of `ndim` dimensions split along `axis` over the "batch" mesh (None: whole)."""
    names = [None] * ndim
    if axis is not None:
        names[axis] = AXIS
    return PartitionSpec(*names)


def split(mesh: jax.sharding.Mesh, ndim: int, axis: int) -> NamedSharding:
    """An array of `ndim` dimensions split over the mesh along `axis`."""
    return NamedSharding(mesh, spec(ndim, axis))


# XLA's cross-device operations, as compiled HLO names them (an async pair as "<op>-start").
COLLECTIVES = (
    "all-gather",
    "all-reduce",
    "reduce-scatter",
    "all-to-all",
    "collective-permute",
    "collective-broadcast",
)


def collectives(hlo_text: str) -> dict[str, int]:
    """How many of each cross-device operation a compiled program's HLO text holds.

    Counts the instructions (`= <shape> all-gather(`, or its `-start` half), not names that
    merely mention one.
    """
    return {op: len(re.findall(rf"\s{op}(?:-start)?\(", hlo_text)) for op in COLLECTIVES}


def to_host(x) -> np.ndarray:
    """A device array as NumPy on this process, gathered from every process where there are
    several (then each process gets the whole array)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils  # noqa: PLC0415

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)
