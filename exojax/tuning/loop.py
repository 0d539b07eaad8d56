"""The tuning loop: R independent runs iterated together, one engine call per iteration.

Every tune goes through it: `exojax.tuning.run` is one run of it, the comparison, the methods
study and the cohort many. A run (`exojax.tuning.state.Run`: Z-N centre, swarm settings, seed,
mode) is scored on one or more scenarios of a batch (`exojax.engines.scenarios`). Its key is
`jax.random.key(seed)`, split before each use, so a run's result never depends on who else is in
the batch. Iteration k rolls out every run's particles and its swarms' bests together (the last
row), reading the loop's measurement noise of stream `control_loop.tuning_stream(k)` (a resumed
run draws what an uninterrupted one did); the swarms are updated from the rollouts' fitness;
the best set rolled out together is kept as a record. At the end each run takes the better, in
total ITAE, of its swarms' final bests and that record, both re-scored (with Z-N's) on the
evaluation stream by the same evaluator at the same width.

Over several scenarios (a cohort's robust set) every particle is rolled out on each, and each
swarm's fitness is its own fitness (`swarm.to_fitness`: the group's ITAE, or the total in joint
mode) aggregated over the scenarios by `exojax.core.risk` (mean, max or CVaR); a gain set as a
whole is judged by the aggregate of its total ITAE, the robust objective itself. Over one
scenario both are the plain numbers.

Each engine call's rows are (run, scenario) pairs, each holding that run's rollouts padded with
copies of its last to the call's width. The swarm updates are jitted once per distinct (swarm
settings, mode) and vmapped over the runs that share them; any method runs so (a group's
`swarm.SwarmState`s, or `cmaes.CMAState`s, are stacked leaf by leaf), restarts included. All
runs share one iteration count and one number of gain groups (K). Every iteration is
checkpointed, all runs in one checkpoint (`exojax.tuning.state.Batch`).

A margin floor (`exojax.control.margin_floor`, one per scenario, or none) weights each rollout's
ITAE by the floor's factor of its gains before the swarms see it, and sets are compared by their
weighted totals. A run over several scenarios (the worlds of a robust tune) is held by its
scenarios' worst margins: each group's factor is the largest of its scenarios' factors, the same
on every scenario, so the aggregate over them is scaled by it. A floor under the steps at a torque
limit (`[control] max_limit_fraction`) is no business of the loop's: each engine's score already
carries its factor (`exojax.core.metrics.limited`), which the margin floor's then multiplies; the
final candidates are then also scored without it, so that a run reports its sets' own ITAE.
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
from exojax.engines import scenarios
from exojax.optim import swarm
from exojax.runs import checkpoint
from exojax.tuning.state import Batch, Run  # noqa: F401  (Run: the loop's input, named here)

# The final candidates of a run: the swarms' final bests, the best set rolled out together, Z-N.
CANDIDATES = 3
FINAL_SETS = ("swarm bests", "best rolled out together")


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
        if floors is not None and len(r.scenarios) > 1 and not _all_or_none(floors, r):
            raise ValueError(f"run {i}'s scenarios have a margin floor on some and not others")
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


def _layout(runs: Sequence[Run]) -> list[tuple[int, int]]:
    """The engine call's rows: (run, scenario) in run order."""
    return [(i, s) for i, r in enumerate(runs) for s in r.scenarios]


def _pad(rows: list[np.ndarray], width: int) -> np.ndarray:
    """Rows (n_i, K, 3) as one (len, width, K, 3), each padded with copies of its last."""
    return np.stack([np.concatenate([r, np.repeat(r[-1:], width - len(r), axis=0)]) for r in rows])


def _rows_of(batch: Batch, runs: Sequence[Run]) -> tuple[list[np.ndarray], list]:
    """Every run's rollouts of this iteration (its particles, then its bests together) and the
    bests rolled out together (the set the record may take)."""
    gains: list = [None] * len(runs)
    together: list = [None] * len(runs)
    for g, (config, mode, members) in enumerate(batch.groups):
        state, restarts = batch.states[g], config.restarts
        columns = runs[members[0]].columns  # 4 where the filter's Tf is tuned
        particles = jax.vmap(
            lambda p, c, m=mode, n=restarts, w=columns: swarm.to_gains(p, m, c, n, w)
        )(state.position, state.global_position)
        combined = jax.vmap(
            lambda c, f, m=mode, n=restarts, w=columns: swarm.best_set(c, m, f, n, w)
        )(state.global_position, state.global_fitness)
        for j, i in enumerate(members):
            rows = jnp.concatenate([particles[j], combined[j][None]])
            gains[i] = np.asarray(rows, float)
            together[i] = combined[j]
    return gains, together


def _update_programs(groups, runs) -> list[Callable]:
    """One jitted update per group, vmapped over its runs: (keys, states, fitness) -> (states,
    keys), each run's key split before its update."""

    def make(config, tau_bounds):
        update = functools.partial(swarm.update, config=config, tau_bounds=tau_bounds)

        def one(key, state, fitness):
            key, key_update = jax.random.split(key)
            return update(key_update, state, fitness), key

        return jax.jit(jax.vmap(one))

    return [make(config, runs[members[0]].tau_bounds) for config, _, members in groups]


def run(
    tasks: Sequence[Task],
    runs: Sequence[Run],
    checkpoints: checkpoint.Checkpoints | None = None,
    backend: str = "mujoco",
    mjx_impl: str = "jax",
    progress: Callable[[int, int, float, list], None] | None = None,
    stop_after: int | None = None,
    floors: Sequence[margin_floor.MarginFloor | None] | None = None,
    origin: float | None = None,
) -> list[Outcome] | None:
    """Tune every run together; their outcomes in run order, or None where `stop_after` ended it.

    Args:
        tasks: the scenarios (one structure, one horizon) that runs index.
        runs: the runs.
        checkpoints: where every iteration is saved (all runs in one checkpoint) and a resumed
            batch restarts from; None keeps nothing.
        backend: "mujoco" (the C engine) or "mjx", as `scenarios.make_evaluator` takes it.
        mjx_impl: MJX's implementation, where the backend is MJX.
        progress: called after every iteration with (k, K, seconds, each run's best fitness
            per swarm (G,)).
        stop_after: end (as if killed) after this many iterations of this invocation: for tests.
        floors: each scenario's margin floor (`margin_floor.MarginFloor.of_task`) or None; None
            for all: no floor.
        origin: the perf_counter at which the run began (its history's elapsed time counts from
            it, less a resumed run's earlier time); None: when the iterations begin.

    Raises:
        ValueError: runs that cannot share one batch (see `check`).
        scenarios.ScenarioError: tasks that cannot share one batch.
    """
    check(runs, len(tasks), floors)
    floors = _Floors(floors, backend)
    layout = _layout(runs)
    call = scenarios.stack([tasks[s] for _, s in layout])
    # One evaluator, one width, for the iterations and the final candidates alike: a second
    # width would be a second compiled program on MJX, whose float32 results may differ.
    width = max(max(r.rollouts for r in runs), CANDIDATES)
    # On the C engine the small jitted updates run on the host's CPU even beside an accelerator.
    where = jax.devices("cpu")[0] if backend == "mujoco" else None
    with jax.default_device(where):
        batch = Batch(runs)
        start = 0 if checkpoints is None else batch.restore(checkpoints)
        # One scenario on MJX has no leaves to stack: its own program (vmapped over particles
        # alone), whose float32 sums are those a single tune has always reported.
        one_call = backend != "mjx" or len(call) > 1
        score = scenarios.make_evaluator(call, backend, mjx_impl, width, one_call=one_call)
        own = _own_itae_evaluator(call, backend, mjx_impl, width, one_call)
        elapsed = batch.history[0]["elapsed_s"]
        origin = (time.perf_counter() if origin is None else origin) - (
            elapsed[-1] if elapsed else 0.0
        )
        loop = _Iterations(batch, runs, layout, score, width, floors, own)
        if not loop.iterate(checkpoints, start, stop_after, progress, origin):
            return None
        return loop.finish(start)


def _own_itae_evaluator(call, backend: str, mjx_impl: str, width: int, one_call: bool):
    """Where the scenarios hold a floor under the steps at a torque limit (in the engine's score),
    an evaluator of the same tasks without it: the final candidates' own ITAE, reported as the
    margin floor's runs report theirs; None without such a floor (nothing more is compiled)."""
    if not any(t.control.max_limit_fraction > 0 for t in call.tasks):
        return None
    unheld = [
        dataclasses.replace(t, control=dataclasses.replace(t.control, max_limit_fraction=0.0))
        for t in call.tasks
    ]
    return scenarios.make_evaluator(
        scenarios.stack(unheld), backend, mjx_impl, width, one_call=one_call
    )


class _Floors:
    """The scenarios' margin floors: the weighted ITAE of a run's gain sets on its scenarios."""

    def __init__(self, floors, backend: str):
        self.floors = None if floors is None or not any(floors) else list(floors)
        # MJX's float32 scores are weighed in float32 (on the host, as the fused MJX program of a
        # single tune did on the device); the C engine's float64 scores are weighed as such.
        self.fitness_dtype = np.float32 if backend == "mjx" else np.float64

    def holds(self, r: Run) -> bool:
        """Whether a floor holds run `r` (then on every one of its scenarios: `check`)."""
        return self.floors is not None and any(self.floors[s] for s in r.scenarios)

    def factors(self, r: Run, gains) -> np.ndarray | None:
        """(scenarios, n, K) each floor's factor of the sets `gains` (n, K, 3); None: no floor.
        A run of several scenarios takes their worst (largest) factor on each of them."""
        if self.floors is None:
            return None
        # A robust tune's worlds each hold their own linearisation: evaluated side by side.
        each = margin_floor.factors([self.floors[s] for s in r.scenarios], gains)
        if len(r.scenarios) == 1:
            return each
        return np.broadcast_to(each.max(axis=0), each.shape)

    @staticmethod
    def weighted(itae, factors) -> np.ndarray:
        """`itae` (scenarios, n, K) times the factors; unchanged (the same array) without."""
        return itae if factors is None else itae * factors

    def fitness(self, itae, factors) -> np.ndarray:
        """The swarms' input: the rollouts' ITAE weighted as the engine weighs them."""
        if factors is None:
            return itae
        dtype = self.fitness_dtype
        return (itae.astype(dtype) * factors.astype(dtype)).astype(np.float64)


def _all_or_none(floors, r: Run) -> bool:
    """Whether every scenario of run `r` has a floor, or none has."""
    held = [floors[s] is not None for s in r.scenarios]
    return all(held) or not any(held)


def _split_scores(itae: np.ndarray, runs, layout, rows_per_run) -> list[np.ndarray]:
    """The call's ITAE (rows, width, K) back to each run: (its scenarios, its rollouts, K)."""
    per_run: list = [[] for _ in runs]
    for (i, _), scores in zip(layout, itae, strict=True):
        per_run[i].append(scores[: rows_per_run[i]])
    return [np.stack(s) for s in per_run]


def _total(itae_per_scenario: np.ndarray, r: Run) -> float:
    """A run's one number for a gain set: its scenarios' total ITAE, aggregated."""
    return float(r.reduce(np.asarray(itae_per_scenario).sum(axis=-1)))


class _Iterations:
    """The batch's iterations and its final choice, on one evaluator of one width."""

    def __init__(self, batch: Batch, runs, layout, score, width: int, floors: _Floors, own=None):
        self.batch, self.runs, self.layout = batch, list(runs), layout
        self.score, self.width, self.floors = score, width, floors
        self.own = own  # the score without the torque-limit floor, or None where there is none

    def _scores(self, gains: list[np.ndarray], stream, score=None) -> list[np.ndarray]:
        """Each run's rows scored on its scenarios in one engine call: (scenarios, rows, K)."""
        score = self.score if score is None else score
        itae = score(_pad([gains[i] for i, _ in self.layout], self.width), stream)
        rows = [len(g) for g in gains]
        return _split_scores(np.asarray(itae, np.float64), self.runs, self.layout, rows)

    def iterate(self, checkpoints, start, stop_after, progress, origin) -> bool:
        """Iterations `start` .. K - 1; False where `stop_after` ended them first."""
        batch, runs, floors = self.batch, self.runs, self.floors
        total = runs[0].swarm.iterations
        last = total if stop_after is None else min(total, start + stop_after)
        updates = _update_programs(batch.groups, runs)
        tick = time.perf_counter()
        for k in range(start, last):
            gains, together = _rows_of(batch, runs)
            # Iteration k reads the loop's noise of its own stream: a resume draws the same.
            scores = self._scores(gains, control_loop.tuning_stream(k))
            factors = [floors.factors(r, gains[i]) for i, r in enumerate(runs)]
            for g, (config, mode, members) in enumerate(batch.groups):
                # Each scenario's fitness as the swarms read it, then over the scenarios.
                fitness = [
                    runs[i].reduce(
                        np.stack(
                            [
                                swarm.to_fitness(
                                    jnp.asarray(s[:-1], jnp.float32), mode, config.restarts
                                )
                                for s in floors.fitness(scores[i], factors[i])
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
            bests = batch.best_fitness()
            for i, r in enumerate(runs):
                row = scores[i][:, -1]
                self._record(i, r, k, together[i], row, bests[i], seconds, now - origin)
            if checkpoints is not None:
                checkpoints.save(k, batch.snapshot(), batch.histories())
            if progress is not None:
                progress(k + 1, total, seconds, bests)
        return last == total

    def _record(self, i, r: Run, k, candidate, together, best, seconds, elapsed):
        """Iteration k's history of run i. `candidate` (K, 3) is the set its swarms' bests made
        before the update, rolled out together with ITAE `together` (scenarios, K); `best` the
        swarms' best fitness after it. The record keeps the set of lowest aggregated total, each
        group's aggregated ITAE times its floor's factor where there are floors (over several
        scenarios their worst)."""
        batch = self.batch
        total = _total(together, r)
        if not self.floors.holds(r):
            better = total < batch.combined_total[i]
        else:  # each set's factor computed alone, as a set is judged wherever it is judged
            new = r.reduce(together) * self.floors.factors(r, candidate[None])[0, 0]
            kept = np.asarray(batch.combined_gains[i], float)[None]
            record = batch.combined_itae[i] * self.floors.factors(r, kept)[0, 0]
            better = float(new.sum()) < float(record.sum())
        if better:
            batch.combined_gains[i] = np.asarray(candidate, np.float32)
            batch.combined_itae[i] = r.reduce(together)
            batch.combined_total[i] = total
        history = batch.history[i]
        history["combined"].append(float(batch.combined_total[i]))
        for n, value in zip(batch.names[i], best, strict=True):
            history["best"][n].append(float(value))
        if r.swarm.method in swarm.SWARM_METHODS:
            coefficients = [float(s(k)) for s in swarm.schedules(r.swarm)]
        else:  # CMA-ES has no such coefficients
            coefficients = [None] * 3
        for name, value in zip(("w", "c1", "c2"), coefficients, strict=True):
            history[name].append(value)
        history["iteration_s"].append(seconds)
        history["elapsed_s"].append(elapsed)

    def finish(self, start: int) -> list[Outcome]:
        """Each run's better (in its total ITAE, weighted by its floors) of the swarms' final
        bests, whose last update no rollout has seen together, and the best set rolled out
        together; both, and Z-N, re-scored in one call on the evaluation stream."""
        batch, runs = self.batch, self.runs
        candidates = [
            np.stack(
                [
                    np.asarray(r.best_set(batch.state_of(i)), float),
                    np.asarray(batch.combined_gains[i], float),
                    np.asarray(r.zn_gains, float),
                ]
            )
            for i, r in enumerate(runs)
        ]
        scores = self._scores(candidates, None)
        # With a torque-limit floor the choice reads the held scores, the report the sets' own.
        own = scores if self.own is None else self._scores(candidates, None, self.own)
        outcomes = []
        for i, r in enumerate(runs):
            per_scenario = own[i]  # (scenarios, 3 candidates, K)
            factors = self.floors.factors(r, candidates[i])
            weighted = self.floors.weighted(scores[i], factors)
            chosen = int(np.argmin([_total(weighted[:, c], r) for c in range(2)]))
            outcomes.append(
                Outcome(
                    gains=candidates[i][chosen],
                    itae=r.reduce(per_scenario[:, chosen]),
                    zn_itae=r.reduce(per_scenario[:, 2]),
                    final_set=FINAL_SETS[chosen],
                    history=batch.history[i],
                    per_scenario_itae=per_scenario[:, chosen],
                    first_iteration=start,
                )
            )
        return outcomes
