"""R independent tuning runs iterated together: one engine call per iteration scores them all.

A run is what `exojax.tuning.single.run` tunes (Z-N centre, swarm settings, seed, mode) on one or
more scenarios of a batch (`exojax.engines.scenarios`). Over one scenario it is that tune, step for
step: the same key (`jax.random.key(seed)`, split as `tuning._Loop` does), the same rollouts (its
particles, then the swarms' bests rolled out together), the same record of the best set rolled out
together, the same measurement noise (iteration k reads `control_loop.tuning_stream(k)`, the final
re-scoring the evaluation stream) and the same final choice, so on the C engine its result equals
`tuning.run`'s for that run alone. Over several scenarios (a cohort's robust set) every particle is
rolled out on each, and each swarm's fitness is its own fitness (`swarm.to_fitness`: the group's
ITAE, or the total in joint mode) aggregated over the scenarios by `exojax.core.risk` (mean, max or
CVaR): in per-joint mode the hip swarm is scored by the aggregate of the hip's ITAE, as over one
patient it is scored by the hip's ITAE alone. A gain set as a whole (the best rolled out together,
the final choice) is judged by the aggregate of its total ITAE over the scenarios, the robust
objective itself; over one scenario both are tuning.run's numbers exactly.

Each engine call's rows are (run, scenario) pairs, each holding that run's rollouts (padded with
copies of its last to the call's widest run). The swarm updates are jitted once per distinct
(swarm settings, mode) and vmapped over the runs that share them, each run with its own key, so
a run's result never depends on who else is in the batch. Any method runs so: a group's states
(`swarm.SwarmState`, or `cmaes.CMAState` for CMA-ES) are stacked leaf by leaf. All runs share
one iteration count and one number of gain groups (K). Every iteration is checkpointed, all
runs in one checkpoint.

A margin floor (`exojax.control.margin_floor`, one per scenario, or none) weights each rollout's
ITAE by the floor's factor of its gains before the swarms see it, and the sets are compared by their
weighted totals, as `tuning.run` does; it is taken for runs over one scenario only.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from exojax.body.task import Task
from exojax.control import margin_floor
from exojax.core import loop as control_loop
from exojax.core import risk
from exojax.engines import scenarios
from exojax.optim import swarm
from exojax.runs import checkpoint
from exojax.tuning import single as tuning


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """One tuning run of a batch.

    Attributes:
        scenarios: indices into the batch's tasks it is scored on (one for a patient's own tune).
        swarm: its swarm settings (method, particles, iterations, ...).
        seed: its PRNG seed, as `[run] seed`.
        zn_gains: (K, 3) the Z-N gains its swarms are centred on.
        mode: "per_joint", "joint" or "cooperative".
        aggregate: over several scenarios, "mean", "max" or "cvar" (see `exojax.core.risk`).
        alpha: CVaR's tail fraction.
    """

    scenarios: tuple[int, ...]
    swarm: swarm.SwarmConfig
    seed: int
    zn_gains: np.ndarray
    mode: str = "per_joint"
    aggregate: str = "mean"
    alpha: float = 0.1

    @property
    def rollouts(self) -> int:
        """Rollouts per scenario and iteration: its particles and the bests rolled out together."""
        return tuning.rollouts_per_iteration(self.mode, self.swarm.particles, len(self.zn_gains))

    def reduce(self, values) -> np.ndarray:
        """Values over this run's scenarios (axis 0) as one, by its aggregate."""
        return risk.aggregate(values, self.aggregate, self.alpha, axis=0)


@dataclasses.dataclass
class Outcome:
    """A finished run: the chosen set, its ITAE per group (aggregated over the run's scenarios),
    Z-N's, which candidate won, the history, and the chosen set's ITAE on each scenario."""

    gains: np.ndarray  # (K, 3)
    itae: np.ndarray  # (K,)
    zn_itae: np.ndarray  # (K,)
    final_set: str
    history: dict
    per_scenario_itae: np.ndarray  # (n scenarios of the run, K)
    first_iteration: int = 0  # where this invocation started: > 0 after a resume


def check(runs: Sequence[Run], scenario_count: int, floors=None) -> None:
    """Runs that cannot share one batch; ValueError naming the first reason."""
    if not runs:
        raise ValueError("a batch needs at least one run")
    if floors is not None and len(floors) != scenario_count:
        raise ValueError(f"{len(floors)} margin floors for {scenario_count} scenarios")
    first = runs[0]
    for i, r in enumerate(runs):
        if floors is not None and len(r.scenarios) > 1 and any(floors[s] for s in r.scenarios):
            raise ValueError(f"run {i} has several scenarios: a margin floor takes runs of one")
        if r.swarm.restarts != 1:
            # A run's restarts would be further runs of the batch: give them as runs.
            raise ValueError(f"run {i} has {r.swarm.restarts} restarts: a batch takes one a run")
        if r.swarm.iterations != first.swarm.iterations:
            raise ValueError(
                f"run {i} has {r.swarm.iterations} iterations, run 0 has "
                f"{first.swarm.iterations}: a batch shares one iteration count"
            )
        if np.shape(r.zn_gains) != np.shape(first.zn_gains):
            raise ValueError(
                f"run {i}'s Z-N gains are {np.shape(r.zn_gains)}, run 0's "
                f"{np.shape(first.zn_gains)}: a batch shares one gain layout"
            )
        if not r.scenarios or not all(0 <= s < scenario_count for s in r.scenarios):
            raise ValueError(
                f"run {i}'s scenarios {r.scenarios} are not within 0..{scenario_count - 1}"
            )


def _groups(runs: Sequence[Run]) -> list[tuple[swarm.SwarmConfig, str, list[int]]]:
    """Runs sharing one jitted update: (swarm settings, mode, run indices), in first-seen order."""
    groups: dict = {}
    for i, r in enumerate(runs):
        groups.setdefault((r.swarm, r.mode), []).append(i)
    return [(config, mode, members) for (config, mode), members in groups.items()]


class _Batch:
    """What the iterations carry and every checkpoint holds, for all runs: per group of runs the
    stacked swarms and keys; per run the best set rolled out together and the history."""

    def __init__(self, runs: Sequence[Run]):
        self.runs = list(runs)
        self.groups = _groups(runs)
        self.states, self.keys = [], []
        for config, mode, members in self.groups:
            states, keys = [], []
            for i in members:  # as tuning._Loop, run by run
                key, key_init = jax.random.split(jax.random.key(runs[i].seed))
                center = swarm.swarm_center(jnp.asarray(runs[i].zn_gains, jnp.float32), mode)
                states.append(swarm.init(key_init, jnp.asarray(center), config))
                keys.append(key)
            self.states.append(jax.tree.map(lambda *x: jnp.stack(x), *states))
            self.keys.append(jnp.stack(keys))
        groups_k = len(runs[0].zn_gains)
        self.combined_gains = np.stack([np.asarray(r.zn_gains, np.float32) for r in runs])
        self.combined_itae = np.full((len(runs), groups_k), np.inf)
        self.combined_total = np.full(len(runs), np.inf)
        self.names = [tuning.swarm_names(r.mode, groups_k) for r in runs]
        self.history = [tuning.empty_history(names) for names in self.names]

    def snapshot(self) -> dict:
        return {
            "swarms": list(self.states),
            "keys": [checkpoint.key_data(k) for k in self.keys],
            "combined": {
                "gains": self.combined_gains,
                "itae": self.combined_itae,
                "total": self.combined_total,
            },
        }

    def restore(self, checkpoints: checkpoint.Checkpoints) -> int:
        """Take the last checkpoint's state, if there is one; the first iteration left to run."""
        last = checkpoints.latest()
        if last is None:
            return 0
        live = self.snapshot()
        restored, history = checkpoints.restore(last, live)
        # Each group's leaves in its live state's structure: a SwarmState, or a CMAState with
        # evosax's state inside, whichever its method started.
        self.states = [
            jax.tree.unflatten(jax.tree.structure(state), jax.tree.leaves(saved))
            for state, saved in zip(live["swarms"], restored["swarms"], strict=True)
        ]
        self.keys = [jax.random.wrap_key_data(jnp.asarray(k)) for k in restored["keys"]]
        self.combined_gains = np.array(restored["combined"]["gains"])
        self.combined_itae = np.array(restored["combined"]["itae"])
        self.combined_total = np.array(restored["combined"]["total"])
        self.history = list(history["runs"])
        return last + 1

    def global_fitness(self) -> list[np.ndarray]:
        """Every run's swarms' best fitness (G,), read back once per group."""
        out: list = [None] * len(self.runs)
        for g, (_, _, members) in enumerate(self.groups):
            values = np.asarray(self.states[g].global_fitness)
            for j, i in enumerate(members):
                out[i] = values[j]
        return out

    def state_of(self, run: int) -> swarm.SwarmState:
        """Run `run`'s own swarm state, out of its group's stack."""
        for g, (_, _, members) in enumerate(self.groups):
            if run in members:
                j = members.index(run)
                return jax.tree.map(lambda x, j=j: x[j], self.states[g])
        raise IndexError(run)


def _layout(runs: Sequence[Run]) -> list[tuple[int, int]]:
    """The engine call's rows: (run, scenario) in run order."""
    return [(i, s) for i, r in enumerate(runs) for s in r.scenarios]


def _pad(rows: list[np.ndarray]) -> np.ndarray:
    """Rows (n_i, K, 3) as one (len, max n_i, K, 3), each padded with copies of its last."""
    width = max(len(r) for r in rows)
    return np.stack([np.concatenate([r, np.repeat(r[-1:], width - len(r), axis=0)]) for r in rows])


def _rows_of(batch: _Batch, runs: Sequence[Run]) -> tuple[list[np.ndarray], list]:
    """Every run's rollouts of this iteration (its particles, then its bests together) and the
    bests fed to it (`positions_before`)."""
    gains: list = [None] * len(runs)
    before: list = [None] * len(runs)
    for g, (_, mode, members) in enumerate(batch.groups):
        state = batch.states[g]
        particles = jax.vmap(lambda p, c, m=mode: swarm.to_gains(p, m, c))(
            state.position, state.global_position
        )
        combined = jax.vmap(lambda c, m=mode: swarm.best_set(c, m))(state.global_position)
        for j, i in enumerate(members):
            rows = jnp.concatenate([particles[j], combined[j][None]])
            gains[i] = np.asarray(rows, float)
            before[i] = state.global_position[j]
    return gains, before


def _update_programs(groups) -> list[Callable]:
    """One jitted update per group, vmapped over its runs: (keys, states, fitness) -> (states,
    keys), each run's key split as `tuning.make_iteration` splits it."""

    def make(config):
        update = functools.partial(swarm.update, config=config)

        def one(key, state, fitness):
            key, key_update = jax.random.split(key)
            return update(key_update, state, fitness), key

        return jax.jit(jax.vmap(one))

    return [make(config) for config, _, _ in groups]


def run(
    tasks: Sequence[Task],
    runs: Sequence[Run],
    checkpoints: checkpoint.Checkpoints | None = None,
    backend: str = "mujoco",
    mjx_impl: str = "jax",
    progress: Callable[[int, int, float], None] | None = None,
    stop_after: int | None = None,
    floors: Sequence[margin_floor.MarginFloor | None] | None = None,
) -> list[Outcome] | None:
    """Tune every run together; their outcomes in run order, or None where `stop_after` ended it.

    Args:
        tasks: the scenarios (one structure, one horizon) that runs index.
        runs: the runs.
        checkpoints: where every iteration is saved (all runs in one checkpoint) and a resumed
            batch restarts from; None keeps nothing.
        backend: "mujoco" (the C engine) or "mjx", as `scenarios.make_evaluator` takes it.
        mjx_impl: MJX's implementation, where the backend is MJX.
        progress: called after every iteration with (k, K, seconds).
        stop_after: end (as if killed) after this many iterations of this invocation: for tests.
        floors: each scenario's margin floor (`margin_floor.MarginFloor.of_task`) or None; None
            for all: no floor.

    Raises:
        ValueError: runs that cannot share one batch (see `check`).
        scenarios.ScenarioError: tasks that cannot share one batch.
    """
    check(runs, len(tasks), floors)
    floors = _Floors(floors)
    layout = _layout(runs)
    call = scenarios.stack([tasks[s] for _, s in layout])
    width = max(r.rollouts for r in runs)
    # On the C engine the small jitted updates run on the host's CPU even beside an accelerator.
    where = jax.devices("cpu")[0] if backend == "mujoco" else None
    with jax.default_device(where):
        batch = _Batch(runs)
        start = 0 if checkpoints is None else batch.restore(checkpoints)
        score = scenarios.make_evaluator(call, backend, mjx_impl, width)
        finished = _iterate(
            batch, runs, layout, score, checkpoints, start, stop_after, progress, floors
        )
        if not finished:
            return None
        final_score = scenarios.make_evaluator(call, backend, mjx_impl, 3)
        return _finish(batch, runs, layout, final_score, start, floors)


class _Floors:
    """The scenarios' margin floors: the weighted ITAE of a run's gain sets on its scenarios."""

    def __init__(self, floors):
        self.floors = None if floors is None or not any(floors) else list(floors)

    def weighted(self, r: Run, gains, itae) -> np.ndarray:
        """`itae` (scenarios, n, K) of the sets `gains` (n, K, 3) on `r`'s scenarios, each times
        its floor's factor; unchanged (the same array) without floors."""
        if self.floors is None:
            return itae
        factors = [
            np.ones(itae.shape[1:]) if self.floors[s] is None else self.floors[s].factor(gains)
            for s in r.scenarios
        ]
        return itae * np.stack(factors)


def _split_scores(itae: np.ndarray, runs, layout, rows_per_run) -> list[np.ndarray]:
    """The call's ITAE (rows, width, K) back to each run: (its scenarios, its rollouts, K)."""
    per_run: list = [[] for _ in runs]
    for (i, _), scores in zip(layout, itae, strict=True):
        per_run[i].append(scores[: rows_per_run[i]])
    return [np.stack(s) for s in per_run]


def _iterate(batch, runs, layout, score, checkpoints, start, stop_after, progress, floors) -> bool:
    """Iterations `start` .. K - 1; False where `stop_after` ended them first."""
    total = runs[0].swarm.iterations
    last = total if stop_after is None else min(total, start + stop_after)
    updates = _update_programs(batch.groups)
    elapsed = batch.history[0]["elapsed_s"]
    origin = time.perf_counter() - (elapsed[-1] if elapsed else 0.0)
    tick = time.perf_counter()
    for k in range(start, last):
        gains, before = _rows_of(batch, runs)
        # Iteration k's noise, as tuning.make_iteration reads it (a resume draws the same).
        itae = score(_pad([gains[i] for i, _ in layout]), control_loop.tuning_stream(k))
        scores = _split_scores(np.asarray(itae, np.float64), runs, layout, [len(g) for g in gains])
        weighted = [floors.weighted(r, gains[i], scores[i]) for i, r in enumerate(runs)]
        for g, (_, mode, members) in enumerate(batch.groups):
            # Each scenario's fitness as tuning computes it, then over the scenarios.
            fitness = [
                runs[i].reduce(
                    np.stack(
                        [
                            swarm.to_fitness(jnp.asarray(s[:-1], jnp.float32), mode)
                            for s in weighted[i]
                        ]
                    )
                )
                for i in members
            ]
            state, batch.keys[g] = updates[g](
                batch.keys[g], batch.states[g], jnp.asarray(np.stack(fitness), jnp.float32)
            )
            batch.states[g] = state
        now = time.perf_counter()
        seconds, tick = now - tick, now
        bests = batch.global_fitness()
        for i, r in enumerate(runs):
            together = scores[i][:, -1], weighted[i][:, -1]
            _record(batch, i, r, k, before[i], together, bests[i], seconds, now - origin, floors)
        if checkpoints is not None:
            checkpoints.save(k, batch.snapshot(), {"runs": batch.history})
        if progress is not None:
            progress(k + 1, total, seconds)
    return last == total


def _total(itae_per_scenario: np.ndarray, r: Run) -> float:
    """A run's one number for a gain set: its scenarios' total ITAE, aggregated."""
    return float(r.reduce(np.asarray(itae_per_scenario).sum(axis=-1)))


def _record(batch, i, r: Run, k, positions_before, together, best, seconds, elapsed, floors):
    """Iteration k's history of run i, as `tuning._Loop.record` keeps it. `together` is the
    bests' ITAE (scenarios, K) and the same weighted by the floors, `best` the swarms' best
    fitness after the update; the best set yet is the one of lowest aggregated (weighted) total."""
    together, weighted = together
    total = _total(together, r)
    if floors.floors is None:
        better = total < batch.combined_total[i]
    else:  # one scenario: the record's own ITAE weighted again, as tuning._Loop does
        gains = np.asarray(batch.combined_gains[i], float)[None]
        record = floors.weighted(r, gains, batch.combined_itae[i][None, None])
        better = _total(weighted, r) < record.sum()
    if better:
        batch.combined_gains[i] = np.asarray(swarm.best_set(positions_before, r.mode), np.float32)
        batch.combined_itae[i] = r.reduce(together)
        batch.combined_total[i] = total
    history = batch.history[i]
    history["combined"].append(float(batch.combined_total[i]))
    for n, value in zip(batch.names[i], best, strict=True):
        history["best"][n].append(float(value))
    if r.swarm.method in swarm.SWARM_METHODS:
        coefficients = [float(s(k)) for s in swarm.schedules(r.swarm)]
    else:  # CMA-ES has no such coefficients (tuning records None likewise)
        coefficients = [None] * 3
    for name, value in zip(("w", "c1", "c2"), coefficients, strict=True):
        history[name].append(value)
    history["iteration_s"].append(seconds)
    history["elapsed_s"].append(elapsed)


def _finish(batch, runs, layout, score, start: int, floors) -> list[Outcome]:
    """Each run's better (in its total ITAE) of the swarms' final bests and the best set rolled
    out together, both and Z-N re-scored in one call, as `tuning._finish` chooses."""
    candidates = [
        [
            np.asarray(swarm.best_set(batch.state_of(i).global_position, r.mode), float),
            np.asarray(batch.combined_gains[i], float),
            np.asarray(r.zn_gains, float),
        ]
        for i, r in enumerate(runs)
    ]
    itae = score(np.stack([np.stack(candidates[i]) for i, _ in layout]))
    scores = _split_scores(np.asarray(itae, np.float64), runs, layout, [3] * len(runs))
    outcomes = []
    for i, r in enumerate(runs):
        per_scenario = scores[i]  # (scenarios, 3 candidates, K)
        weighted = floors.weighted(r, np.stack(candidates[i]), per_scenario)
        totals = [_total(weighted[:, c], r) for c in range(2)]
        chosen = int(np.argmin(totals))
        outcomes.append(
            Outcome(
                gains=candidates[i][chosen],
                itae=r.reduce(per_scenario[:, chosen]),
                zn_itae=r.reduce(per_scenario[:, 2]),
                final_set=("swarm bests", "best rolled out together")[chosen],
                history=batch.history[i],
                per_scenario_itae=per_scenario[:, chosen],
                first_iteration=start,
            )
        )
    return outcomes
