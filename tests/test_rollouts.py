"""Tests of the two rollouts (exojax.rollout_mujoco, exojax.rollout_mjx): one contract, parity
between MJX and the C engine, +inf for diverged rollouts, exact replay, and the solver setting.

The MJX work is one compiled evaluate of (4 particles, 1000 steps), shared through conftest, and
one compiled traces program; everything else runs on the C engine, which is cheap.
"""

import mujoco
import numpy as np
import pytest

from exojax.body import addresses, model, task
from exojax.core import metrics
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mujoco import rollout as rollout_mujoco

BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
# Three sensible gain sets. 0.5 * BASE is deliberately not among them: with it the left toe
# grazes the floor at step 605 (penetration 0.0 mm, then one step of lift-off), a knife-edge on
# which float32 and float64 take different branches, and MJX and the C engine then differ by 1%
# in ITAE (measured; in float64 MJX agrees with the C engine to 1e-15 on it too).
GOOD = np.stack([0.7 * BASE, BASE, 2.0 * BASE])
BAD = {
    "nan": np.full((3, 3), np.nan),
    "inf": np.full((3, 3), np.inf),
    "one_nan": np.where(np.arange(9).reshape(3, 3) == 5, np.nan, BASE),  # knee Kd only
    # Positive feedback: every joint is pushed away from its reference at full torque.
    "negative_kp": np.tile([-2000.0, 0.0, 0.0], (3, 1)),
}


def _particles(bad):
    return np.concatenate([GOOD, bad[None]])  # (4, 3, 3): the shared MJX program's shape


@pytest.fixture(scope="module")
def scores(cycle_task, mjx_evaluate):
    """{kind: (C engine ITAE (4, 3), MJX ITAE (4, 3))} with BAD[kind] as the fourth particle."""
    out = {}
    for kind, bad in BAD.items():
        gains = _particles(bad)
        out[kind] = (rollout_mujoco.evaluate(cycle_task, gains), mjx_evaluate(gains))
    return out


@pytest.fixture(scope="module")
def c_traces(cycle_task):
    return rollout_mujoco.traces(cycle_task, BASE)


@pytest.fixture(scope="module")
def mjx_traces(cycle_task, mjx_device):
    return rollout_mjx.traces(cycle_task, BASE, mjx_device)


def _replay(mj_model, trace, actuator):
    """Step a fresh MjData from the trace's initial state with its ctrl: q (T, 6), ncon (T,)."""
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = trace["qpos0"]
    mj_data.qvel[:] = trace["qvel0"]
    mj_data.act[:] = 0.0
    adr = addresses.addresses(mj_model)
    q, ncon = np.zeros_like(trace["q"]), np.zeros(len(trace["q"]), dtype=int)
    for k, u in enumerate(trace["ctrl"]):
        q[k] = mj_data.qpos[adr.qpos]
        mj_data.ctrl[actuator] = u
        mujoco.mj_step(mj_model, mj_data)
        ncon[k] = mj_data.ncon
    return q, ncon


def test_evaluate_contract(scores):
    """Both backends' evaluate map gains (P, 3, 3) to ITAE (P, 3), finite for sensible gains."""
    for c_score, mjx_score in scores.values():
        assert c_score.shape == mjx_score.shape == (4, 3)
        assert np.isfinite(c_score[:3]).all() and np.isfinite(mjx_score[:3]).all()
        assert (c_score[:3] > 0).all()


@pytest.mark.parametrize("backend", ["mujoco", "mjx"])
def test_traces_contract(backend, cycle_task, c_traces, mjx_traces):
    """Both backends' traces give t (T,) and qref q ctrl tau (T, 6), sampled on the task's times."""
    trace = {"mujoco": c_traces, "mjx": mjx_traces}[backend]
    steps = cycle_task.steps
    assert trace["t"].shape == (steps,)
    np.testing.assert_allclose(trace["t"], np.arange(steps) * 0.002, atol=1e-12)
    for key in ("qref", "q", "ctrl", "tau"):
        assert trace[key].shape == (steps, 6), key
        assert np.isfinite(trace[key]).all(), key
    np.testing.assert_array_equal(trace["qref"], cycle_task.qref)
    assert trace["itae"].shape == (3,)
    limit = cycle_task.adr.torque_limit
    assert (np.abs(trace["ctrl"]) <= limit).all()


@pytest.mark.parametrize("backend", ["mujoco", "mjx"])
def test_rollout_starts_on_reference_at_rest(backend, cycle_task, c_traces, mjx_traces):
    """The rollout starts on the reference with zero velocity: q[0] = qref[0], qvel0 = 0."""
    trace = {"mujoco": c_traces, "mjx": mjx_traces}[backend]
    np.testing.assert_allclose(
        cycle_task.qpos0[cycle_task.adr.qpos], cycle_task.qref[0], atol=1e-15
    )
    np.testing.assert_array_equal(cycle_task.qvel0, 0.0)
    np.testing.assert_allclose(trace["q"][0], trace["qref"][0], atol=1e-7)  # MJX in float32


def test_itae_parity_mjx_vs_c_engine_over_a_gait_cycle_with_contact(cycle_task, scores):
    """MJX (float32) equals the C engine on ITAE per joint to 1e-3 relative over a full cycle.

    The tolerance is 1e-3; measured agreement is about 1e-6 (largest 7.9e-7 on these gains). It
    holds because MJX runs the C engine's algorithms (in float64 the two agree to 1e-15), so what
    remains is float32 round-off; and because the initial state keeps the feet 1 mm clear of the
    floor, no contact starts on a knife-edge (a foot exactly touching made float32 and float64
    disagree from step 1, by 1%). A grazing contact later in the run is such a knife-edge too,
    which is why 0.5 * BASE is not in GOOD. The feet do touch the floor in this cycle (checked).
    """
    c_score, mjx_score = scores["nan"]
    np.testing.assert_allclose(mjx_score[:3], c_score[:3], rtol=1e-3)
    for gains in GOOD:
        trace = rollout_mujoco.traces(cycle_task, gains)
        _, ncon = _replay(cycle_task.mj_model, trace, cycle_task.adr.actuator)
        # On the normative gait the support carries most of the weight (neither leg is ever
        # straight), so contact is brief: 55 to 272 steps of this cycle on these gains.
        assert (ncon > 0).sum() > 50, "the feet should be on the floor for part of the cycle"


def test_trace_parity_mjx_vs_c_engine(c_traces, mjx_traces):
    """MJX and the C engine give the same joint traces: q within 1e-4 rad over the cycle.

    Measured: q 4e-7 rad, ctrl and tau 7e-4 N m, ITAE 9e-7 relative.
    """
    np.testing.assert_allclose(mjx_traces["q"], c_traces["q"], rtol=0, atol=1e-4)
    # The commands follow from q through the PID law; 1e-2 N m of a 100 N m range.
    np.testing.assert_allclose(mjx_traces["ctrl"], c_traces["ctrl"], rtol=0, atol=1e-2)
    np.testing.assert_allclose(mjx_traces["tau"], c_traces["tau"], rtol=0, atol=1e-2)
    np.testing.assert_allclose(mjx_traces["itae"], c_traces["itae"], rtol=1e-3)


@pytest.mark.parametrize("kind", list(BAD))
def test_diverged_rollout_scores_inf_never_nan(kind, scores):
    """A diverged particle (non-finite or destabilising gains) scores +inf, never NaN, on both."""
    for score in scores[kind]:  # the C engine's, then MJX's
        assert not np.isnan(score).any()
        assert np.isposinf(score[3]).all()
        assert np.isfinite(score[:3]).all()


def test_diverged_particle_does_not_disturb_the_others(scores):
    """The sensible particles score the same whatever the fourth, diverging, particle is."""
    c_ref, mjx_ref = scores["nan"]
    for c_score, mjx_score in scores.values():
        np.testing.assert_array_equal(c_score[:3], c_ref[:3])
        np.testing.assert_array_equal(mjx_score[:3], mjx_ref[:3])


def test_destabilising_gains_drive_the_joints_away(cycle_task):
    """With Kp = -2000 the joints leave their reference by more than the divergence threshold.

    So its +inf on both backends is the objective's "far outside its range" rule at work on real,
    finite joint angles: positive feedback pins every joint at full torque against a limit, and
    the first to pass 1 rad of error (at step 194) is the right knee, held at its hyperextension
    stop (-0.09 rad) while its reference flexes towards 0.91 rad.
    """
    trace = rollout_mujoco.traces(cycle_task, BAD["negative_kp"])
    assert np.isfinite(trace["q"]).all()
    error = np.abs(trace["qref"] - trace["q"])
    assert error.max() > cycle_task.control.max_error
    first = np.argmax((error > cycle_task.control.max_error).any(axis=1))
    assert first < 300, "diverges within the first 0.6 s"
    np.testing.assert_allclose(np.abs(trace["ctrl"][first]), cycle_task.adr.torque_limit)
    assert np.isposinf(trace["itae"]).all()


def test_replay_of_ctrl_reproduces_the_c_engine_trace(cycle_task, c_traces):
    """Writing traces['ctrl'][k] to data.ctrl and calling mj_step reproduces traces['q'] exactly."""
    q, ncon = _replay(cycle_task.mj_model, c_traces, cycle_task.adr.actuator)
    np.testing.assert_array_equal(q, c_traces["q"])
    assert ncon.max() > 0


def test_itae_from_traces_equals_evaluate(cycle_task, c_traces, mjx_traces, scores):
    """traces' ITAE is evaluate's ITAE, and both are metrics.itae of the traced error."""
    c_score, mjx_score = scores["nan"]
    np.testing.assert_array_equal(c_traces["itae"], c_score[1])
    recomputed = metrics.per_kind(metrics.itae(c_traces["t"], c_traces["qref"] - c_traces["q"]))
    np.testing.assert_allclose(c_traces["itae"], recomputed, rtol=1e-12)
    # Two float32 programs (vmapped and not): equal up to round-off.
    np.testing.assert_allclose(mjx_traces["itae"], mjx_score[1], rtol=1e-5)


def test_solver_setting_agrees_with_a_tight_one():
    """The model's Newton setting (8 iterations, 4 line search) is a converged solve: its ITAE
    matches a tight one's over the full horizon, for tracking gains and for poor ones.

    Tight: 100 iterations, 50 line-search iterations, tolerance 1e-12. Measured (C engine, the 8
    s horizon): at most 2.2e-7 relative over the benchmark's 31 gain sets; the 4 iterations the
    model had before missed by up to 0.12 there, and by 0.12 on these gains, which this test's
    1e-5 catches.
    """
    from exojax.experiments.bench import particle_gains

    gains = np.concatenate([GOOD, (0.5 * BASE)[None], particle_gains(6)])
    results = []
    for tight in (False, True):
        mj_model = model.load_model()  # a fresh copy: the session's model must stay untouched
        if tight:
            mj_model.opt.iterations, mj_model.opt.ls_iterations = 100, 50
            mj_model.opt.tolerance = 1e-12
        results.append(rollout_mujoco.evaluate(task.make_task(mj_model), gains))
    default, tight = results
    assert np.isfinite(default).all()
    np.testing.assert_allclose(default, tight, rtol=1e-5)


def test_solver_iterations_are_counted_each_step_within_the_cap(cycle_task):
    """Newton iterations per step and simulation: some where the feet touch, never over the
    model's cap."""
    counts = rollout_mujoco.solver_iterations(cycle_task, GOOD)
    assert counts.shape == (cycle_task.steps, len(GOOD))
    assert counts.min() >= 0 and 0 < counts.max() <= cycle_task.mj_model.opt.iterations


def test_mjx_rollout_traces_its_dot_products_in_full_float32():
    """Every dot product of the MJX rollout is traced at HIGHEST precision, so that a GPU may
    not run them in TF32 (at XLA's default an H200 missed the C engine by up to 3e-5, a
    knife-edge by 8e-3); "default" leaves the choice to XLA."""
    import re

    import jax
    import jax.numpy as jnp

    short = task.make_task(model.load_model(), steps=3)
    device = rollout_mjx.put(short)
    for asked, traced in (("highest", "HIGHEST"), ("default", "DEFAULT")):
        jaxpr = str(
            jax.make_jaxpr(rollout_mjx.make_rollout(short, precision=asked))(
                device, jnp.ones((3, 3))
            )
        )
        found = re.findall(r"precision=\(Precision\.(\w+)", jaxpr)
        # Every dot carries the asked precision: none left at None ("whatever XLA likes").
        assert len(found) == jaxpr.count("dot_general[") > 0, (asked, len(found))
        assert set(found) == {traced}, (asked, set(found))


def test_warp_buffers_hold_every_contact_and_constraint_row(cycle_task):
    """MuJoCo Warp drops what its buffers cannot hold, so their sizes are bounds, checked here
    against the C engine over the cycle: 4 foot spheres on the floor, 4 rows each (pyramidal,
    condim 3), plus the 6 joint limits."""
    mj_model = cycle_task.mj_model
    assert rollout_mjx.contacts_per_world(mj_model) == 4
    assert rollout_mjx.constraint_rows(mj_model) == 4 * 4 + 6
    for gains in (*GOOD, 0.2 * BASE):
        trace = rollout_mujoco.traces(cycle_task, gains)
        data = mujoco.MjData(mj_model)
        data.qpos[:], data.qvel[:] = trace["qpos0"], trace["qvel0"]
        for ctrl in trace["ctrl"]:
            data.ctrl[cycle_task.adr.actuator] = ctrl
            mujoco.mj_step(mj_model, data)
            assert data.ncon <= 4 and data.nefc <= 22


def test_warp_sizing_refuses_what_it_cannot_bound(mj_model, cycle_task):
    spec = mujoco.MjSpec.from_file(str(model.MODEL_PATH))
    heel = spec.geom("heel_l")
    heel.type, heel.size = mujoco.mjtGeom.mjGEOM_BOX, [0.02, 0.02, 0.02]  # 4 points on a plane
    with pytest.raises(ValueError, match="sphere-plane"):
        rollout_mjx.contacts_per_world(spec.compile())
    spec = mujoco.MjSpec.from_file(str(model.MODEL_PATH))
    spec.geom("toe_r").contype = 1  # collisions found dynamically, not as pairs
    with pytest.raises(ValueError, match="sphere-plane"):
        rollout_mjx.contacts_per_world(spec.compile())
    with pytest.raises(ValueError, match="batch"):
        rollout_mjx.put(cycle_task, "warp")
    with pytest.raises(ValueError, match="impl"):
        rollout_mjx.put(cycle_task, "cuda")


def test_warp_implementation_matches_the_c_engine():
    """Where warp-lang is installed (it is optional), MJX on MuJoCo Warp's kernels scores as the
    C engine does: measured 3.4e-6 relative over 200 steps on a 2-core CPU."""
    pytest.importorskip("warp")
    short = task.make_task(model.load_model(), steps=200)
    gains = np.stack([GOOD[0], 0.8 * GOOD[0], 1.2 * GOOD[0]])
    device = rollout_mjx.put(short, "warp", batch=len(gains))
    np.testing.assert_allclose(
        rollout_mjx.evaluate(short, gains, device),
        rollout_mujoco.evaluate(short, gains),
        rtol=1e-4,
    )
    # Quiet only where the line search ends at its cap (warp printed that from the device for
    # every simulation and step on an H100); a lost contact or constraint row still warns.
    from mujoco.mjx.third_party.mujoco_warp import OverflowType  # noqa: PLC0415

    warn = OverflowType(device.mjx_model.opt._impl.warn_overflow)
    assert warn == OverflowType.ALL & ~OverflowType.LS_ITERATIONS


def test_harness_spring_on_mjx_equals_the_c_engine_in_float64():
    """The harness's spring (a fixed tendon on trunk_z, `[exo] harness_stiffness`) is the same
    physics on MJX: over 300 steps of the loaded walk with the feet on the floor, MJX in float64
    equals the C engine's ITAE to 1e-9 (in float32 the loaded walk amplifies round-off:
    benchmarks/cpu-2026-12-25/loaded-parity/)."""
    import jax

    from exojax import config as cfg

    config = cfg.from_dict(
        {
            "run": {"steps": 300},
            "exo": {"support": "harness", "harness_stiffness": 1e4, "support_damping": 2000.0},
            "gait": {"close": True},
        }
    )
    loaded = cfg.build_task(config)
    assert loaded.mj_model.ntendon == 1 and addresses.legs_bear_weight(loaded.mj_model)
    gains = np.array([[[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]]])
    c_itae = rollout_mujoco.evaluate(loaded, gains)
    with jax.enable_x64(True):
        mjx_itae = rollout_mjx.evaluate(loaded, gains)
    np.testing.assert_allclose(mjx_itae, c_itae, rtol=1e-9)
    # The feet bore weight in those steps: the spring and the contacts both acted.
    forces = rollout_mujoco.traces(loaded, gains[0])["foot_force"]
    assert forces.sum(axis=1).max() > 0.3 * 893.0
