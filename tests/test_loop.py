"""The tuning loop: runs iterated together equal the same runs tuned one by one (each a loop of
one run), and resume where they stopped."""

import dataclasses
import json

import numpy as np
import pytest

from exojax import config as cfg
from exojax import tuning, zn
from exojax.runs import checkpoint
from exojax.tuning import loop as tuning_loop

STEPS, PARTICLES, ITERATIONS = 200, 4, 3


def _config(seed, method, height=None, mass=None):
    config = cfg.override(
        cfg.default_config(),
        steps=STEPS,
        particles=PARTICLES,
        iterations=ITERATIONS,
        backend="mujoco",
        seed=seed,
        method=method,
        height=height,
        mass=mass,
    )
    return config


# Two runs on two subjects with different seeds and methods (so two jitted update groups).
CONFIGS = (_config(3, "apso"), _config(7, "pso", height=1.6, mass=55.0))


@pytest.fixture(scope="module")
def zn_result():
    return zn.run_zn(cfg.build_task(CONFIGS[0]).mj_model, CONFIGS[0].zn)


@pytest.fixture(scope="module")
def alone(tmp_path_factory, zn_result):
    """Each run tuned by itself through tuning.run: result.json and history.json."""
    return _tuned_alone(CONFIGS, tmp_path_factory, zn_result, "alone")


def _tuned_alone(configs, tmp_path_factory, zn_result, prefix: str) -> list[tuple[dict, dict]]:
    """(result.json, history.json) of each config tuned by itself through tuning.run."""
    out = []
    for i, config in enumerate(configs):
        path = tmp_path_factory.mktemp(f"{prefix}{i}")
        tuning.run(config, path, zn_result=zn_result)
        out.append(
            (
                json.loads((path / "result.json").read_text()),
                json.loads((path / "history.json").read_text()),
            )
        )
    return out


def _runs(zn_result):
    centre = zn.zn_array(zn_result)
    return [
        tuning_loop.Run((i,), c.swarm, c.run.seed, centre, c.run.mode)
        for i, c in enumerate(CONFIGS)
    ]


def _assert_equal(outcomes, alone):
    for outcome, (result, history) in zip(outcomes, alone, strict=True):
        gains = np.array(
            [[result["gains"][k][g] for g in ("kp", "ki", "kd")] for k in result["gains"]]
        )
        np.testing.assert_array_equal(outcome.gains, gains)
        np.testing.assert_array_equal(
            outcome.itae, [result["itae"][k] for k in ("hip", "knee", "ankle")]
        )
        np.testing.assert_array_equal(
            outcome.zn_itae, [result["zn_itae"][k] for k in ("hip", "knee", "ankle")]
        )
        assert outcome.final_set == result["final_set"]
        for key in ("combined", "w", "c1", "c2"):
            assert outcome.history[key] == history[key], key
        assert outcome.history["best"] == history["best"]


def test_batched_runs_equal_runs_alone(alone, zn_result):
    """On the C engine each run of a batch ends exactly where tuning.run ends it alone."""
    tasks = [cfg.build_task(c) for c in CONFIGS]
    _assert_equal(tuning_loop.run(tasks, _runs(zn_result)), alone)


def test_a_run_does_not_depend_on_its_batch(alone, zn_result):
    """A run alone in a batch ends where it ends beside another run."""
    tasks = [cfg.build_task(c) for c in CONFIGS]
    (outcome,) = tuning_loop.run(tasks, _runs(zn_result)[1:])
    _assert_equal([outcome], alone[1:])


def test_resumed_batch_equals_uninterrupted(tmp_path, alone, zn_result):
    """A batch stopped after one iteration and resumed from its checkpoint ends as one that ran
    straight through."""
    tasks = [cfg.build_task(c) for c in CONFIGS]
    runs = _runs(zn_result)
    saved = checkpoint.Checkpoints(tmp_path / "checkpoints")
    try:
        assert tuning_loop.run(tasks, runs, saved, stop_after=1) is None
    finally:
        saved.close()
    saved = checkpoint.Checkpoints(tmp_path / "checkpoints")
    try:
        outcomes = tuning_loop.run(tasks, runs, saved)
    finally:
        saved.close()
    _assert_equal(outcomes, alone)


def test_runs_of_different_lengths_are_refused(zn_result):
    """A batch shares one iteration count: a run of another length is a ValueError."""
    runs = _runs(zn_result)
    runs[1] = dataclasses.replace(runs[1], swarm=dataclasses.replace(runs[1].swarm, iterations=9))
    with pytest.raises(ValueError, match="iterations"):
        tuning_loop.check(runs, 2)


@pytest.mark.parametrize("aggregate", ["mean", "max", "cvar"])
def test_a_run_over_copies_of_one_scenario_is_that_scenarios_run(alone, zn_result, aggregate):
    """Scored over two copies of one scenario, a run's mean, max or CVaR is each copy's score
    exactly, so it ends where the run on that scenario alone ends: the several-scenario path
    (the robust set's) aggregates what the one-scenario path scores."""
    tasks = [cfg.build_task(c) for c in CONFIGS]
    run = dataclasses.replace(_runs(zn_result)[0], scenarios=(0, 0), aggregate=aggregate)
    (outcome,) = tuning_loop.run(tasks, [run])
    _assert_equal([outcome], alone[:1])
    assert outcome.per_scenario_itae.shape == (2, 3)


# A loop like the robot's (experiments/hardware.toml: 1 kHz, delay, encoder, seeded noise,
# torque-rate limit), tiny; one pair of swarms and one pair of SPSO and CMA-ES (whose state is
# another pytree), each pair two update groups of one batch.
NOISY_ITERATIONS = 2
NOISY_PAIRS = {"swarms": ("apso", "pso"), "spso_cmaes": ("spso", "cmaes")}


def _noisy_config(seed, method):
    return cfg.override(
        cfg.load("experiments/hardware.toml"),
        steps=STEPS,
        particles=PARTICLES,
        iterations=NOISY_ITERATIONS,
        backend="mujoco",
        seed=seed,
        method=method,
    )


@pytest.fixture(scope="module")
def noisy_zn_result():
    config = _noisy_config(0, "apso")
    assert config.loop.noise_std > 0 and config.loop.delay_periods > 0
    return zn.run_zn(cfg.build_task(config).mj_model, config.zn)


@pytest.fixture(scope="module", params=sorted(NOISY_PAIRS))
def noisy(request, tmp_path_factory, noisy_zn_result):
    """(configs, their runs alone through tuning.run) for one pair of methods."""
    if "cmaes" in NOISY_PAIRS[request.param]:
        pytest.importorskip("evosax")
    configs = [_noisy_config(s, m) for s, m in zip((3, 7), NOISY_PAIRS[request.param], strict=True)]
    return configs, _tuned_alone(
        configs, tmp_path_factory, noisy_zn_result, f"noisy{request.param}"
    )


def _noisy_runs(configs, zn_result):
    centre = zn.zn_array(zn_result)
    return [
        tuning_loop.Run((i,), c.swarm, c.run.seed, centre, c.run.mode)
        for i, c in enumerate(configs)
    ]


def _noisy_floors(configs, tasks):
    """Each scenario's margin floor: experiments/hardware.toml holds its tunes to 6 dB, 30 deg."""
    from exojax.control import margin_floor  # noqa: PLC0415

    floors = [
        margin_floor.MarginFloor.of_task(t, c.gait.period, c.zn)
        for c, t in zip(configs, tasks, strict=True)
    ]
    assert all(f is not None for f in floors)
    return floors


def test_noisy_batch_equals_runs_alone(noisy, noisy_zn_result):
    """With seeded measurement noise on, iteration k of a batch reads tuning_stream(k)'s noise
    and the final re-scoring the evaluation stream's, as tuning.run does: each run ends exactly
    where it ends alone, for the swarms, SPSO and CMA-ES."""
    configs, alone = noisy
    tasks = [cfg.build_task(c) for c in configs]
    floors = _noisy_floors(configs, tasks)
    _assert_equal(
        tuning_loop.run(tasks, _noisy_runs(configs, noisy_zn_result), floors=floors), alone
    )


def test_noisy_batch_resumed_equals_runs_alone(tmp_path, noisy, noisy_zn_result):
    """Stopped after one iteration and resumed, a noisy batch (CMA-ES's state included) ends
    where the runs end alone: the noise is drawn per iteration, not from a global state."""
    configs, alone = noisy
    tasks = [cfg.build_task(c) for c in configs]
    runs = _noisy_runs(configs, noisy_zn_result)
    for stop_after in (1, None):
        saved = checkpoint.Checkpoints(tmp_path / "checkpoints")
        try:
            outcomes = tuning_loop.run(
                tasks, runs, saved, stop_after=stop_after, floors=_noisy_floors(configs, tasks)
            )
        finally:
            saved.close()
        assert (outcomes is None) == (stop_after is not None)
    _assert_equal(outcomes, alone)


def test_scenarios_stream_reads_that_streams_noise(noisy_zn_result):
    """scenarios.evaluate with a stream equals rollout_mujoco.evaluate on that stream's table,
    and another stream scores other numbers (the noise is on)."""
    from exojax.core import loop as control_loop  # noqa: PLC0415
    from exojax.engines import scenarios  # noqa: PLC0415
    from exojax.engines.mujoco import rollout as rollout_mujoco  # noqa: PLC0415

    task = cfg.build_task(_noisy_config(0, "apso"))
    gains = np.repeat(zn.zn_array(noisy_zn_result)[None], 2, axis=0)
    batch = scenarios.stack([task, task])
    stream = control_loop.tuning_stream(1)
    got = scenarios.evaluate(batch, np.stack([gains, gains]), stream=stream)
    want = rollout_mujoco.evaluate(task, gains, noise=task.noise(stream))
    np.testing.assert_array_equal(got, np.stack([want, want]))
    assert not np.array_equal(got, scenarios.evaluate(batch, np.stack([gains, gains])))
