"""Tests of exojax.margin_floor: the grid's margins against exojax.margins' refined ones, the
penalty factor, and a tune held to a floor."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from exojax import cli, config
from exojax.body import task
from exojax.control import margin_floor, margins
from exojax.core import gainset
from exojax.core.joints import JOINT_KINDS
from exojax.engines.mujoco import rollout as rollout_mujoco

PERIOD = 2.0  # s, the default gait's cycle
# Z-N's gains on the paper's subject (zn.run_zn with the default settings, rounded): phase
# margins near 19 deg at every joint kind, gain margins 18-39 dB.
ZN = np.array([[110.545, 278.03, 10.988], [83.127, 350.45, 4.9294], [30.18, 285.27, 0.7983]])
# Grid crossings (log |L| and the phase linear between points) against margins' refined ones.
GM_TOLERANCE_DB = 0.05
PM_TOLERANCE_DEG = 0.05


@pytest.fixture(scope="module")
def loops(cycle_task):
    return margin_floor.make_loops(cycle_task, PERIOD)


def _sets():
    """Z-N, a calm set (Kp / 2, Ki / 10) and sets drawn over the swarm's log box, some of them
    unstable."""
    rng = np.random.default_rng(3)
    drawn = ZN[None] * np.exp(rng.uniform(np.log(1 / 30), np.log(30), (4, 3, 3)))
    return np.concatenate([ZN[None], (ZN * [0.5, 0.1, 1.0])[None], drawn])


def _value(margin):
    return math.inf if margin is None else margin


@pytest.fixture(scope="module")
def ros2_task(cycle_task):
    """The cycle task under control_toolbox's law (`[control] law = "ros2"`)."""
    return dataclasses.replace(
        cycle_task, control=dataclasses.replace(cycle_task.control, law="ros2")
    )


@pytest.mark.parametrize("law", ["exojax", "ros2", "ros2_velocity"])
def test_grid_margins_agree_with_the_refined_ones(cycle_task, ros2_task, loops, law):
    """The worst margins of each kind read from the grid equal margins.margins' within the
    stated tolerance, stability included, on stable and unstable sets alike, under each law
    (the ros2 law's raw-difference derivative and late integral in both; its velocity form's
    derivative on the sampled velocity)."""
    if law == "ros2":
        cycle_task, loops = ros2_task, margin_floor.make_loops(ros2_task, PERIOD)
    if law == "ros2_velocity":
        cycle_task = dataclasses.replace(
            ros2_task,
            control=dataclasses.replace(
                ros2_task.control, reference_and_state_interfaces=("position", "velocity")
            ),
        )
        loops = margin_floor.make_loops(cycle_task, PERIOD)
    sets = _sets()
    found = margin_floor.worst(loops, sets)
    stable_seen = unstable_seen = False
    for i, gains in enumerate(sets):
        exact = margins.margins(cycle_task, gains, PERIOD)
        for g, kind in enumerate(gainset.group_names(3)):
            want = exact[kind]
            assert bool(found.stable[i, g]) == want["stable"], (i, kind)
            stable_seen |= want["stable"]
            unstable_seen |= not want["stable"]
            for key, got, tol in (
                ("gain_margin_db", found.gain_margin_db[i, g], GM_TOLERANCE_DB),
                ("phase_margin_deg", found.phase_margin_deg[i, g], PM_TOLERANCE_DEG),
            ):
                expect = _value(want[key])
                if math.isinf(expect):
                    assert math.isinf(got), (i, kind, key)
                else:
                    assert got == pytest.approx(expect, abs=tol), (i, kind, key)
    assert stable_seen and unstable_seen


def test_the_factor_is_one_inside_the_floor_and_above_one_past_it(loops):
    """A calm set keeps 30 deg and 6 dB (factor 1); Z-N's 19 deg falls short of 30 deg at every
    kind, by the relative shortfall times the weight; an unstable loop counts in full."""
    floor = margin_floor.MarginFloor(loops, margin_floor.Floor(6.0, 30.0))
    calm = ZN * [0.5, 0.1, 1.0]
    np.testing.assert_array_equal(floor.factor(calm[None]), np.ones((1, 3)))
    zn_factor = floor.factor(ZN[None])[0]
    pm = floor.worst(ZN[None]).phase_margin_deg[0]
    np.testing.assert_allclose(zn_factor, 1 + margin_floor.WEIGHT * (30 - pm) / 30)
    assert (zn_factor > 1).all()
    unstable = ZN * [30.0, 1.0, 1.0]
    assert not floor.worst(unstable[None]).stable.any()
    np.testing.assert_allclose(floor.factor(unstable[None]), 1 + 2 * margin_floor.WEIGHT)
    # One floor alone: the phase floor off, Z-N's large gain margins meet 6 dB.
    gm_only = margin_floor.MarginFloor(loops, margin_floor.Floor(6.0, 0.0))
    np.testing.assert_array_equal(gm_only.factor(ZN[None]), np.ones((1, 3)))
    # A harder floor ([control] margin_floor_weight): the same shortfall, ten times the weight.
    hard = margin_floor.MarginFloor(loops, margin_floor.Floor(6.0, 30.0, 100.0))
    np.testing.assert_allclose(hard.factor(ZN[None])[0] - 1, 10 * (zn_factor - 1))
    np.testing.assert_array_equal(hard.factor(calm[None]), np.ones((1, 3)))


def test_floors_on_threads_give_each_floors_own_factor(loops):
    """`factors` of several floors (different weights, different sets) equals each floor's
    factor computed alone, to the bit and in the jobs' order, on one thread or four."""
    floors = [
        margin_floor.MarginFloor(loops, margin_floor.Floor(6.0, 30.0, w)) for w in (10.0, 100.0)
    ]
    floors.append(margin_floor.MarginFloor(loops, margin_floor.Floor(6.0)))
    sets = _sets()
    jobs = [(floors[0], sets), (floors[1], sets[:3]), (floors[2], sets), (floors[0], sets[2:])]
    alone = [floor.factor(gains) for floor, gains in jobs]
    assert (alone[0] > 1).any() and (alone[1] != alone[0][:3]).any()
    for threads in (1, 4):
        for got, want in zip(margin_floor.factors(jobs, threads), alone, strict=True):
            np.testing.assert_array_equal(got, want)


def test_the_floors_weight_is_the_configs(tmp_path, capsys):
    """`[control] margin_floor_weight` reaches the floor; not positive: one line, exit 2."""
    control = dataclasses.replace(task.ControlConfig(), margin_floor_weight=50.0)
    assert margin_floor.floor_of(control).weight == 50.0
    assert margin_floor.floor_of(task.ControlConfig()).weight == margin_floor.WEIGHT
    bad = tmp_path / "bad.toml"
    bad.write_text("[control]\nmin_phase_margin_deg = 30.0\nmargin_floor_weight = 0.0\n")
    code = cli.main(["tune", "--config", str(bad), "--out", str(tmp_path / "run")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(": control.margin_floor_weight must be positive"), err


def test_separate_sides_take_each_joints_own_loops(loops):
    """With six sets a joint's factor reads its own loops only, and the shared kind's is the
    worse of its two legs'."""
    six = np.concatenate([ZN, ZN * [0.5, 0.1, 1.0]])  # the left leg at Z-N, the right calm
    floor = margin_floor.MarginFloor(loops, margin_floor.Floor(6.0, 30.0))
    per_joint = floor.factor(six[None])[0]
    assert (per_joint[:3] > 1).all() and (per_joint[3:] == 1).all()
    shared = floor.worst(ZN[None]).phase_margin_deg[0]
    np.testing.assert_allclose(
        shared, np.minimum(*floor.worst(np.stack([six])).phase_margin_deg[0].reshape(2, 3))
    )


def test_a_config_without_a_floor_linearises_nothing(cycle_task):
    assert margin_floor.MarginFloor.of_task(cycle_task, PERIOD) is None


def _config(tmp_path, floor: str = ""):
    path = tmp_path / f"floor_{len(floor)}.toml"
    path.write_text(
        "[run]\nsteps = 200\nbackend = 'mujoco'\n[swarm]\nparticles = 6\niterations = 5\n"
        f"[control]\n{floor}"
    )
    return path


def _tune(path, out):
    assert cli.main(["tune", "--config", str(path), "--out", str(out)]) == 0
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def tunes(tmp_path_factory):
    """The same quick tune without a floor, with floors set to 0, and with 6 dB and 30 deg."""
    tmp = tmp_path_factory.mktemp("floor")
    plain = _tune(_config(tmp), tmp / "plain")
    zero = _tune(_config(tmp, "min_gain_margin_db = 0\nmin_phase_margin_deg = 0.0\n"), tmp / "zero")
    held = _tune(_config(tmp, "min_gain_margin_db = 6\nmin_phase_margin_deg = 30\n"), tmp / "held")
    return plain, zero, held, tmp


def test_a_floor_of_zero_tunes_as_before(tunes):
    """Floors of 0 are off: the same gains, ITAE, margins and history, no margin_floor key."""
    plain, zero, _, tmp = tunes
    for key in ("gains", "itae", "zn_itae", "margins", "final_set"):
        assert zero[key] == plain[key], key
    assert "margin_floor" not in zero
    a, b = (json.loads((tmp / n / "history.json").read_text()) for n in ("plain", "zero"))
    assert a["best"] == b["best"] and a["combined"] == b["combined"]


def test_a_tune_held_to_a_floor_keeps_more_phase_margin(tunes):
    """With 6 dB and 30 deg the chosen set's worst phase margin (refined, margins.of_task) is
    larger than the unheld tune's; result.json records the floor and whether it is met."""
    plain, _, held, tmp = tunes
    run_config = config.load(tmp / "held" / "config.json")
    task = config.build_task(run_config)
    found = margins.of_task(
        task, gainset.from_table(held["gains"]), run_config.gait.period, run_config.zn
    )
    assert held["margins"] == found
    _, pm_held = margins.worst(held["margins"])
    _, pm_plain = margins.worst(plain["margins"])
    assert pm_held > pm_plain
    met = not margins.flags(found, 6.0, 30.0)
    assert held["margin_floor"] == {
        "min_gain_margin_db": 6.0,
        "min_phase_margin_deg": 30.0,
        "met": met,
    }
    # The ITAE reported is the set's own, not the penalised fitness.
    itae = rollout_mujoco.evaluate(task, gainset.from_table(held["gains"]).values[None])[0]
    np.testing.assert_allclose([held["itae"][k] for k in JOINT_KINDS], itae, rtol=1e-12)


@pytest.mark.parametrize("backend, size", [("mujoco", (200, 6, 4)), ("mjx", (20, 3, 4))])
def test_a_run_held_to_a_floor_resumes_to_the_same_gains(tmp_path, backend, size, stop_and_resume):
    """The factor depends on the gains alone, so a stopped and resumed run with a floor ends
    where an uninterrupted one does, on the C engine and on MJX (the factor passed to its
    fused iteration)."""

    steps, particles, iterations = size
    path = tmp_path / "c.toml"
    path.write_text(
        f"[run]\nsteps = {steps}\nbackend = '{backend}'\n"
        f"[swarm]\nparticles = {particles}\niterations = {iterations}\n"
        "[control]\nmin_gain_margin_db = 6\nmin_phase_margin_deg = 30\n"
    )
    whole, resumed, h1, h2 = stop_and_resume(config.load(path), tmp_path)
    assert resumed["gains"] == whole["gains"] and resumed["itae"] == whole["itae"]
    assert resumed["margin_floor"] == whole["margin_floor"]
    assert h1["best"] == h2["best"] and h1["combined"] == h2["combined"]


def test_batched_runs_hold_a_run_to_its_floor_as_the_tuner_does(tunes):
    """The quick tune through exojax.tuning.loop (as compare and the methods study run it):
    with the scenario's floor it ends with the held tune's gains, without it with the plain
    tune's, and the two differ (the floor changed the outcome)."""
    from exojax import zn  # noqa: PLC0415
    from exojax.tuning import loop as tuning_loop  # noqa: PLC0415

    plain, _, held, tmp = tunes
    assert plain["gains"] != held["gains"]
    run_config = config.load(tmp / "held" / "config.json")
    task = config.build_task(run_config)
    centre = zn.zn_array(json.loads((tmp / "held" / "zn.json").read_text()))
    run = tuning_loop.Run((0,), run_config.swarm, run_config.run.seed, centre, run_config.run.mode)
    floor = margin_floor.MarginFloor.of_task(task, run_config.gait.period, run_config.zn)
    for floors, expect in (([floor], held), (None, plain)):
        (outcome,) = tuning_loop.run([task], [run], floors=floors)
        np.testing.assert_array_equal(outcome.gains, gainset.from_table(expect["gains"]).values)
        np.testing.assert_array_equal(outcome.itae, [expect["itae"][k] for k in JOINT_KINDS])
        assert outcome.final_set == expect["final_set"]


def test_the_mjx_iteration_hands_its_swarms_the_weighted_fitness(tmp_path):
    """On MJX the factor reaches the update: after the first iteration every particle's best
    fitness is its rollout's ITAE times its gains' factor, weighed in float32 (Z-N-seeded swarms
    start below a 30 deg floor, so the factor is above 1 somewhere and the test can tell the two
    apart)."""
    import jax.numpy as jnp  # noqa: PLC0415

    from exojax.core import loop as control_loop  # noqa: PLC0415
    from exojax.engines import scenarios  # noqa: PLC0415
    from exojax.optim import swarm  # noqa: PLC0415
    from exojax.tuning import floors as tuning_floors  # noqa: PLC0415
    from exojax.tuning import loop as tuning_loop  # noqa: PLC0415

    path = tmp_path / "c.toml"
    path.write_text(
        "[run]\nsteps = 20\nbackend = 'mjx'\n[swarm]\nparticles = 3\niterations = 2\n"
        "[control]\nmin_gain_margin_db = 6\nmin_phase_margin_deg = 30\n"
    )
    run_config = config.load(path)
    task = config.build_task(run_config)
    floor = margin_floor.MarginFloor.of_task(task, PERIOD, run_config.zn)
    mode = run_config.run.mode
    run = tuning_loop.Run((0,), run_config.swarm, run_config.run.seed, ZN, mode)
    batch, first = tuning_loop.Batch([run]), tuning_loop.Batch([run]).state_of(0)
    width = max(run.rollouts, tuning_loop.CANDIDATES)
    score = scenarios.make_evaluator(scenarios.stack([task]), "mjx", "jax", width, one_call=False)
    floors = tuning_floors.Floors([floor], "mjx")
    iterations = tuning_loop._Iterations(batch, [run], [(0, 0)], score, width, floors)
    assert not iterations.iterate(None, 0, 1, None, 0.0)  # one of two iterations
    rolled = np.asarray(swarm.to_gains(first.position, mode, first.global_position), float)
    factor = floor.factor(rolled)
    assert factor.max() > 1.5
    rows = np.concatenate([rolled, rolled[-1:]])[None]
    itae = score(
        np.concatenate([rows, np.repeat(rows[:, -1:], width - rows.shape[1], 1)], 1),
        control_loop.tuning_stream(0),
    )[0, : len(rolled)]
    weighted = jnp.asarray(itae, jnp.float32) * jnp.asarray(factor, jnp.float32)
    state = batch.state_of(0)
    np.testing.assert_allclose(state.best_fitness, swarm.to_fitness(weighted, mode), rtol=1e-6)
    assert not np.allclose(state.best_fitness, swarm.to_fitness(jnp.asarray(itae), mode))
