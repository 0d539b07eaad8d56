"""Tests of the derivative filter's time constant tuned with the gains (`[control]
tune_derivative_tau`): the law reads each actuator's Tf from a fourth gain column on every loop
(NumPy, native, MJX), a Tf column equal to derivative_tau everywhere is the three-column law to
the bit, and the search's box, result and exports carry it."""

import dataclasses

import numpy as np
import pytest

from exojax.core import pid
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
TAUS = np.array([0.001, 0.004, 0.015])  # distinct per group: hip, knee, ankle


def _with_tau(gains, taus):
    """(..., K, 3) gains with the Tf column (K,) appended."""
    gains = np.asarray(gains, float)
    column = np.broadcast_to(np.asarray(taus, float)[:, None], (*gains.shape[:-1], 1))
    return np.concatenate([gains, column], axis=-1)


def test_step_alpha_is_each_actuators_own():
    """pid.step with a Tf column filters each actuator with alpha = dt / (Tf + dt): one step from
    rest gives derivative = alpha * de / dt per actuator."""
    dt, limit = 0.002, np.full(3, 1e9)
    state = pid.init(np.zeros(3))
    error = np.array([0.1, 0.1, 0.1])
    gains = _with_tau(np.tile([0.0, 0.0, 1.0], (3, 1)), TAUS)
    u, new = pid.step(state, error, gains, limit, dt, derivative_tau=0.005)
    np.testing.assert_allclose(new.derivative, dt / (TAUS + dt) * 0.1 / dt, rtol=1e-15)
    np.testing.assert_array_equal(u, new.derivative)


def test_a_tau_column_of_derivative_tau_is_the_three_column_law_to_the_bit(cycle_task):
    """Gains (P, K, 4) whose Tf is derivative_tau everywhere score exactly as (P, K, 3), on the
    NumPy loop and the native loop."""
    tau = cycle_task.control.derivative_tau
    gains = np.stack([BASE, 2.0 * BASE])
    four = _with_tau(gains, np.full(3, tau))
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:200])
    loops = [False, True] if native.available() else [False]
    for native_loop in loops:
        three_itae = rollout_mujoco.evaluate(short, gains, native_loop=native_loop)
        four_itae = rollout_mujoco.evaluate(short, four, native_loop=native_loop)
        np.testing.assert_array_equal(four_itae, three_itae)


@pytest.mark.skipif(not native.available(), reason="the native loop does not load")
def test_native_equals_numpy_with_distinct_per_joint_tau(cycle_task):
    """With a distinct Tf per joint (K = 6) the native loop scores as the NumPy loop to 1e-9,
    and differently from the shared derivative_tau (the column is read)."""
    gains = np.concatenate([BASE, 1.5 * BASE])
    taus6 = np.array([0.001, 0.004, 0.015, 0.002, 0.008, 0.0005])
    four = _with_tau(gains[None], taus6)
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:300])
    numpy_itae = rollout_mujoco.evaluate(short, four, native_loop=False)
    native_itae = rollout_mujoco.evaluate(short, four, native_loop=True)
    np.testing.assert_allclose(native_itae, numpy_itae, rtol=1e-9, atol=0)
    plain = rollout_mujoco.evaluate(short, gains[None], native_loop=True)
    assert not np.allclose(plain, native_itae, rtol=1e-6)


def test_mjx_equals_the_c_engine_with_distinct_per_joint_tau(cycle_task):
    """MJX reads the Tf column as the C engine does: ITAE to 1e-3 relative over 150 steps with
    a distinct Tf per group (two sets, one compile)."""
    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:150])
    four = np.stack([_with_tau(BASE, TAUS), _with_tau(2.0 * BASE, TAUS[::-1])])
    c_itae = rollout_mujoco.evaluate(short, four)
    mjx_itae = rollout_mjx.evaluate(short, four)
    np.testing.assert_allclose(mjx_itae, c_itae, rtol=1e-3)
    assert not np.allclose(c_itae[0], rollout_mujoco.evaluate(short, BASE[None])[0], rtol=1e-4)


def _tau_config(mode="per_joint", method="apso", restarts=1, steps=100, **control):
    """A tiny tune with the filter's Tf tuned: the C engine, 4 particles, 3 iterations."""
    from exojax import config  # noqa: PLC0415

    base = config.override(
        config.default_config(),
        steps=steps,
        backend="mujoco",
        mode=mode,
        particles=4,
        iterations=3,
        method=method,
        restarts=restarts,
    )
    return dataclasses.replace(
        base, control=dataclasses.replace(base.control, tune_derivative_tau=True, **control)
    )


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(law="ros2"), 'needs control.law = "exojax"'),
        (dict(derivative_tau_bounds=(0.01, 0.001)), "0 < lo < hi"),
        (dict(derivative_tau_bounds=(0.0, 0.01)), "0 < lo < hi"),
        (dict(derivative_tau=0.05), "within control.derivative_tau_bounds"),
    ],
)
def test_the_configs_refusals_are_one_line(change, message):
    """A Tf box that is not 0 < lo < hi about derivative_tau and the ros2 law (no filter) are
    refused in one line."""
    from exojax import config  # noqa: PLC0415

    with pytest.raises(config.ConfigError, match=message.replace("(", r"\(")) as err:
        config.validate(_tau_config(**change))
    assert "\n" not in str(err.value)


def test_the_cohort_and_the_methods_study_refuse_a_tuned_tau(tmp_path):
    """What tunes the gains alone says so in one line rather than ignore the key: the cohort
    before it writes anything."""
    from exojax import config  # noqa: PLC0415
    from exojax.cohort import pipeline  # noqa: PLC0415

    with pytest.raises(config.ConfigError, match="the cohort tunes the gains alone"):
        pipeline.run(_tau_config(), tmp_path / "cohort")
    assert not (tmp_path / "cohort").exists()
    with pytest.raises(config.ConfigError, match=r"the methods study \(x\) tunes the gains"):
        config.require_gains_alone(_tau_config(), "the methods study (x)")
    config.require_gains_alone(config.default_config(), "the cohort")  # off: nothing said


@pytest.mark.parametrize("mode", ["per_joint", "joint"])
def test_the_tau_coordinates_box_is_derivative_tau_bounds(mode):
    """The swarm's box has [lo, hi] s on every Tf coordinate (every fourth, in either layout)
    and Z-N x [bound_low, bound_high] on the gains; the first particle sits at the centre."""
    import jax  # noqa: PLC0415

    from exojax.optim import swarm  # noqa: PLC0415

    config = swarm.SwarmConfig(particles=5, iterations=2)
    centre = swarm.swarm_center(_with_tau(BASE, np.full(3, 0.005)), mode)
    state = swarm.init(jax.random.key(0), centre, config, (0.0005, 0.02))
    lower, upper = np.asarray(state.lower), np.asarray(state.upper)
    tau = np.arange(lower.shape[-1]) % 4 == 3
    np.testing.assert_allclose(lower[:, tau], 0.0005, rtol=1e-6)
    np.testing.assert_allclose(upper[:, tau], 0.02, rtol=1e-6)
    np.testing.assert_allclose(lower[:, ~tau], np.asarray(centre)[:, ~tau] / 30, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(state.position)[:, 0], centre, rtol=1e-6)
    gains = swarm.to_gains(state.position, mode, state.global_position, columns=4)
    assert gains.shape == (5, 3, 4)


@pytest.mark.parametrize(
    "mode, method, restarts, floor",
    [
        ("per_joint", "apso", 1, {}),
        ("joint", "pso", 2, {}),
        ("cooperative", "spso", 1, {}),
        ("per_joint", "cmaes", 1, {}),
        ("per_joint", "apso", 1, dict(min_gain_margin_db=6.0, min_phase_margin_deg=30.0)),
    ],
)
def test_a_tuned_tau_resumes_to_the_uninterrupted_run_and_stays_in_its_box(
    tmp_path, stop_and_resume, mode, method, restarts, floor
):
    """Every mode and method (and a run held to a margin floor, each loop by its own Tf) tunes
    each group's Tf within derivative_tau_bounds; result.json
    keeps its gains' kp, ki, kd and records the Tf beside them; a run stopped after one iteration
    resumes to the uninterrupted run's gains and Tf."""
    if method == "cmaes":
        pytest.importorskip("evosax")
    config = _tau_config(mode=mode, method=method, restarts=restarts, steps=60, **floor)
    whole, resumed, *_ = stop_and_resume(config, tmp_path, stop_after=1)
    assert resumed["gains"] == whole["gains"]
    assert resumed["derivative_tau_s"] == whole["derivative_tau_s"]
    taus = list(whole["derivative_tau_s"].values())
    assert len(taus) == 3 and all(0.0005 * (1 - 1e-6) <= t <= 0.02 * (1 + 1e-6) for t in taus)
    assert set(whole["gains"]["hip"]) == {"kp", "ki", "kd"}
    assert whole["search_box"]["derivative_tau_s"] == [0.0005, 0.02]


def test_evaluate_simulates_each_joints_recorded_tau_from_result_and_gains_yaml(tmp_path):
    """`evaluate --gains` of result.json and of gains.yaml simulates the tuned Tf: the tune's
    ITAE again (and not the one derivative_tau gives); gains.yaml's exojax block holds each
    joint's Tf and its law warning names them."""
    import yaml  # noqa: PLC0415

    from exojax import evaluation, tuning  # noqa: PLC0415
    from exojax.runs import gains_files  # noqa: PLC0415

    config = _tau_config(steps=60)
    result = tuning.run(config, tmp_path / "run")
    text = (tmp_path / "run" / "gains.yaml").read_text()
    block = yaml.safe_load(text)["exojax_tuning"]["ros__parameters"]
    by_joint = block["derivative_filter_tau_per_joint_s"]
    assert [by_joint[j] for j in ("hip_l", "hip_r")] == [result["derivative_tau_s"]["hip"]] * 2
    warnings = [line for line in text.splitlines() if line.startswith("# WARNING:")]
    assert any("tau tuned per group" in line for line in warnings)
    for name in ("result.json", "gains.yaml"):
        report, _ = evaluation.simulate(config, tmp_path / "run" / name)
        for kind in ("hip", "knee", "ankle"):
            assert report["itae"][kind] == pytest.approx(result["itae"][kind], rel=1e-9)
    plain = gains_files.load(tmp_path / "run" / "result.json").values[:, :3]
    untuned, _ = evaluation.simulate(config, plain)
    assert untuned["itae"]["total"] != pytest.approx(result["itae"]["total"], rel=1e-9)


# Z-N's gains on the paper's subject, as tests/test_margin_floor.py holds them.
ZN = np.array([[110.545, 278.03, 10.988], [83.127, 350.45, 4.9294], [30.18, 285.27, 0.7983]])


def test_the_margin_floor_holds_each_loop_by_its_own_tau(cycle_task):
    """With Tf per set the floor's grid margins equal margins.margins' refined ones (each loop
    linearised with its group's Tf) within 0.05 dB / deg, stability included, on Tf across the
    box; its closed loop is margins.closed_loop's at any Tf to 1e-9."""
    from exojax.control import margin_floor, margins  # noqa: PLC0415

    task = dataclasses.replace(
        cycle_task, control=dataclasses.replace(cycle_task.control, tune_derivative_tau=True)
    )
    loops = margin_floor.make_loops(task, 2.0)
    rng = np.random.default_rng(5)
    drawn = ZN[None] * np.exp(rng.uniform(np.log(1 / 5), np.log(5), (3, 3, 3)))
    taus = np.exp(rng.uniform(np.log(0.0005), np.log(0.02), (4, 3)))
    sets = np.concatenate([np.concatenate([ZN[None], drawn]), taus[..., None]], axis=-1)
    found = margin_floor.worst(loops, sets)
    seen = set()
    for i, gains in enumerate(sets):
        exact = margins.margins(task, gains, 2.0)
        for g, kind in enumerate(("hip", "knee", "ankle")):
            want = exact[kind]
            assert bool(found.stable[i, g]) == want["stable"], (i, kind)
            seen.add(want["stable"])
            for key, got in (
                ("gain_margin_db", found.gain_margin_db[i, g]),
                ("phase_margin_deg", found.phase_margin_deg[i, g]),
            ):
                expect = np.inf if want[key] is None else want[key]
                if np.isinf(expect):
                    assert np.isinf(got), (i, kind, key)
                else:
                    assert got == pytest.approx(expect, abs=0.05), (i, kind, key)
    assert seen == {True, False}, "stable and unstable loops both checked"
    plant = margins.held_plant(margins.linearise_joints(task, [0.3])[0][0], 1)
    size = loops.integral_state
    parts = margin_floor._tau_closed_loop(margin_floor._padded(plant, size), 0)
    kp, ki, kd, tau = 80.0, 40.0, 3.0, 0.0123
    alpha = plant.dt / (tau + plant.dt)
    built = np.tensordot([1.0, alpha, kp, ki, kd, kd * alpha], parts, axes=1)
    np.testing.assert_allclose(
        built,
        margins.closed_loop(margin_floor._padded(plant, size), [kp, ki, kd], tau, 0),
        atol=1e-9,
    )


def test_the_comparison_tunes_and_verifies_each_groups_tau(tmp_path):
    """`exojax compare` with a tuned Tf: every run records its groups' Tf, its gains file holds
    them, and its C-engine verification (evaluate of that file) gives the tune's ITAE."""
    import json  # noqa: PLC0415

    from exojax.experiments import compare  # noqa: PLC0415

    config = tmp_path / "c.toml"
    config.write_text(
        '[run]\nsteps = 60\nbackend = "mujoco"\n[control]\ntune_derivative_tau = true\n'
        "[swarm]\nparticles = 4\niterations = 2\n"
    )
    out = tmp_path / "cmp"
    assert compare.main(["--config", str(config), "--out", str(out), "--seeds", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    for method in ("pso", "apso"):
        (run,) = results["methods"][method]
        assert set(run["derivative_tau_s"]) == {"hip", "knee", "ankle"}
        saved = json.loads((out / run["gains_file"]).read_text())
        assert saved["derivative_tau_s"] == run["derivative_tau_s"]
        for kind in ("hip", "knee", "ankle"):
            assert run["metrics"]["itae"][kind] == pytest.approx(run["tune_itae"][kind], rel=1e-9)
