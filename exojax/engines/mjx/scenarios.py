"""The scenario batch on MJX: one stacked `Device`, one program, every local device.

Stacking. Each scenario's task is put on the device as today (`rollout_mjx.put`, from its own
compiled `MjModel`); the S pytrees are then compared leaf by leaf, and only the leaves that
differ are stacked along a leading scenario axis (`in_axes` 0), the others kept once
(`in_axes` None). Identical tasks therefore stack nothing and cost what one task does. The
constants MuJoCo derives from masses and geometry at compile time (`body_subtreemass`,
`body_invweight0`, `dof_invweight0`, `actuator_acc0`, `stat.meaninertia`, ...) are each
scenario's own: they come from that subject's compiled model, computed on the host by
`mj_setConst` when it was compiled, never rescaled on the device.

The program is `jit(vmap(vmap(rollout)))` of `rollout_mjx.make_rollout`'s rollout, the same law
and ITAE as a single task. Which vmap is outer depends on the implementation:
- "jax": scenarios outer, particles inner, gains (S, P, K, 3): a model leaf is batched over
  scenarios only, so XLA may do model-only arithmetic once per scenario rather than once per
  simulation;
- "warp": particles outer, scenarios inner, gains (P, S, K, 3). MJX's warp step flattens nested
  batch dimensions of Data into worlds, outer major, and reads a batched model field as
  `field[world % n]` (`mujoco/mjx/warp/ffi.py`, `marshal_custom_vmap`): with the scenario axis
  innermost, world p S + s reads scenario s's row. Read from MJX's code; warp-lang was not
  installed where this was written, and the warp parity test in tests/test_scenarios.py runs
  where it is.
Either way the caller sees (S, P, K, 3) -> (S, P, K).

Several devices: the (scenario, particle) batch is split over all of them
(`exojax.engines.mjx.sharding`), along the axis that needs less padding.

Noise. The device's `noise` leaf is the loop's measurement noise (`rollout_mjx.Device`); a call
for another stream (a tuning iteration's, `control_loop.tuning_stream`) replaces that leaf alone
with the scenarios' tables of that stream, of the same shape and placement, so the compiled
program is reused (`with_noise`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from exojax.engines.batch import noise_tables
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mjx import sharding


class Stacked(NamedTuple):
    """S scenarios' device arrays as one `Device`, and which of its leaves carry a scenario axis."""

    device: rollout_mjx.Device  # leaves that differ across scenarios are (S, ...)
    axes: rollout_mjx.Device  # the same tree: 0 for a stacked leaf, None for a shared one
    count: int  # S


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    return bool(np.array_equal(a, b, equal_nan=np.issubdtype(a.dtype, np.inexact)))


def _all_same(rows: np.ndarray, column: list) -> bool:
    """Whether every row of `rows` (the stacked `column`) equals the first, as `_same` has it:
    the same dtype, NaN equal to NaN."""
    if any(c.dtype != column[0].dtype for c in column):
        return False
    equal = rows == rows[:1]
    if np.issubdtype(rows.dtype, np.inexact):
        equal |= np.isnan(rows) & np.isnan(rows[:1])
    return bool(equal.all())


# Static (NumPy) model fields may differ across scenarios only where the rollout never reads
# them: a static field is part of the program, not an argument, and cannot be stacked. MJX
# reads geom_rbound_hfield only to size height-field collisions; Warp's kernels read dof_length
# (a length per dof from the segments, so it differs between subjects) only to weigh velocities
# for sleeping (mujoco_warp's sleep.py), which runs only with opt.enableflags' mjENBL_SLEEP.
_UNREAD_STATIC = {
    ("_impl", "geom_rbound_hfield"): "height fields",
    ("_impl", "dof_length"): "sleeping",
}


def _read(path: tuple[str, ...], mj_model) -> bool:
    """Whether the rollout reads the unread-listed static field `path` on this model after all."""
    if _UNREAD_STATIC[path] == "height fields":
        return bool((mj_model.geom_type == mujoco.mjtGeom.mjGEOM_HFIELD).any())
    return bool(mj_model.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP)


def _static_differences(a, b, path=()) -> list[tuple[str, ...]]:
    """Paths of the non-array (static) fields in which two MJX dataclasses differ."""
    if dataclasses.is_dataclass(a):
        return [
            d
            for f in dataclasses.fields(a)
            for d in _static_differences(getattr(a, f.name), getattr(b, f.name), (*path, f.name))
        ]
    if isinstance(a, jax.Array):
        return []
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return [] if _same(a, b) else [path]
    if isinstance(a, (tuple, list)) and any(isinstance(x, np.ndarray) for x in a):
        same = len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
        return [] if same else [path]
    return [] if a == b else [path]


def _replaced(obj, path: tuple[str, ...], value):
    if len(path) == 1:
        return obj.replace(**{path[0]: value})
    return obj.replace(**{path[0]: _replaced(getattr(obj, path[0]), path[1:], value)})


def _align_static(devices: list, mj_models) -> list:
    """Devices whose unread static fields are scenario 0's (`_UNREAD_STATIC`).

    Raises:
        ValueError: a static field differs that the rollout reads.
    """
    first = devices[0].mjx_model
    aligned = [devices[0]]
    for i, (device, mj_model) in enumerate(zip(devices[1:], mj_models[1:], strict=True), 1):
        mjx_model = device.mjx_model
        for path in _static_differences(first, mjx_model):
            if path not in _UNREAD_STATIC or _read(path, mj_model) or _read(path, mj_models[0]):
                raise ValueError(
                    f"scenario {i}'s MJX model differs from scenario 0's in the static field "
                    f"{'.'.join(path)}, which one program cannot vary"
                )
            mjx_model = _replaced(mjx_model, path, _get(first, path))
        aligned.append(device._replace(mjx_model=mjx_model))
    return aligned


def _get(obj, path: tuple[str, ...]):
    for name in path:
        obj = getattr(obj, name)
    return obj


def stack_devices(devices, mj_models=None) -> Stacked:
    """One `Device` of S: leaves equal in all S kept once, the others stacked along axis 0.

    Args:
        devices: S `rollout_mjx.Device`s of tasks of one structure.
        mj_models: their compiled models, where static fields that the rollout never reads
            may differ (`_UNREAD_STATIC`); None: none may.

    Raises:
        ValueError: devices of different tree structure or leaf shapes (tasks of another
            structure, which `scenarios.stack` refuses first), or a static field that differs.
    """
    devices = list(devices)
    if mj_models is not None:
        devices = _align_static(devices, list(mj_models))
    leaves, treedefs = zip(*(jax.tree_util.tree_flatten(d) for d in devices), strict=True)
    if any(t != treedefs[0] for t in treedefs[1:]):
        raise ValueError("scenarios' device trees differ in structure")
    host = jax.device_get(list(leaves))  # one transfer, for the comparison
    stacked, axes = [], []
    for i, first in enumerate(leaves[0]):
        column = [np.asarray(h[i]) for h in host]
        if any(c.shape != column[0].shape for c in column):
            raise ValueError(f"scenarios' leaf {i} differs in shape: {column[0].shape}")
        # One comparison of the stacked column, not S - 1 of their own: a thousand worlds'
        # two hundred leaves are then a fraction of a second, not most of a minute.
        rows = np.stack(column)
        if _all_same(rows, column):
            stacked.append(first)
            axes.append(None)
            continue
        stacked.append(jnp.asarray(rows))
        axes.append(0)
    unflatten = functools.partial(jax.tree_util.tree_unflatten, treedefs[0])
    return Stacked(unflatten(stacked), unflatten(axes), len(devices))


def stacked_leaves(stacked: Stacked) -> list[str]:
    """Paths of the leaves that carry a scenario axis, e.g. '.mjx_model.body_mass'."""
    flat = jax.tree_util.tree_flatten_with_path(stacked.axes, is_leaf=lambda x: x is None)[0]
    return [jax.tree_util.keystr(path) for path, axis in flat if axis == 0]


def put(scenarios, impl: str = "jax", worlds: int | None = None) -> Stacked:
    """The scenarios on the default device, stacked (`stack_devices`).

    `worlds` is the simulations of one call (scenarios x particles, padding included), which
    the warp implementation sizes its contact buffer for.

    On an accelerator the JAX implementation's scenarios are put and stacked in the host's
    memory and the stacked arrays moved once: each scenario's model is some two hundred small
    arrays, and a thousand worlds put on the card one by one, then read back to be compared,
    are that many small transfers each way.
    """
    tasks = scenarios.tasks
    host = _staging_device() if impl == "jax" else None
    with contextlib.nullcontext() if host is None else jax.default_device(host):
        distinct = list({id(t): t for t in tasks}.values())  # a task repeated: one put
        devices = _put_distinct(distinct, impl, worlds)
        once = {id(t): d for t, d in zip(distinct, devices, strict=True)}
        stacked = stack_devices([once[id(t)] for t in tasks], [t.mj_model for t in tasks])
    if host is None:
        return stacked
    return stacked._replace(device=jax.device_put(stacked.device, jax.devices()[0]))


# Worlds that differ in a few model fields (a robust tune's, certify's) are put as the first
# world's model with those fields replaced, once three full puts have shown that every MJX leaf
# that differs between worlds is a model field of the same name, converted as put_model converts
# it: one `mjx.put_model` is some 30 ms of Python a world, a thousand worlds half a minute. A
# world that differs from the first in any other field is put in full.
_CHECKED_PUTS = 3


def _field_names(mj_model) -> list[str]:
    """The MjModel's numeric fields: its arrays, and its option's and statistic's fields as
    "opt.timestep", "stat.meaninertia" (MJX's leaves of those paths)."""
    names = []
    for prefix, obj in (("", mj_model), ("opt.", mj_model.opt), ("stat.", mj_model.stat)):
        for name in dir(obj):
            value = None if name.startswith("_") else getattr(obj, name)
            if isinstance(value, np.ndarray | float | int) and not isinstance(value, bool):
                names.append(prefix + name)
    return names


def _field(mj_model, name: str) -> np.ndarray:
    obj = mj_model
    for part in name.split("."):
        obj = getattr(obj, part)
    return np.asarray(obj)


def _put_distinct(tasks: list, impl: str, worlds: int | None) -> list:
    """Each task's `rollout_mjx.put`, the JAX implementation's worlds beyond the first
    `_CHECKED_PUTS` built from the first's where that is exact (`_fields_put`), else put."""
    checked = _CHECKED_PUTS if impl == "jax" else len(tasks)
    full = [rollout_mjx.put(t, impl, worlds) for t in tasks[:checked]]
    if len(tasks) <= checked:
        return full
    fields = _fields_put(tasks[:checked], full)
    if fields is None:
        return full + [rollout_mjx.put(t, impl, worlds) for t in tasks[checked:]]
    names = _field_names(tasks[0].mj_model)
    mapped = set(fields.values())
    rest = [n for n in names if n not in mapped]

    def others(mj_model) -> bytes:  # every field not replaced, as one comparable string
        return b"".join(_field(mj_model, n).tobytes() for n in rest)

    first = others(tasks[0].mj_model)
    out = list(full)
    for t in tasks[checked:]:
        same_rest = others(t.mj_model) == first
        out.append(
            _with_fields(full[0], t, fields) if same_rest else rollout_mjx.put(t, impl, worlds)
        )
    return out


def _fields_put(tasks: list, devices: list) -> dict | None:
    """{MJX leaf path: MjModel field} where every model leaf that differs among the fully put
    `devices` is the same-named field of each task's MjModel as put_model converts it (and the
    rest of each Device is what `_with_fields` builds from the first); None where not."""
    base = devices[0]
    flat0 = jax.tree_util.tree_flatten_with_path(base.mjx_model)[0]
    fields = {}
    for other in devices[1:]:
        flat = jax.tree_util.tree_flatten_with_path(other.mjx_model)[0]
        for (path, a), (_, b) in zip(flat0, flat, strict=True):
            if not _same(a, b):
                names = [getattr(k, "name", None) for k in path]
                fields[tuple(names)] = None if None in names else ".".join(names)
    known = set(_field_names(tasks[0].mj_model))
    if any(name not in known for name in fields.values()):  # `_impl`'s derived fields among them
        return None
    for t, device in zip(tasks, devices, strict=True):
        built = _with_fields(base, t, fields)
        # The static fields (the trees' metadata) too: subjects of their own segments differ there.
        if jax.tree_util.tree_structure(built) != jax.tree_util.tree_structure(device):
            return None
        if not jax.tree_util.tree_all(jax.tree_util.tree_map(_same, built, device)):
            return None
    return fields


def _with_fields(base, task, fields: dict):
    """`base` (the first world's Device) with `task`'s model fields `fields` replaced, the rest
    of the Device `task`'s own (`rollout_mjx.device_of`, as `put` makes it)."""
    model = base.mjx_model
    top, nested = {}, {}
    for path, name in fields.items():
        leaf = _get(model, path)
        value = _field(task.mj_model, name).astype(leaf.dtype).reshape(leaf.shape)
        if len(path) == 1:
            top[path[0]] = value
        else:
            nested.setdefault(path[0], {})[path[1:]] = value
    for head, values in nested.items():
        part = getattr(model, head)
        for path, value in values.items():
            part = _replaced(part, path, value)
        top[head] = part
    return rollout_mjx.device_of(task, model.replace(**top), base.data0)


def _staging_device():
    """The host's JAX device where the default one is an accelerator; None where the default
    is the host (nothing to stage) or JAX was started without its CPU platform."""
    if jax.devices()[0].platform == "cpu":
        return None
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:
        return None


def pad_scenarios(stacked: Stacked, count: int) -> Stacked:
    """`stacked` grown to `count` scenarios with copies of scenario 0 (for an even split)."""
    device = jax.tree_util.tree_map(
        lambda x, axis: x if axis is None else sharding.pad(x, 0, count),
        stacked.device,
        stacked.axes,
    )
    return Stacked(device, stacked.axes, max(count, stacked.count))


def with_noise(stacked: Stacked, tables) -> Stacked:
    """`stacked` with every scenario's noise table replaced by `tables` (S of them, each shaped
    as the task's own, `Task.noise(stream)`): one table where the leaf is shared, else stacked.

    Raises:
        ValueError: S tables that differ where the leaf is shared (scenarios whose loops
            differ, which `scenarios.stack` refuses first), or of another shape.
    """
    tables = [np.asarray(t) for t in tables]
    if len(tables) != stacked.count:
        raise ValueError(f"{stacked.count} noise tables expected, got {len(tables)}")
    old = stacked.device.noise
    if stacked.axes.noise is None:
        if any(not np.array_equal(tables[0], t) for t in tables[1:]):
            raise ValueError("scenarios that share one noise table were given different ones")
        leaf = tables[0]
    else:
        leaf = np.stack(tables)
    if leaf.shape != old.shape:
        raise ValueError(f"noise must be {old.shape}, got {leaf.shape}")
    device = stacked.device._replace(noise=jnp.asarray(leaf, old.dtype))
    return stacked._replace(device=device)


def scenario_inner(impl: str) -> bool:
    """Whether the scenario axis is the inner vmap (warp's world indexing needs it)."""
    return impl == "warp"


def make_program(task, axes: rollout_mjx.Device, impl: str = "jax", **rollout_options):
    """`program(device, gains) -> ITAE`, not jitted: gains (S, P, K, 3) -> (S, P, K) for
    "jax", (P, S, K, 3) -> (P, S, K) for "warp" (`scenario_inner`). `task` is any one of the
    scenarios (they share what the rollout closes over: addresses, step, control)."""
    rollout = rollout_mjx.make_rollout(task, **rollout_options)
    axes = vmap_axes(axes)
    if scenario_inner(impl):
        return jax.vmap(jax.vmap(rollout, in_axes=(axes, 0)), in_axes=(None, 0))
    return jax.vmap(jax.vmap(rollout, in_axes=(None, 0)), in_axes=(axes, 0))


def vmap_axes(axes):
    """The scenario axes as vmap reads them. MuJoCo Warp's Data (`mujoco.mjx.warp.types.DataWarp`)
    is registered with JAX as one vmappable value, which vmap takes as a leaf: its axis is one
    entry, None where none of its fields has a scenario axis, not a tree of its fields.

    Raises:
        ValueError: a Warp Data field that differs between scenarios (one program cannot).
    """
    from mujoco.mjx.warp import types as warp_types  # noqa: PLC0415 (MJX's own, without warp)

    def one(node):
        if isinstance(node, warp_types.DataWarp):
            if jax.tree_util.tree_leaves(node):  # None is no leaf: these are scenario axes
                raise ValueError("the scenarios' Warp Data differ, which one program cannot vary")
            return None
        return node

    return jax.tree_util.tree_map(one, axes, is_leaf=lambda n: isinstance(n, warp_types.DataWarp))


def split_program(program, stacked: Stacked, mesh, split_axis: int, inner: bool):
    """(jitted program, device arrays) that roll each device's share of the batch out alone.

    The program runs under `jax.shard_map`: every device sees its block of the gains (split
    along `split_axis`) and, where the scenarios are the axis split, its block of every stacked
    model leaf; the shared leaves are whole on every device. Each device's vmapped loops (the
    physics step's solver iterates until every simulation in the batch has converged) then
    test their own simulations only: under jit's automatic partitioning the same program
    compiles those loop conditions into an all-reduce over the devices at every solver trip,
    which makes every device wait for the slowest each step (`sharding.collectives` counts).
    """
    scenario_axis = 1 if inner else 0
    model_axis = 0 if split_axis == scenario_axis else None  # the stacked leaves' own axis 0
    specs = jax.tree_util.tree_map(
        lambda x, axis: sharding.spec(np.ndim(x), None if axis is None else model_axis),
        stacked.device,
        stacked.axes,
    )
    device = jax.tree_util.tree_map(
        lambda x, s: jax.device_put(x, jax.sharding.NamedSharding(mesh, s)), stacked.device, specs
    )
    split = jax.shard_map(
        program,
        mesh=mesh,
        in_specs=(specs, sharding.spec(4, split_axis)),
        # A prefix: every output's leading axes are the (scenario, particle) batch.
        out_specs=sharding.spec(2, split_axis),
        # MJX's conditionals mix per-device and shared values in ways the replication check
        # refuses; the program holds no collective for it to guard.
        check_vma=False,
    )
    return jax.jit(split), device


def buffer_worlds(scenarios: int, batch: int, devices: int) -> int:
    """The simulations a call of `scenarios` x up to `batch` particles can run, padding included,
    whichever axis `sharding.plan` splits over `devices`: what warp's buffers are sized for."""
    return max(
        sharding.padded(scenarios, devices) * batch,
        scenarios * sharding.padded(batch, devices),
    )


def make_evaluator(
    scenarios, impl: str = "jax", batch: int | None = None, devices=None, **rollout_options
):
    """`score(gains (S, P, K, 3), stream=None) -> ITAE (S, P, K)` (NumPy) in one program over
    all scenarios; `stream` is the measurement noise's (`Task.noise`), None the evaluation one.

    With `stats=True` (a rollout option) the answer is the rollout's three, each (S, P, ...):
    ITAE (S, P, K), max error (S, P, 6), samples at a limit (S, P). `score.timed(gains,
    stream=None)` gives (that answer, {"compile_s", "run_s"}): the call compiled ahead of time,
    then run, each timed (host arrays out, so the run's time includes the device's work).

    Args:
        scenarios: `exojax.engines.batch.Scenarios`.
        impl: MJX's implementation, "jax" or "warp".
        batch: particles per scenario of a call (P); the warp implementation needs it.
        devices: JAX devices to split the batch over; None takes all of them.
        rollout_options: `unroll`, `precision`, `stats` for `rollout_mjx.make_rollout`.

    Raises:
        ValueError: warp without `batch`; gains not (S, P, K, 3) (at the call).
    """
    sharding.initialize_distributed()
    if impl == "warp" and batch is None:
        raise ValueError("the warp implementation needs the batch size")
    mesh = sharding.batch_mesh(devices)
    count = mesh.size if mesh is not None else 1
    n = len(scenarios)
    inner = scenario_inner(impl)
    worlds = None if batch is None else buffer_worlds(n, batch, count)
    base = put(scenarios, impl, worlds)
    program = make_program(scenarios.tasks[0], base.axes, impl, **rollout_options)
    compiled: dict = {}

    def placed(scenario_count: int, split_axis: int | None, stream: int | None):
        """(jitted program, device arrays) for a padded scenario count and split, cached; the
        arrays carry `stream`'s noise (None: the evaluation stream's, the base's own)."""
        key = (scenario_count, split_axis)
        if key not in compiled:
            stacked = pad_scenarios(base, scenario_count)
            if mesh is None:
                compiled[key] = jax.jit(program), stacked.device
            else:
                compiled[key] = split_program(program, stacked, mesh, split_axis, inner)
        fn, device = compiled[key]
        if stream is not None:
            noisy = with_noise(base, noise_tables(scenarios, stream))
            noise = pad_scenarios(noisy, scenario_count).device.noise
            if mesh is not None:  # placed as the leaf it replaces, so jit reuses its program
                noise = jax.device_put(noise, device.noise.sharding)
            device = device._replace(noise=noise)
        return fn, device

    def _check_worlds(gains):
        """Warp: the call's simulations (padding included) within what its buffers hold; any
        split of up to `batch` particles a scenario is (`worlds`' two plans)."""
        if impl == "warp":
            rollout_mjx.check_warp_worlds(worlds, gains.shape[0] * gains.shape[1])

    def call(gains, stream):
        """(jitted program, device arrays, gains placed on the devices) for one call; the
        gains in the program's layout (scenario innermost for warp), padded where split."""
        gains = np.asarray(gains, dtype=np.float32)
        # The fourth column, where present, is each group's filter Tf (`pid.filter_tau`).
        if gains.ndim != 4 or gains.shape[0] != n or gains.shape[-1] not in (3, 4):
            raise ValueError(f"gains must be ({n}, P, K, 3) or ({n}, P, K, 4), got {gains.shape}")
        if inner:
            gains = gains.swapaxes(0, 1)  # (P, S, K, 3)
        if mesh is None:
            _check_worlds(gains)
            fn, device = placed(n, None, stream)
            return fn, device, jnp.asarray(gains)
        split_axis, length = sharding.plan(gains.shape[:2], count)
        gains = sharding.pad(gains, split_axis, length)
        _check_worlds(gains)
        scenario_axis = 1 if inner else 0
        scenario_count = length if split_axis == scenario_axis else n
        fn, device = placed(scenario_count, split_axis, stream)
        return fn, device, jax.device_put(gains, sharding.split(mesh, 4, split_axis))

    def answer(out, p: int):
        """The program's outputs on the host as (S, P, ...), padding dropped."""

        def one(x):
            x = sharding.to_host(x).astype(float)
            return (x.swapaxes(0, 1) if inner else x)[:n, :p]

        return jax.tree.map(one, out)

    def score(gains, stream=None):
        fn, device, placed_gains = call(gains, stream)
        return answer(fn(device, placed_gains), np.shape(gains)[1])

    def timed(gains, stream=None):
        fn, device, placed_gains = call(gains, stream)
        start = time.perf_counter()
        compiled = fn.lower(device, placed_gains).compile()
        compiled_at = time.perf_counter()
        out = answer(compiled(device, placed_gains), np.shape(gains)[1])
        seconds = {"compile_s": compiled_at - start, "run_s": time.perf_counter() - compiled_at}
        return out, seconds

    def collectives(gains, stream=None) -> dict:
        """The cross-device operations XLA compiled into the call that scores `gains`
        (`sharding.collectives`); every count 0 where each device rolls out its share alone."""
        fn, device, placed_gains = call(gains, stream)
        return sharding.collectives(fn.lower(device, placed_gains).compile().as_text())

    score.collectives = collectives
    score.timed = timed
    return score
