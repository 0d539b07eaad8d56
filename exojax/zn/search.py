"""Ziegler-Nichols search: every joint kind's Ku, Tu and gains, for one model or a cohort.

`run_zn_many` drives every (model x joint kind) search (`exojax.zn.analysis.gain_search`) of a
cohort in lockstep, each round's gains of all of them in one native call; `run_zn` is its call
with one model. Without the native loop it runs the searches one at a time, on NumPy's loop.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from exojax.body import addresses
from exojax.control.rig import (
    JointLoop,
    ZNConfig,
    ZNError,
    default_zn_config,
    joint_loop,
    loop_simulate,
    runs_native,
)
from exojax.core.joints import GAIN_NAMES, JOINT_KINDS
from exojax.zn.analysis import Search, gain_search, ultimate_gain, zn_gains
from exojax.zn.planning import plans


def _kind_result(ku: float, tu: float) -> dict:
    return {"ku": ku, "tu": tu, **dict(zip(GAIN_NAMES, zn_gains(ku, tu), strict=True))}


def run_zn(
    mj_model: mujoco.MjModel,
    config: ZNConfig | None = None,
    adr: addresses.Addresses | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Ku, Tu and Z-N gains of every joint kind: {"hip": {"ku", "tu", "kp", "ki", "kd"}, ...}.

    Args:
        mj_model: the exoskeleton model, for any supported subject.
        config: the Z-N settings; the defaults derive everything from the model.
        adr: the six joints' addresses in role order; looked up in `mj_model` if None.
        progress: called after each joint kind with (kinds done, kinds, {kind: Ku}).
    """
    # One search driver: the lockstep of `run_zn_many` over this one model.
    kind_progress = None if progress is None else (lambda _, *args: progress(*args))
    return run_zn_many([mj_model], config, [adr], kind_progress=kind_progress)[0]


# Simulations a native call of the lockstep takes at most: 16 a thread on a 16-core host, while
# the call's MjData (about 14 MB each on the exoskeleton, mostly its arena, which stays largely
# untouched) and its qpos records (steps x nq doubles each, about 0.2 MB for the longest test)
# stay small. Each search's gains go whole into one call.
CALL_SIMULATIONS = 256


@dataclasses.dataclass(eq=False)
class _Slot:
    """One (model, joint kind) search of `run_zn_many`, in run_zn's order."""

    model: int
    kind: str
    loop: JointLoop | None = None
    search: Search | None = None
    kps: np.ndarray | None = None  # the gains it waits to be simulated
    result: tuple[float, float] | None = None
    error: ZNError | None = None

    def advance(self, traces: np.ndarray | None) -> None:
        """Send the traces of its gains (None: start it); keep its next gains, result or error."""
        try:
            self.kps = next(self.search) if traces is None else self.search.send(traces)
        except StopIteration as done:
            self.kps, self.result = None, done.value
        except ZNError as err:
            self.kps, self.error = None, err


def _layout(mj_model: mujoco.MjModel) -> tuple[int, ...]:
    """The sizes of what MjData holds, which the models of one native batch share."""
    sizes = ("nq", "nv", "nu", "na", "nbody", "ngeom", "npair", "nuserdata", "nsensordata")
    return tuple(getattr(mj_model, size) for size in sizes)


def _calls(slots: list[_Slot]) -> list[list[_Slot]]:
    """The round's native calls: the slots grouped by layout, packed up to CALL_SIMULATIONS."""
    groups: dict[tuple[int, ...], list[list[_Slot]]] = {}
    for slot in slots:
        calls = groups.setdefault(_layout(slot.loop.mj_model), [[]])
        if calls[-1] and sum(len(s.kps) for s in calls[-1]) + len(slot.kps) > CALL_SIMULATIONS:
            calls.append([])
        calls[-1].append(slot)
    return [call for calls in groups.values() for call in calls]


def _simulate_together(call: list[_Slot]) -> None:
    """One native call for every slot's gains, each on its loop model for its own length;
    each slot is sent its traces, as its own call would have made them."""
    from exojax.engines.mujoco import native  # noqa: PLC0415

    counts = [len(slot.kps) for slot in call]
    loops = [slot.loop for slot in call]
    out = native.run(
        [loop.mj_model for loop in loops],
        [loop.native_loop() for loop in loops],
        np.concatenate([loop.gains(slot.kps) for loop, slot in zip(loops, call, strict=True)]),
        np.stack([loop.qpos0 for loop in loops]),
        np.zeros((len(loops), loops[0].mj_model.nv)),
        np.repeat([loop.steps for loop in loops], counts),
        record=("qpos",),
        scenario=np.repeat(np.arange(len(call)), counts),
    )
    ends = np.cumsum(counts)
    for slot, end, count in zip(call, ends, counts, strict=True):
        rows = slice(end - count, end)
        slot.advance(slot.loop.traces(out.records["qpos"][rows], out.diverged[rows]))


def run_zn_many(
    mj_models: Sequence[mujoco.MjModel],
    config: ZNConfig | None = None,
    adrs: Sequence[addresses.Addresses | None] | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
    *,
    kind_progress: Callable[[int, int, int, dict], None] | None = None,
) -> list[dict]:
    """`run_zn` of every model, each model's result to the bit the one it gets alone, with every
    (model x joint kind) search in lockstep.

    Each round, every unfinished search proposes its gains (`gain_search`) and one native call
    steps them all (one call per `CALL_SIMULATIONS` simulations and per layout of the models'
    data), each simulation on its search's loop model and for its search's own length
    (`native.run`'s steps per simulation): the C engine is deterministic per simulation, so
    each search is sent the traces its own call would have made. A search whose loop the native
    engine does not run (the native loop unavailable, or a model it does not support) runs on
    its own, on NumPy's loop (`exojax.control.rig.loop_simulate`).

    Args:
        mj_models: the exoskeleton models, any supported subjects.
        config: the Z-N settings, shared by every model; the defaults derive everything.
        adrs: each model's six joints' addresses in role order; None looks them up.
        progress: called as each model's last search ends, in model order within a round, with
            (models done, models, {"model": its index, "result": its result}).
        kind_progress: called as each model's searches end, kind by kind in run_zn's order
            (a kind once those before it have ended), with (its model's index, kinds done,
            kinds, {"Ku hip": ..., ...} of the kinds done): `run_zn`'s progress, per model.

    Returns:
        run_zn's result of each model, in order.

    Raises:
        ZNError: the error `[run_zn(m, config) for m in mj_models]` would raise first.
    """
    config = config or default_zn_config()
    mj_models = list(mj_models)
    adrs = [None] * len(mj_models) if adrs is None else list(adrs)
    if len(adrs) != len(mj_models):
        raise ValueError(f"one adr per model: got {len(adrs)} for {len(mj_models)} models")
    slots: list[_Slot] = []
    for i, (mj_model, adr) in enumerate(zip(mj_models, adrs, strict=True)):
        try:
            tests = plans(mj_model, config, adr)
        except ZNError as err:
            slots.append(_Slot(i, JOINT_KINDS[0], error=err))
            break
        for kind, test in tests.items():
            slot = _Slot(i, kind)
            slots.append(slot)
            try:
                slot.loop = joint_loop(mj_model, test.rig, config.step, test.duration)
            except ZNError as err:
                slot.error = err
                break
            slot.search = gain_search(slot.loop.dt, test.kp_start, test.kp_step, config)
            if runs_native(slot.loop):
                slot.advance(None)
            else:  # one search at a time, on NumPy's loop
                simulate, slot.search = loop_simulate(slot.loop), None
                try:
                    slot.result = ultimate_gain(
                        simulate, slot.loop.dt, test.kp_start, test.kp_step, config
                    )
                except ZNError as err:
                    slot.error = err
            if slot.error is not None:
                break
        if slots[-1].error is not None:
            break
    results: list[dict | None] = [None] * len(mj_models)
    done, kinds_done = 0, [0] * len(mj_models)
    while True:
        # Nothing after the first error in run_zn's order would have run.
        cut = next((k for k, slot in enumerate(slots) if slot.error is not None), len(slots))
        finished = []
        for i in range(len(mj_models)):
            own = [s for s in slots[:cut] if s.model == i]
            while kinds_done[i] < len(own) and own[kinds_done[i]].result is not None:
                kinds_done[i] += 1
                if kind_progress is not None:
                    ku = {f"Ku {s.kind}": s.result[0] for s in own[: kinds_done[i]]}
                    kind_progress(i, kinds_done[i], len(JOINT_KINDS), ku)
            if results[i] is None and len(own) == len(JOINT_KINDS):
                finished += [i] if all(s.result is not None for s in own) else []
        for i in finished:
            results[i] = {s.kind: _kind_result(*s.result) for s in slots if s.model == i}
            done += 1
            if progress is not None:
                progress(done, len(mj_models), {"model": i, "result": results[i]})
        waiting = [slot for slot in slots[:cut] if slot.kps is not None]
        if not waiting:
            break
        for call in _calls(waiting):
            _simulate_together(call)
    if cut < len(slots):
        raise slots[cut].error
    return results
