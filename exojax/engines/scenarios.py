"""Scenarios as a batch axis: S tracking tasks of one structure scored in one engine call.

A scenario is one subject (its own compiled model: masses, inertias, lengths, the constants
MuJoCo derives from them) walking one gait (its own reference and initial state). All scenarios
of a batch share the model's structure (sizes, joints, actuators, their addresses), the control
config and one horizon in steps.

The contract, on both engines:

    evaluate(scenarios, gains (S, P, K, 3), stream=None) -> ITAE (S, P, K), +inf for a diverged
    rollout

Row s of the gains runs on scenario s; K is 3 or 6 as for `exojax.body.task`. `stream` is the loop's
measurement-noise stream every scenario reads (`task.noise(stream)`): tuning iteration k reads
`control_loop.tuning_stream(k)`, as `exojax.tuning.loop` does; None reads the evaluation stream.

One horizon: scenarios of different gait periods run the same T steps (a fixed duration, the
same for every scenario); a periodic reference simply continues past its cycles. ITAE weighs
error by time, so only scores over one window are comparable across scenarios: a cohort's
scores are, and `stack` refuses tasks of different step counts or timesteps rather than mask
the shorter ones.

Engines:
- C engine (`evaluate`): one `Batch.rollout` for all S x P simulations, each on its scenario's
  compiled model (`Batch.set_models`), reference table and initial state
  (`rollout_mujoco.evaluate_batch`).
- MJX (`make_evaluator(..., "mjx")`): one `mjx.Model` whose leaves that differ across scenarios
  are stacked, vmapped over scenarios and particles in one jitted program, split over every
  local device (`exojax.engines.mjx.scenarios`).
The reference implementations, one engine call per scenario, stay for the tests
(`one_call=False`).
"""

from __future__ import annotations

import numpy as np

from exojax.engines.batch import (  # noqa: F401
    ScenarioError,
    Scenarios,
    loops_differ,
    noise_tables,
    stack,
)
from exojax.engines.mujoco import rollout as rollout_mujoco


def _check_gains(scenarios: Scenarios, gains) -> np.ndarray:
    gains = np.asarray(gains, dtype=float)
    if gains.ndim != 4 or gains.shape[0] != len(scenarios):
        raise ValueError(
            f"gains must be (S, P, K, 3) with S = {len(scenarios)} scenarios, got {gains.shape}"
        )
    return gains


def evaluate(
    scenarios: Scenarios,
    gains: np.ndarray,
    nthread: int = 0,
    one_call: bool = True,
    native_loop: bool | None = None,
    stream: int | None = None,
) -> np.ndarray:
    """ITAE (S, P, K) of gains (S, P, K, 3) on the C engine.

    Args:
        scenarios: the batch's tasks.
        gains: (S, P, K, 3), row s for scenario s.
        nthread: threads for the batch; 0 takes every core.
        one_call: one batch of S x P simulations (True), or the reference: one
            `rollout_mujoco.evaluate` per scenario (False).
        native_loop: as for `rollout_mujoco.evaluate`.
        stream: the measurement-noise stream every scenario reads (`Task.noise`); None reads
            the evaluation stream.

    Raises:
        ValueError: gains not (S, P, K, 3).
    """
    gains = _check_gains(scenarios, gains)
    tables = noise_tables(scenarios, stream)
    if not one_call:
        return _evaluate_each(scenarios, gains, nthread, native_loop, tables)
    s, p = gains.shape[:2]
    scenario = np.repeat(np.arange(s), p)
    flat = rollout_mujoco.evaluate_batch(
        scenarios.tasks,
        scenario,
        gains.reshape(s * p, *gains.shape[2:]),
        nthread,
        native_loop,
        tables,
    )
    return flat.reshape(s, p, -1)


def _evaluate_each(scenarios: Scenarios, gains, nthread: int = 0, native_loop=None, tables=None):
    """The reference: one engine call per scenario."""
    tables = tables or [None] * len(scenarios)
    return np.stack(
        [
            rollout_mujoco.evaluate(t, g, nthread, native_loop, noise)
            for t, g, noise in zip(scenarios.tasks, gains, tables, strict=True)
        ]
    )


def make_evaluator(
    scenarios: Scenarios,
    backend: str,
    impl: str = "jax",
    batch: int | None = None,
    one_call: bool = True,
    devices=None,
):
    """`score(gains (S, P, K, 3), stream=None) -> ITAE (S, P, K)` (NumPy) on `backend`
    ("mujoco" or "mjx"), every scenario reading the measurement noise of `stream` (None: the
    evaluation stream). On MJX another stream swaps the noise table only: no new program.

    Args:
        scenarios: the batch's tasks.
        backend: "mujoco" (the C engine on every core) or "mjx".
        impl: MJX's implementation, "jax" or "warp".
        batch: the particles per scenario of a call (P), which MJX's warp implementation sizes
            its buffers for.
        one_call: one engine call for all scenarios (True), or the reference: one compiled
            program and call per scenario (False; MJX on one device).
        devices: MJX: the JAX devices to split the batch over; None takes all of them.

    The one-call MJX evaluator also has `score.collectives(gains)`: the cross-device operations
    compiled into that call (`exojax.engines.mjx.sharding.collectives`).
    """
    if backend != "mujoco" and loops_differ(scenarios.tasks):
        # One MJX program closes over one loop: its delay line's length, its noise's scale.
        raise ScenarioError(
            "MJX runs one [loop] for a batch: worlds of their own controller delay or encoder "
            'noise run on the C engine (run.backend = "mujoco")'
        )
    if backend == "mujoco":
        return lambda gains, stream=None: evaluate(
            scenarios, gains, one_call=one_call, stream=stream
        )
    if one_call:
        # MJX loads only where it runs.
        from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

        score = scenarios_mjx.make_evaluator(scenarios, impl, batch, devices)

        def checked(gains, stream=None):
            return score(_check_gains(scenarios, gains), stream)

        checked.collectives = score.collectives
        return checked
    return _make_each_mjx(scenarios, impl, batch)


def _make_each_mjx(scenarios: Scenarios, impl: str, batch: int | None):
    """The reference on MJX: one compiled program and call per scenario."""
    import jax.numpy as jnp  # noqa: PLC0415

    # MJX loads only where it runs.
    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    devices = [rollout_mjx.put(t, impl, batch) for t in scenarios.tasks]
    programs = [rollout_mjx.make_evaluate(t) for t in scenarios.tasks]

    def score(gains, stream=None):
        gains = jnp.asarray(_check_gains(scenarios, gains), jnp.float32)
        if impl == "warp":  # each scenario's buffers were sized for `batch` particles
            rollout_mjx.check_warp_worlds(batch, gains.shape[1])
        tables = noise_tables(scenarios, stream)
        noisy = devices
        if tables is not None:
            noisy = [rollout_mjx.with_noise(d, n) for d, n in zip(devices, tables, strict=True)]
        # Every scenario's program dispatched before any is waited on.
        out = [f(d, g) for f, d, g in zip(programs, noisy, gains, strict=True)]
        return np.stack([np.asarray(x, float) for x in out])

    return score
