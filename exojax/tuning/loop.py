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
copies of its last to the call's width. The programs that read and move the swarms (the rows,
each scenario's fitness, the update) are jitted once per distinct (swarm settings, mode) and
vmapped over the runs that share them (`exojax.tuning.programs`), one call and one copy to the
host per group and iteration; any method runs so (a group's `swarm.SwarmState`s, or
`cmaes.CMAState`s, are stacked leaf by leaf), restarts included. The aggregate over scenarios
stays NumPy's float64, over the group's runs at once (`reduce_stacked`). All runs share one
iteration count and one number of gain groups (K). Every iteration is checkpointed, all runs in
one checkpoint (`exojax.tuning.state.Batch`); its history keeps each iteration's seconds
(`iteration_s`) and the part of them not spent waiting on the engine (`host_s`).

The margin floors' factors of the iteration's sets are computed on a worker thread while the
engine rolls them out, whatever the engine: the C engine and MJX on Warp's kernels return only
when their rollouts are done (on an H200, an asynchronous dispatch on Warp's kernels still came
back with them done: `benchmarks/h200-2026-12-25/robust-warp-cvar/`), so the factors computed
between calls would have waited for them. The factors do not depend on when they are computed:
the results are the same to the bit.

A margin floor (`exojax.control.margin_floor`, one per scenario, or none) weights each rollout's
ITAE by the floor's factor of its gains before the swarms see it, and sets are compared by their
weighted totals. A run over several scenarios (the worlds of a robust tune) is held by its
scenarios' worst margins: each group's factor is the largest of its scenarios' factors (or their
mean or CVaR, `Run.floor_over`; `exojax.tuning.floors`), the same on every scenario, so the
aggregate over them is scaled by it. A floor under the steps at a torque
limit (`[control] max_limit_fraction`) is no business of the loop's: each engine's score already
carries its factor (`exojax.core.metrics.limited`), which the margin floor's then multiplies; the
final candidates are then also scored without it, so that a run reports its sets' own ITAE.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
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
from exojax.tuning import programs
from exojax.tuning.floors import Floors, all_or_none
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
        if floors is not None and len(r.scenarios) > 1 and not all_or_none(floors, r):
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
    floors = Floors(floors, backend)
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


def _split_scores(itae: np.ndarray, runs, layout, rows_per_run) -> list[np.ndarray]:
    """The call's ITAE (rows, width, K) back to each run: (its scenarios, its rollouts, K)."""
    per_run: list = [[] for _ in runs]
    for (i, _), scores in zip(layout, itae, strict=True):
        per_run[i].append(scores[: rows_per_run[i]])
    return [np.stack(s) for s in per_run]


def _total(itae_per_scenario: np.ndarray, r: Run) -> float:
    """A run's one number for a gain set: its scenarios' total ITAE, aggregated."""
    return float(r.reduce(np.asarray(itae_per_scenario).sum(axis=-1)))


@dataclasses.dataclass
class _Group:
    """One group of runs (`exojax.tuning.state.groups_of`) as the iterations read it: its jitted
    programs and where its runs' rows lie in the engine call."""

    members: list[int]  # the runs, in the group's stacking order
    rows: Callable  # `programs.make_rows`
    fitness: Callable  # `programs.make_fitness`
    update: Callable  # `programs.make_update`
    call_rows: np.ndarray  # (rows,) the engine call's rows of the group's runs
    sources: np.ndarray  # (rows,) each of those rows' run, as a position in `members`
    # Runs of one scenario count and aggregate, whose fitness is reduced as one stack:
    # (positions in `members` (R,), the call's rows of each (R, scenarios)).
    parts: list[tuple[np.ndarray, np.ndarray]]


def _groups(batch: Batch, runs, layout) -> list[_Group]:
    """The batch's groups, each with its programs built once."""
    rows_of_run: dict = {}
    for row, (i, _) in enumerate(layout):
        rows_of_run.setdefault(i, []).append(row)
    out = []
    for config, mode, members in batch.groups:
        first = runs[members[0]]
        parts: dict = {}
        for j, i in enumerate(members):
            r = runs[i]
            parts.setdefault((len(r.scenarios), r.aggregate, r.alpha), []).append(j)
        call_rows = [row for i in members for row in rows_of_run[i]]
        sources = [j for j, i in enumerate(members) for _ in rows_of_run[i]]
        out.append(
            _Group(
                members=list(members),
                rows=programs.make_rows(config, mode, first.columns),
                fitness=programs.make_fitness(mode, config.restarts),
                update=programs.make_update(config, first.tau_bounds),
                call_rows=np.asarray(call_rows),
                sources=np.asarray(sources),
                parts=[
                    (np.asarray(js), np.asarray([rows_of_run[members[j]] for j in js]))
                    for js in parts.values()
                ],
            )
        )
    return out


def reduce_stacked(values: np.ndarray, r: Run) -> np.ndarray:
    """`values` (runs, scenarios, ...) of runs of `r`'s aggregate reduced over the scenarios,
    each run's as `r.reduce` reduces it alone (tests/test_loop_programs.py holds them equal).

    One run is reduced alone. Several are laid out scenario-major and contiguous, so that NumPy
    sums each column in the order a run alone is summed in (down the scenario axis, element by
    element); over one scenario every aggregate is the value itself."""
    if len(values) == 1:
        return r.reduce(values[0])[None]
    if values.shape[1] == 1 or values[0, 0].size > 1:
        return r.reduce(np.ascontiguousarray(np.moveaxis(values, 1, 0)))
    return np.stack([r.reduce(v) for v in values])  # one value a scenario: NumPy sums pairwise


class _Iterations:
    """The batch's iterations and its final choice, on one evaluator of one width."""

    def __init__(self, batch: Batch, runs, layout, score, width: int, floors: Floors, own=None):
        self.batch, self.runs, self.layout = batch, list(runs), layout
        self.score, self.width, self.floors = score, width, floors
        self.own = own  # the score without the torque-limit floor, or None where there is none
        self.groups = _groups(batch, self.runs, layout)
        self.run_rows: dict = {}  # each run's rows of the engine call, in its scenarios' order
        for row, (i, _) in enumerate(layout):
            self.run_rows.setdefault(i, []).append(row)
        self.group_of = {i: g for g, group in enumerate(self.groups) for i in group.members}
        self.waited = 0.0  # seconds spent waiting on the engine since the last iteration's end
        self.alone: dict = {}  # run -> {a set's bytes: its floors' factor}: `_alone`

    def _engine(self, gains: np.ndarray, stream, score=None) -> np.ndarray:
        """One engine call of `gains` (rows, width, K, C): its ITAE (rows, width, K), the call's
        time counted as the engine's (`host_s` is the rest of an iteration)."""
        score = self.score if score is None else score
        start = time.perf_counter()
        itae = np.asarray(score(gains, stream), np.float64)
        self.waited += time.perf_counter() - start
        return itae

    def _scores(self, gains: list[np.ndarray], stream, score=None) -> list[np.ndarray]:
        """Each run's rows scored on its scenarios in one engine call: (scenarios, rows, K)."""
        itae = self._engine(_pad([gains[i] for i, _ in self.layout], self.width), stream, score)
        rows = [len(g) for g in gains]
        return _split_scores(itae, self.runs, self.layout, rows)

    def _rows(self) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
        """Every run's rollouts of this iteration (its particles, then its bests together), the
        bests rolled out together (the set the record may take), and the engine call's gains:
        each run's rows on each of its scenarios, padded with copies of its last to the width."""
        gains: list = [None] * len(self.runs)
        together: list = [None] * len(self.runs)
        call = None
        for g, group in enumerate(self.groups):
            rows, combined = group.rows(self.batch.states[g])
            rows, combined = np.asarray(rows, float), np.asarray(combined)
            if call is None:
                call = np.empty((len(self.layout), self.width, *rows.shape[2:]))
            n = rows.shape[1]
            call[group.call_rows, :n] = rows[group.sources]
            call[group.call_rows, n:] = rows[group.sources, -1:]
            for j, i in enumerate(group.members):
                gains[i], together[i] = rows[j], combined[j]
        return gains, together, call

    def _held(self, together) -> list:
        """Per run held by a floor, (the factor of the set rolled out together, that of the
        record's set); None per run without a floor."""
        out: list = [None] * len(self.runs)
        for i, r in enumerate(self.runs):
            if self.floors.holds(r):
                out[i] = (self._alone(i, together[i]), self._alone(i, self.batch.combined_gains[i]))
        return out

    def _alone(self, i: int, gains) -> np.ndarray:
        """Run i's floors' factor (K,) of one set (K, C), computed alone, as a set is judged
        wherever it is judged. The swarms' bests and the record change only now and then, so the
        last sets' factors are kept (the factor is a function of the set alone)."""
        gains = np.asarray(gains, float)
        cache = self.alone.setdefault(i, {})
        key = gains.tobytes()
        if key not in cache:
            if len(cache) >= 4:  # the two sets of this iteration and the last
                cache.clear()
            cache[key] = self.floors.factors(self.runs[i], gains[None])[0, 0]
        return cache[key]

    def _update(self, g: int, group: _Group, itae: np.ndarray, rows: int, factors) -> None:
        """Group g's swarms updated from the iteration's ITAE (call rows, width, K) of its runs'
        `rows` rollouts each: each scenario's fitness as the swarms read it, then over the
        scenarios by each run's aggregate."""
        batch, floors = self.batch, self.floors
        fitness = None
        for positions, call_rows in group.parts:
            runs = [group.members[j] for j in positions]
            scores = itae[call_rows][:, :, :rows]  # (R, scenarios, rows, K)
            if floors.floors is not None:
                scores = floors.fitness(scores, np.stack([factors[i] for i in runs]))
            each = np.asarray(group.fitness(jnp.asarray(scores, jnp.float32)))
            reduced = reduce_stacked(each, self.runs[runs[0]])
            if fitness is None:
                fitness = np.empty((len(group.members), *reduced.shape[1:]))
            fitness[positions] = reduced
        state, batch.keys[g] = group.update(
            batch.keys[g], batch.states[g], jnp.asarray(fitness, jnp.float32)
        )
        batch.states[g] = state

    def iterate(self, checkpoints, start, stop_after, progress, origin) -> bool:
        """Iterations `start` .. K - 1; False where `stop_after` ended them first."""
        total = self.runs[0].swarm.iterations
        last = total if stop_after is None else min(total, start + stop_after)
        with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="floors") as worker:
            self._iterations(worker, checkpoints, range(start, last), progress, origin)
        return last == total

    def _iterations(self, worker, checkpoints, iterations: range, progress, origin) -> None:
        batch, runs, floors = self.batch, self.runs, self.floors
        total = runs[0].swarm.iterations
        tick = time.perf_counter()
        self.waited = 0.0
        for k in iterations:
            gains, together, call = self._rows()
            # The floors' factors on the worker while the engine runs (the module's docstring).
            floored = worker.submit(
                lambda gains=gains, together=together: (
                    floors.factors_of_runs(runs, gains),
                    self._held(together),
                )
            )
            # Iteration k reads the loop's noise of its own stream: a resume draws the same.
            itae = self._engine(call, control_loop.tuning_stream(k))
            factors, held = floored.result()
            for g, group in enumerate(self.groups):
                self._update(g, group, itae, len(gains[group.members[0]]), factors)
            now = time.perf_counter()
            seconds, tick = now - tick, now
            host, self.waited = seconds - self.waited, 0.0
            bests = batch.best_fitness()
            coefficients = [_coefficients(config, k) for config, _, _ in batch.groups]
            for i, r in enumerate(runs):
                row = itae[self.run_rows[i], len(gains[i]) - 1]  # the bests rolled out together
                self._record(i, r, together[i], row, bests[i], held[i])
                self._times(i, coefficients[self.group_of[i]], seconds, host, now - origin)
            if checkpoints is not None:
                checkpoints.save(k, batch.snapshot(), batch.histories())
            if progress is not None:
                progress(k + 1, total, seconds, bests)

    def _record(self, i, r: Run, candidate, together, best, held):
        """This iteration's record of run i. `candidate` (K, 3) is the set its swarms' bests made
        before the update, rolled out together with ITAE `together` (scenarios, K); `best` the
        swarms' best fitness after it; `held` (the candidate's factor, the record's) where a
        floor holds the run (`_held`). The record keeps the set of lowest aggregated total, each
        group's aggregated ITAE times its floor's factor where there are floors (over several
        scenarios their worst, or their mean or CVaR: `Run.floor_over`)."""
        batch = self.batch
        total = _total(together, r)
        if held is None:
            better = total < batch.combined_total[i]
        else:
            new_factor, kept_factor = held
            new = r.reduce(together) * new_factor
            record = batch.combined_itae[i] * kept_factor
            better = float(new.sum()) < float(record.sum())
        if better:
            batch.combined_gains[i] = np.asarray(candidate, np.float32)
            batch.combined_itae[i] = r.reduce(together)
            batch.combined_total[i] = total
        history = batch.history[i]
        history["combined"].append(float(batch.combined_total[i]))
        for n, value in zip(batch.names[i], best, strict=True):
            history["best"][n].append(float(value))

    def _times(self, i, coefficients, seconds, host, elapsed):
        """This iteration's coefficients and seconds in run i's history: `host` is the part of
        `seconds` not spent waiting on the engine."""
        history = self.batch.history[i]
        for name, value in zip(("w", "c1", "c2"), coefficients, strict=True):
            history[name].append(value)
        history["iteration_s"].append(seconds)
        history["host_s"].append(host)
        history["elapsed_s"].append(elapsed)

    def finish(self, start: int) -> list[Outcome]:
        """Each run's better (in its total ITAE, weighted by its floors) of the swarms' final
        bests, whose last update no rollout has seen together, and the best set rolled out
        together; both, and Z-N, re-scored in one call on the evaluation stream."""
        batch, runs = self.batch, self.runs
        final: list = [None] * len(runs)
        for g, group in enumerate(self.groups):
            bests = np.asarray(group.rows(batch.states[g])[1], float)
            for j, i in enumerate(group.members):
                final[i] = bests[j]
        candidates = [
            np.stack(
                [
                    final[i],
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


def _coefficients(config: swarm.SwarmConfig, k: int) -> tuple:
    """Iteration k's (w, c1, c2) of a swarm setting, as history.json keeps them; Nones for
    CMA-ES, which has no such coefficients (computed once per group, not per run)."""
    if config.method not in swarm.SWARM_METHODS:
        return (None,) * 3
    return tuple(float(s(k)) for s in swarm.schedules(config))
