"""Which engine finishes a batch of rollouts first, predicted from measured throughput.

`--backend auto` asks this. The figures are the benchmark's (`benchmarks/results.json`),
condensed per accelerator into `exojax/engines/throughput.json` by `condense`:

- MJX: steps per second at each measured batch size, read at the batch at hand by log-log
  interpolation; below the smallest batch the time per step is held, above the largest the
  throughput; and the compile time of its first call, paid once.
- The C engine: `mujoco.batch` gives each thread whole simulations, so a physics step of B
  simulations on n threads takes ceil(B / n) rounds of one thread's step, plus a fixed cost per
  step (the threads' hand-over; on the NumPy fallback also the PID law between steps). Both are
  fitted to the C-engine rows of the accelerator's host, from the same run or from a later run of
  that host kind (`entry`).

`choose` is pure: the table comes in as a dict, the answer goes out with the reason and both
predictions. `choose_backend` and `pick` ask it for a run on this machine (the accelerator JAX
sees, the packaged table, the cores), and answer an engine asked for or a resumed run's own.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
from typing import NamedTuple

from exojax.core import gainset
from exojax.engines.names import MJX_IMPLS

# Measured throughput per accelerator, condensed from benchmarks/results.json.
THROUGHPUT = pathlib.Path(__file__).resolve().parent / "throughput.json"


class Choice(NamedTuple):
    """The engine to run on, why, and the predictions behind it."""

    backend: str  # "mjx" | "mujoco"
    reason: str
    predicted_s: dict  # backend -> predicted wall seconds (absent where there is no figure)


def table_key(device: str, impl: str = "jax") -> str:
    """An entry's name: the JAX device, and which of MJX's implementations the figures are of
    (nothing for "jax", the default; " (warp)" for the warp one)."""
    return device if impl == "jax" else f"{device} ({impl})"


def figures_of(table: dict, impl: str) -> dict:
    """The entries measured on MJX's `impl`: one implementation's speed says nothing of another's,
    so `choose` never predicts the warp one's time from the JAX one's figures."""
    if impl == "jax":
        marked = tuple(table_key("", i) for i in MJX_IMPLS if i != "jax")
        return {name: e for name, e in table.items() if not name.endswith(marked)}
    return {name: e for name, e in table.items() if name.endswith(table_key("", impl))}


def condense(results: dict) -> dict:
    """One accelerator's entry for the table, from a benchmark's results.json."""
    mjx = sorted((r for r in results["rows"] if r["backend"] == "mjx"), key=lambda r: r["batch"])
    if not mjx:
        raise ValueError("the results hold no MJX rows")
    return {
        "date": results["date"],
        "command": results["command"],
        "mjx": [[r["batch"], r["steps_per_s"]] for r in mjx],
        "mjx_compile_s": max(r["first_call_s"] - r["wall_s"] for r in mjx),
        **condense_c_engine(results),
    }


def entry(results: dict, c_engine: dict | None = None) -> dict:
    """A table entry: `results` condensed, its C-engine part retaken from `c_engine` (a later
    benchmark of the same host kind) where the C engine has changed since."""
    condensed = condense(results)
    if c_engine is not None:
        condensed.update(
            condense_c_engine(c_engine),
            mujoco_date=c_engine["date"],
            mujoco_command=c_engine["command"],
        )
    return condensed


def condense_c_engine(results: dict) -> dict:
    """The C engine's part of an entry (its host's threads), from a benchmark's results.json."""
    cpu = [r for r in results["rows"] if r["backend"] == "mujoco"]
    if not cpu:
        raise ValueError("the results hold no C-engine rows")
    threads = int(results["host"]["cpu_count"])
    # Seconds per physics step = overhead + rounds x seconds per round, fitted in relative error
    # (weights 1 / w^2, so small batches count as much as large ones).
    rounds = [math.ceil(r["batch"] / threads) for r in cpu]
    per_step = [r["wall_s"] / r["steps"] for r in cpu]
    overhead, per_round = _line_fit(rounds, per_step, [1.0 / w**2 for w in per_step])
    if not per_round > 0:
        raise ValueError("the C-engine rows do not grow with the batch: no rate can be fitted")
    return {
        "mujoco_thread_steps_per_s": 1.0 / per_round,
        "mujoco_step_overhead_s": overhead,
        "threads": threads,
    }


def _line_fit(x: list, y: list, weights: list) -> tuple[float, float]:
    """Weighted least squares y = a + b x with a >= 0: through the origin (a = 0) where the x
    do not differ (a single batch size cannot separate the two) or the free fit's a is negative.
    """

    def origin() -> tuple[float, float]:
        return 0.0, sum(c * u * v for c, u, v in zip(weights, x, y, strict=True)) / sum(
            c * u * u for c, u in zip(weights, x, strict=True)
        )

    if min(x) == max(x):  # integers (rounds): an exact test, unlike a float spread
        return origin()
    total = sum(weights)
    mean_x = sum(c * v for c, v in zip(weights, x, strict=True)) / total
    mean_y = sum(c * v for c, v in zip(weights, y, strict=True)) / total
    slope = sum(
        c * (u - mean_x) * (v - mean_y) for c, u, v in zip(weights, x, y, strict=True)
    ) / sum(c * (u - mean_x) ** 2 for c, u in zip(weights, x, strict=True))
    intercept = mean_y - slope * mean_x
    return (intercept, slope) if intercept >= 0 else origin()


def mujoco_seconds_per_step(entry: dict, batch: int, threads: int) -> float:
    """One physics step of `batch` simulations on `threads` threads of the C engine."""
    rounds = math.ceil(batch / threads)
    return entry["mujoco_step_overhead_s"] + rounds / entry["mujoco_thread_steps_per_s"]


def mjx_steps_per_s(points: list, batch: int) -> float:
    """Throughput at `batch` from measured (batch, steps/s) points, log-log interpolated."""
    points = sorted(points)
    if batch <= points[0][0]:
        # Below the smallest measured batch a GPU is latency-bound: the time per step stays.
        return points[0][1] * batch / points[0][0]
    if batch >= points[-1][0]:
        return points[-1][1]
    for (b0, s0), (b1, s1) in zip(points, points[1:], strict=False):
        if b0 <= batch <= b1:
            f = (math.log(batch) - math.log(b0)) / (math.log(b1) - math.log(b0))
            return math.exp(math.log(s0) + f * (math.log(s1) - math.log(s0)))
    raise AssertionError("unreachable: batch is inside the measured range")


def predict(entry: dict, batch: int, steps: int, calls: int, threads: int) -> dict:
    """Predicted wall seconds of `calls` calls of `batch` rollouts of `steps` on each engine."""
    mjx_call = batch * steps / mjx_steps_per_s(entry["mjx"], batch)
    mujoco_call = steps * mujoco_seconds_per_step(entry, batch, threads)
    return {"mjx": entry["mjx_compile_s"] + calls * mjx_call, "mujoco": calls * mujoco_call}


def choose(
    table: dict, accelerator: str | None, batch: int, steps: int, calls: int, threads: int
) -> Choice:
    """The engine predicted to finish first on this machine.

    Args:
        table: accelerator name (as `device_name` gives it, e.g. "gpu:NVIDIA H100 80GB
            HBM3") -> `condense` entry.
        accelerator: the JAX device at hand, or None where JAX sees only the CPU.
        batch, steps, calls: rollouts per call, physics steps per rollout, calls.
        threads: the cores the C engine would run on here.
    """
    if accelerator is None:
        return Choice("mujoco", "JAX sees no accelerator", {})
    entry, source = table.get(accelerator), accelerator
    if entry is None and table:
        # Another card's figures beat none: the choice is coarse (an order of magnitude
        # separates the engines away from the crossover), and the reason says which were used.
        source = sorted(table)[0]
        entry = table[source]
    if entry is None:
        return Choice("mjx", f"no throughput figures for {accelerator}; taking MJX", {})
    predicted = predict(entry, batch, steps, calls, threads)
    backend = min(predicted, key=predicted.get)
    other = "mujoco" if backend == "mjx" else "mjx"
    figures = "" if source == accelerator else f" (figures of {source})"
    reason = (
        f"{batch} rollouts x {calls} calls predicted {predicted[backend]:.0f} s on {backend}, "
        f"{predicted[other]:.0f} s on {other} (C engine on {threads} threads{figures})"
    )
    return Choice(backend, reason, predicted)


def crossover(entry: dict, threads: int, limit: int = 1 << 16) -> int:
    """The smallest batch at which MJX runs more steps per second than the C engine on
    `threads` threads, compile excluded (`limit` where it never does below that)."""
    for batch in range(1, limit):
        cpu = batch / mujoco_seconds_per_step(entry, batch, threads)
        if mjx_steps_per_s(entry["mjx"], batch) > cpu:
            return batch
    return limit


def accelerator_present() -> bool:
    """Whether JAX sees a device other than the CPU."""
    import jax  # noqa: PLC0415  (JAX loads only where an engine is chosen)

    return jax.default_backend() != "cpu"


def device_name(backend: str) -> str:
    """Where `backend` runs, as "platform:device kind" (MJX) or "cpu:N cores (...)" (C engine)."""
    if backend == "mjx":
        import jax  # noqa: PLC0415

        d = jax.devices()[0]
        return f"{d.platform}:{getattr(d, 'device_kind', d.platform)}"
    return f"cpu:{os.cpu_count()} cores (MuJoCo C engine)"


def throughput_table() -> dict:
    """Measured throughput per accelerator (see `condense`); {} if none is kept."""
    return json.loads(THROUGHPUT.read_text()) if THROUGHPUT.exists() else {}


def rollouts_per_iteration(mode: str, particles: int, groups: int = 3, restarts: int = 1) -> int:
    """The batch of one iteration: every particle's rollout of every start and the swarms' bests
    together; a cooperative run rolls each of its `groups` swarms' particles out apart."""
    return restarts * (groups if mode == "cooperative" else 1) * particles + 1


def pick(
    asked: str,
    impl: str,
    simulations: int,
    steps: int,
    calls: int,
    started_on: str | None = None,
) -> Choice:
    """The engine to run on: the one asked for, the one a resumed run started on, or for `auto`
    the one predicted to finish `calls` engine calls of `simulations` rollouts of `steps` each
    first on this machine."""
    if asked != "auto":
        return Choice(asked, "asked for", {})
    if started_on is not None:
        # A resumed run stays on its engine: float32 MJX and the float64 C engine take
        # different paths, and only the same engine ends where the run would have.
        return Choice(started_on, "the run was started on it", {})
    accelerator = device_name("mjx") if accelerator_present() else None
    return choose(
        figures_of(throughput_table(), impl),
        None if accelerator is None else table_key(accelerator, impl),
        simulations,
        steps,
        calls,
        os.cpu_count() or 1,
    )


def choose_backend(config, steps: int, started_on: str | None = None, runs: int = 1) -> Choice:
    """The engine to tune a run's configuration (an `exojax.config.Config`) on, `pick`'s answer
    for its iterations (of `steps` each); `runs` such runs iterated together
    (`exojax.tuning.loop`) make one engine call of all their rollouts."""
    width = rollouts_per_iteration(
        config.run.mode,
        config.swarm.particles,
        gainset.groups_of(config.run.sides),
        config.swarm.restarts,
    )
    return pick(
        config.run.backend,
        config.run.mjx_impl,
        runs * width,
        steps,
        config.swarm.iterations,
        started_on,
    )
