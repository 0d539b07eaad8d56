"""The tuning loop's per-group programs and stacked reductions equal the per-run forms they
replace, to the bit, on random inputs; the checkpoint's history copy; the warp buffers' check."""

import copy
import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from exojax import config as cfg
from exojax.engines import scenarios
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mjx import scenarios as scenarios_mjx
from exojax.engines.mjx import sharding
from exojax.optim import swarm
from exojax.runs import checkpoint
from exojax.tuning import floors as tuning_floors
from exojax.tuning import loop as tuning_loop
from exojax.tuning import programs, state

ZN = np.array([[110.5, 278.0, 11.0], [83.1, 350.5, 4.93], [30.2, 285.3, 0.80]])
RUNS, PARTICLES = 3, 4
# (mode, restarts): each layout of `swarm.to_gains` and `swarm.to_fitness`.
LAYOUTS = [("per_joint", 1), ("joint", 1), ("cooperative", 1), ("per_joint", 2), ("joint", 2)]


def _swarm_config(restarts: int, method: str = "apso"):
    config = cfg.override(
        cfg.default_config(), particles=PARTICLES, iterations=3, method=method, restarts=restarts
    )
    return config.swarm


def _moved_batch(mode: str, restarts: int) -> state.Batch:
    """A batch of RUNS runs of one group, each updated once on random fitness (so that its
    global bests differ between starts and from the centre)."""
    config = _swarm_config(restarts)
    runs = [tuning_loop.Run((0,), config, seed, ZN, mode) for seed in range(RUNS)]
    batch = state.Batch(runs)
    fitness_shape = batch.states[0].best_fitness.shape  # (RUNS, swarms, particles)
    fitness = np.random.default_rng(1).uniform(0.1, 1.0, fitness_shape).astype(np.float32)
    update = programs.make_update(config, None)
    batch.states[0], batch.keys[0] = update(batch.keys[0], batch.states[0], jnp.asarray(fitness))
    return batch


@pytest.mark.parametrize(("mode", "restarts"), LAYOUTS)
def test_rows_program_equals_each_runs_own(mode, restarts):
    """The group's rows program gives every run the rows and best set that `swarm.to_gains` and
    `swarm.best_set` give it alone, bit for bit."""
    batch = _moved_batch(mode, restarts)
    rows, together = programs.make_rows(batch.groups[0][0], mode, 3)(batch.states[0])
    for j in range(RUNS):
        alone = jax.tree.map(lambda x, j=j: x[j], batch.states[0])
        particles = swarm.to_gains(alone.position, mode, alone.global_position, restarts)
        best = swarm.best_set(alone.global_position, mode, alone.global_fitness, restarts)
        np.testing.assert_array_equal(rows[j], np.concatenate([particles, best[None]]))
        np.testing.assert_array_equal(together[j], best)
    assert not np.array_equal(together[0], together[1])  # the runs differ: a real comparison


@pytest.mark.parametrize(("mode", "restarts"), LAYOUTS)
def test_best_fitness_equals_each_runs_own(mode, restarts):
    """`Batch.best_fitness`, read once per group, is each run's `swarm.best_fitness_per_group`."""
    batch = _moved_batch(mode, restarts)
    values = batch.states[0].global_fitness
    for j, got in enumerate(batch.best_fitness()):
        np.testing.assert_array_equal(got, swarm.best_fitness_per_group(values[j], restarts))
    assert len(set(np.concatenate(batch.best_fitness()).tolist())) > 1


@pytest.mark.parametrize(("mode", "restarts"), LAYOUTS)
def test_fitness_program_equals_each_runs_own(mode, restarts):
    """Over runs x scenarios of random float32 ITAE (some diverged), the fitness program is
    `swarm.to_fitness` of each run's each scenario, the last row dropped, bit for bit."""
    groups = 6 if mode == "per_joint" else 3
    rows = (groups * PARTICLES if mode == "cooperative" else PARTICLES) * restarts + 1
    rng = np.random.default_rng(2)
    itae = rng.lognormal(-1.0, 1.5, (RUNS, 5, rows, groups)).astype(np.float32)
    itae[rng.random(itae.shape) < 0.05] = np.inf
    got = np.asarray(programs.make_fitness(mode, restarts)(jnp.asarray(itae)))
    for j in range(RUNS):
        for s in range(5):
            want = swarm.to_fitness(jnp.asarray(itae[j, s, :-1]), mode, restarts)
            np.testing.assert_array_equal(got[j, s], want)


@pytest.mark.parametrize("aggregate", ["mean", "max", "cvar"])
@pytest.mark.parametrize("shape", [(1, 256, 3, 30), (4, 1, 3, 30), (3, 9, 3, 30), (5, 2, 1, 30)])
def test_stacked_reduction_equals_each_runs_own(aggregate, shape):
    """The aggregate over the scenarios of a stack of runs is each run's `Run.reduce` alone, to
    the bit, for every aggregate, over one scenario, one run and several of both."""
    rng = np.random.default_rng(3)
    values = rng.lognormal(-1.0, 1.5, shape).astype(np.float32)
    values[rng.random(shape) < 0.02] = np.inf
    run = tuning_loop.Run((0,), _swarm_config(1), 0, ZN, aggregate=aggregate, alpha=0.3)
    got = tuning_loop.reduce_stacked(values, run)
    want = np.stack([run.reduce(v) for v in values])
    np.testing.assert_array_equal(got, want)
    assert got.dtype == want.dtype == np.float64


def test_stacked_reduction_of_one_value_a_scenario():
    """Runs whose fitness is one number a scenario (NumPy sums a lone column pairwise) reduce as
    they do alone, over more scenarios than pairwise summation's block."""
    values = np.random.default_rng(4).lognormal(0, 2, (3, 300, 1, 1)).astype(np.float32)
    run = tuning_loop.Run((0,), _swarm_config(1), 0, ZN)
    np.testing.assert_array_equal(
        tuning_loop.reduce_stacked(values, run), np.stack([run.reduce(v) for v in values])
    )


def test_frozen_history_is_a_copy_later_appends_leave_alone():
    """`checkpoint.frozen` equals a deep copy, and appends to the live history (at any depth)
    do not reach it."""
    history = {"runs": [state.empty_history(("hip", "knee", "ankle")) for _ in range(2)]}
    for h in history["runs"]:
        h["combined"] += [1.5, 0.25]
        h["w"] += [None, 0.4]
        h["best"]["hip"] += [2.0, 1.0]
    frozen = checkpoint.frozen(history)
    assert frozen == copy.deepcopy(history)
    before = json.dumps(frozen)
    history["runs"][0]["combined"].append(0.1)
    history["runs"][1]["best"]["hip"].append(0.5)
    history["runs"].append({})
    assert json.dumps(frozen) == before


def _stub_evaluator(make):
    """A `scenarios.make_evaluator` whose ITAE is a smooth function of the gains: a resume test
    without an engine."""

    def made(call, backend, impl="jax", batch=None, one_call=True, devices=None):
        shift = 1.0 + 0.1 * np.arange(len(call))[:, None, None]

        def score(gains, stream=None):
            log = np.log(np.abs(np.asarray(gains, float)) + 1e-9) - np.log(ZN)
            return shift * (0.1 + (log**2).sum(axis=-1))

        return score

    return made


def test_resume_from_a_checkpoint_without_host_s(tmp_path, monkeypatch):
    """A batch checkpointed by a loop that kept no host_s resumes to the uninterrupted run's end
    (every recorded list equal), its earlier iterations' host_s None."""
    monkeypatch.setattr(scenarios, "make_evaluator", _stub_evaluator(scenarios.make_evaluator))
    task = cfg.build_task(cfg.override(cfg.default_config(), steps=20))
    config = dataclasses.replace(_swarm_config(1), iterations=4)
    runs = [
        tuning_loop.Run((0,), config, 3, ZN),
        tuning_loop.Run((0, 1), config, 5, ZN, aggregate="cvar", alpha=0.5),
    ]
    (whole, robust) = tuning_loop.run([task, task], runs)
    saved = checkpoint.Checkpoints(tmp_path / "checkpoints")
    try:
        assert tuning_loop.run([task, task], runs, saved, stop_after=2) is None
    finally:
        saved.close()
    # The last checkpoint's history as an earlier loop wrote it: no host_s.
    path = tmp_path / "checkpoints" / "1" / "history" / "metadata"
    written = json.loads(path.read_text())
    for h in written["runs"]:
        del h["host_s"]
    path.write_text(json.dumps(written))
    saved = checkpoint.Checkpoints(tmp_path / "checkpoints")
    try:
        resumed = tuning_loop.run([task, task], runs, saved)
    finally:
        saved.close()
    for a, b in zip(resumed, (whole, robust), strict=True):
        np.testing.assert_array_equal(a.gains, b.gains)
        np.testing.assert_array_equal(a.itae, b.itae)
        for key in ("combined", "best", "w", "c1", "c2"):
            assert a.history[key] == b.history[key], key
        assert a.history["host_s"][:2] == [None, None]
        assert all(s >= 0 for s in a.history["host_s"][2:])
        assert len(a.history["host_s"]) == len(a.history["iteration_s"]) == 4


def test_the_floors_run_beside_an_engine_call(monkeypatch):
    """An engine call returns only when its rollouts are done (the C engine, MJX on Warp's
    kernels): the floors' factors are computed meanwhile, not after it (the stub engine waits
    for them inside its call, which would never end were they computed after it), the call's
    time is the engine's and not host_s, and the results are those of an engine that does not
    wait."""
    import threading  # noqa: PLC0415
    import time  # noqa: PLC0415

    task = cfg.build_task(cfg.override(cfg.default_config(), steps=20))
    config = dataclasses.replace(_swarm_config(1), iterations=3)
    runs = [tuning_loop.Run((0,), config, 3, ZN), tuning_loop.Run((0,), config, 4, ZN)]
    monkeypatch.setattr(scenarios, "make_evaluator", _stub_evaluator(scenarios.make_evaluator))
    at_once = tuning_loop.run([task], runs)
    factored, in_call = threading.Event(), []
    original = tuning_floors.Floors.factors_of_runs

    def factors_of_runs(self, runs, gains):
        out = original(self, runs, gains)
        factored.set()
        return out

    def waiting(make):
        def made(*args, **kwargs):
            score = make(*args, **kwargs)

            def waits(gains, stream=None):
                start = time.perf_counter()
                if len(in_call) < config.iterations:  # the final candidates' calls have none
                    assert factored.wait(30), "the floors waited for the engine"
                    factored.clear()
                itae = score(gains, stream)
                in_call.append(time.perf_counter() - start)
                return itae

            return waits

        return made

    monkeypatch.setattr(tuning_floors.Floors, "factors_of_runs", factors_of_runs)
    monkeypatch.setattr(
        scenarios, "make_evaluator", waiting(_stub_evaluator(scenarios.make_evaluator))
    )
    waited = tuning_loop.run([task], runs)
    assert len(in_call) >= 3  # the iterations' calls, then the final candidates'
    for a, b in zip(waited, at_once, strict=True):
        np.testing.assert_array_equal(a.gains, b.gains)
        assert a.history["combined"] == b.history["combined"]
        for k, (total, host) in enumerate(
            zip(a.history["iteration_s"], a.history["host_s"], strict=True)
        ):
            assert 0 <= host <= total - in_call[k] + 1e-6


def test_warp_refuses_a_call_beyond_its_buffers():
    """A warp call of more simulations than its contact buffer was sized for is refused; one of
    at most as many runs."""
    rollout_mjx.check_warp_worlds(120, 120)
    with pytest.raises(ValueError, match="121 simulations exceeds the 120"):
        rollout_mjx.check_warp_worlds(120, 121)


@pytest.mark.parametrize("devices", [1, 2, 3, 8])
def test_warp_buffers_hold_every_split_of_the_batch(devices):
    """Whichever axis `sharding.plan` pads, a call of S scenarios x up to `batch` particles fits
    the worlds `buffer_worlds` sizes warp's buffers for; one more particle can exceed them."""
    for scenarios_count in (1, 3, 7, 64):
        for batch in (1, 5, 31):
            sized = scenarios_mjx.buffer_worlds(scenarios_count, batch, devices)
            for particles in range(1, batch + 1):
                for shape in ((scenarios_count, particles), (particles, scenarios_count)):
                    axis, length = sharding.plan(shape, devices)
                    padded = list(shape)
                    padded[axis] = length
                    assert padded[0] * padded[1] <= sized
    assert scenarios_count * (batch + 1) > scenarios_mjx.buffer_worlds(scenarios_count, batch, 1)


class _Floor:
    """A margin floor's stand-in: a factor that is a function of each set alone."""

    def __init__(self, scale: float):
        self.scale = scale

    def factor(self, gains):
        gains = np.asarray(gains, float)
        return 1.0 + np.mod(self.scale * gains.sum(axis=-1), 1.0)  # (n, K)


def test_floors_of_many_runs_at_once_equal_each_runs_own():
    """`Floors.factors_of_runs` (every floor's call a task of a pool) gives each run what
    `Floors.factors` gives it alone: one scenario, several with their worst, a scenario twice,
    one with no floor."""
    floors = tuning_floors.Floors([_Floor(0.3), _Floor(0.7), None, _Floor(1.1)], "mjx")
    config = _swarm_config(1)
    runs = [
        tuning_loop.Run((0,), config, 0, ZN),
        tuning_loop.Run((1, 3, 1), config, 1, ZN, aggregate="max"),
        tuning_loop.Run((2,), config, 2, ZN),
        tuning_loop.Run((3,), config, 3, ZN),
    ]
    gains = [np.random.default_rng(i).uniform(0, 50, (5, 3, 3)) for i in range(len(runs))]
    got = floors.factors_of_runs(runs, gains)
    for r, g, factors in zip(runs, gains, got, strict=True):
        np.testing.assert_array_equal(factors, floors.factors(r, g))
    np.testing.assert_array_equal(got[2], np.ones((1, 5, 3)))
    assert np.all(got[1] == np.maximum(_Floor(0.7).factor(gains[1]), _Floor(1.1).factor(gains[1])))
