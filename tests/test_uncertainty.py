"""Uncertain worlds (`exojax.body.uncertainty`), a tune scored over them, and `certify`."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest

from exojax import config
from exojax.body import uncertainty
from exojax.cli import main
from exojax.core import risk
from exojax.engines import scenarios
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

RANGES = (
    "[uncertainty]\nthigh_mass = 0.2\nshank_mass = 0.2\nexo_mass = 0.2\nfoot_mass = 0.1\n"
    "trunk_mass = 0.1\nmotor_lag = [0.8, 1.5]\ndamping = [0.7, 1.3]\nfrictionloss = [0.0, 0.5]\n"
    "contact_friction = [0.7, 1.3]\ncontact_timeconst = [0.8, 1.5]\n"
    "support_stiffness = [0.8, 1.2]\nweak_side = 0.3\n"
)
LOOP_RANGES = "delay_periods = [0, 2]\nnoise_std = [0.0, 0.002]\n"
needs_native = pytest.mark.skipif(not native.available(), reason="the native loop (numba)")


def _config(tmp_path, text: str, name: str = "c.toml"):
    path = tmp_path / name
    path.write_text(text)
    return config.load(path)


@pytest.fixture(scope="module")
def ranges():
    return config.from_dict(
        {
            "uncertainty": {
                "thigh_mass": 0.2,
                "exo_mass": 0.2,
                "motor_lag": [0.8, 1.5],
                "frictionloss": [0.0, 0.5],
                "delay_periods": [0, 2],
                "noise_std": [0.0, 0.002],
                "weak_side": 0.3,
            }
        }
    ).uncertainty


def test_draws_are_deterministic_per_seed_and_a_prefix_of_a_larger_draw(ranges):
    """The same (seed, purpose) draws the same worlds; the first n of 2n are the n; another seed
    or certify's purpose draws others."""
    a = uncertainty.draw_worlds(ranges, 7, uncertainty.TUNING, 4)
    assert a == uncertainty.draw_worlds(ranges, 7, uncertainty.TUNING, 4)
    assert a == uncertainty.draw_worlds(ranges, 7, uncertainty.TUNING, 8)[:4]
    assert a != uncertainty.draw_worlds(ranges, 8, uncertainty.TUNING, 4)
    certify = uncertainty.draw_worlds(ranges, 7, uncertainty.CERTIFY, 4)
    assert all(x.thigh_mass != y.thigh_mass for x, y in zip(a, certify, strict=True))
    for w in a:
        assert 0.8 <= w.thigh_mass <= 1.2 and 0 <= w.delay_periods <= 2
        assert 0.7 <= w.weak_scale <= 1.0 and w.weak_leg in uncertainty.LEGS


def test_the_default_ranges_draw_the_nominal_model(cycle_task):
    """Every range nominal: a world is the exact model, field for field."""
    u = uncertainty.UncertaintyConfig(draws=2)
    assert uncertainty.nominal(u)
    (w,) = uncertainty.draw_worlds(u, 0, uncertainty.TUNING, 1)
    t = uncertainty.apply(cycle_task, w)
    for field in ("body_mass", "body_inertia", "actuator_gear", "dof_damping", "pair_solref"):
        np.testing.assert_array_equal(
            getattr(t.mj_model, field), getattr(cycle_task.mj_model, field)
        )
    assert t.loop == cycle_task.loop


def test_a_world_really_changes_the_model_and_leaves_the_nominal_alone(cycle_task):
    """A world's factors land on a copy of the model: masses, inertias, lag, damping, friction,
    contact, support and the weak leg's gear; the delay on the loop; the task given is as was."""
    before = cycle_task.mj_model.body_mass.copy()
    w = uncertainty.World(
        0,
        thigh_mass=1.2,
        exo_mass=0.9,
        motor_lag=2.0,
        damping=0.5,
        frictionloss=0.3,
        delay_periods=2,
        contact_friction=0.8,
        contact_timeconst=1.5,
        support_stiffness=0.5,
        weak_leg="right",
        weak_scale=0.7,
    )
    t = uncertainty.apply(cycle_task, w)
    m, m0 = t.mj_model, cycle_task.mj_model
    import mujoco  # noqa: PLC0415

    thigh = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "thigh_l")
    femur = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "exo_femur_r")
    assert m.body_mass[thigh] == pytest.approx(1.2 * m0.body_mass[thigh])
    np.testing.assert_allclose(m.body_inertia[thigh], 1.2 * m0.body_inertia[thigh])
    assert m.body_mass[femur] == pytest.approx(0.9 * m0.body_mass[femur])
    adr = cycle_task.adr
    np.testing.assert_allclose(m.actuator_dynprm[adr.actuator, 0], 0.02)
    dofs = m.jnt_dofadr[adr.joint]
    np.testing.assert_allclose(m.dof_damping[dofs], 0.5 * m0.dof_damping[dofs])
    np.testing.assert_allclose(m.dof_frictionloss[dofs], 0.3)
    np.testing.assert_allclose(m.actuator_gear[adr.actuator, 0], [1, 1, 1, 0.7, 0.7, 0.7])
    np.testing.assert_allclose(m.pair_friction[:, 0], 0.4)
    np.testing.assert_allclose(m.pair_solref[:, 0], 0.03)
    z = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "trunk_z")
    assert m.jnt_stiffness[z] == pytest.approx(0.5 * m0.jnt_stiffness[z])
    assert t.loop.delay_periods == 2
    np.testing.assert_array_equal(m0.body_mass, before)
    # and the rollout sees it: another world, another ITAE
    gains = np.tile([[200.0, 20.0, 5.0]], (3, 1))[None]
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:100])
    moved = dataclasses.replace(t, qref=t.qref[:100])
    assert not np.allclose(
        rollout_mujoco.evaluate(short, gains), rollout_mujoco.evaluate(moved, gains)
    )


def test_a_world_with_dry_friction_runs_the_solve_to_convergence(cycle_task):
    """Under dry friction the C engine's line search stops short at the model's cap (4 trips)
    and the joints move away from the converged solve; a world that draws `frictionloss` runs it
    to `DRY_FRICTION_LS_ITERATIONS` and follows the converged solve; a world without it keeps
    the model's cap."""
    gains = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:300])
    world = uncertainty.apply(short, uncertainty.World(0, frictionloss=0.5))
    assert world.mj_model.opt.ls_iterations == uncertainty.DRY_FRICTION_LS_ITERATIONS
    assert uncertainty.apply(short, uncertainty.World(0)).mj_model.opt.ls_iterations == 4

    def solved(t, ls_iterations: int, iterations: int, tolerance: float):
        m = copy.copy(t.mj_model)
        m.opt.ls_iterations, m.opt.iterations, m.opt.tolerance = (
            ls_iterations,
            iterations,
            tolerance,
        )
        return rollout_mujoco.traces(dataclasses.replace(t, mj_model=m), gains)["q"]

    converged = solved(world, 50, 100, 1e-12)
    capped = solved(world, 4, world.mj_model.opt.iterations, world.mj_model.opt.tolerance)
    assert np.abs(capped - converged).max() > 1e-4  # what the cap costs (3e-4 rad here)
    np.testing.assert_allclose(rollout_mujoco.traces(world, gains)["q"], converged, atol=1e-9)


@pytest.mark.parametrize(
    "text, words",
    [
        ("[uncertainty]\nmotor_lag = [1.5, 0.5]\n", "uncertainty.motor_lag"),
        ("[uncertainty]\nthigh_mass = 1.5\n", "uncertainty.thigh_mass"),
        ("[uncertainty]\nthigh_mass = -0.1\n", "uncertainty.thigh_mass"),
        ("[uncertainty]\nfrictionloss = [-1.0, 0.5]\n", "uncertainty.frictionloss"),
        ("[uncertainty]\nweak_side = 1.2\n", "uncertainty.weak_side"),
        ("[uncertainty]\ndraws = -1\n", "uncertainty.draws"),
        ("[uncertainty]\naggregate = 'median'\n", "uncertainty.aggregate"),
        ("[uncertainty]\nfloor_over = 'worst'\n", "uncertainty.floor_over"),
        ("[certify]\nsubjects = -1\n", "certify.subjects"),
        ("[uncertainty]\ndelay_periods = [0, 99]\n", "uncertainty.delay_periods"),
        ("[certify]\nmax_saturation = 1.5\n", "certify.max_saturation"),
    ],
)
def test_bad_ranges_are_one_line_and_exit_2(tmp_path, capsys, text, words):
    """A negative, inverted or out-of-[0, 1] range is refused in one line naming it, status 2."""
    (tmp_path / "c.toml").write_text(text)
    status = main(["tune", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and words in err
    assert not (tmp_path / "o").exists()


def test_worlds_of_their_own_loop_are_refused_on_mjx_in_one_line(tmp_path, capsys):
    """MJX closes over one loop: a tune whose worlds draw their own delay is refused there,
    before anything is written."""
    (tmp_path / "c.toml").write_text(
        "[run]\nsteps = 20\nbackend = 'mjx'\n[uncertainty]\ndraws = 2\n" + LOOP_RANGES
    )
    status = main(["tune", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and "MJX" in err
    assert not (tmp_path / "o").exists()


@needs_native
def test_worlds_of_their_own_loop_batch_on_the_c_engine_as_one_by_one(cycle_task, ranges):
    """Worlds that differ in delay and noise run in one C-engine batch as each runs alone."""
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:60])
    _, tasks = uncertainty.worlds_of(short, ranges, 3, uncertainty.TUNING, 3)
    assert scenarios.loops_differ(tasks)
    gains = np.tile([[150.0, 10.0, 4.0]], (3, 1))[None, None].repeat(3, 0)
    batch = scenarios.stack(tasks)
    together = scenarios.evaluate(batch, gains, stream=2)
    alone = scenarios.evaluate(batch, gains, one_call=False, stream=2)
    np.testing.assert_allclose(together, alone, rtol=1e-12)


@needs_native
def test_a_robust_tune_runs_and_resumes_exactly(tmp_path, stop_and_resume):
    """A tune over E = 3 worlds (delay and noise of their own included), stopped and resumed,
    ends where an uninterrupted one does; result.json holds each world's ITAE."""
    c = _config(
        tmp_path,
        "[run]\nsteps = 40\nbackend = 'mujoco'\n[swarm]\nparticles = 3\niterations = 3\n"
        + RANGES
        + LOOP_RANGES
        + "draws = 3\naggregate = 'cvar'\nalpha = 0.5\n",
    )
    whole, resumed, h1, h2 = stop_and_resume(c, tmp_path, stop_after=1)
    assert resumed["gains"] == whole["gains"] and resumed["itae"] == whole["itae"]
    assert h1["best"] == h2["best"] and h1["combined"] == h2["combined"]
    per_world = whole["uncertainty"]["itae_total_per_world"]
    assert len(per_world) == 3 and len(set(per_world)) == 3
    # Each group's ITAE is its CVaR over the worlds, as the cohort's robust set reports it.
    groups = risk.aggregate(whole["uncertainty"]["itae_per_world"], "cvar", 0.5)
    assert [whole["itae"][k] for k in ("hip", "knee", "ankle")] == pytest.approx(groups)


def test_a_robust_tune_held_to_a_margin_floor_takes_its_worlds_worst_and_resumes(
    tmp_path, stop_and_resume
):
    """With a margin floor, a tune over E = 2 worlds holds each set by the worst of its worlds'
    margins (each group's factor the largest of the worlds' factors, on every world), and a
    stopped and resumed run ends where an uninterrupted one does."""
    c = _config(
        tmp_path,
        "[run]\nsteps = 40\nbackend = 'mujoco'\n[swarm]\nparticles = 3\niterations = 3\n"
        "[control]\nmin_gain_margin_db = 6.0\nmin_phase_margin_deg = 30.0\n"
        + RANGES
        + "draws = 2\naggregate = 'max'\n",
    )
    whole, resumed, h1, h2 = stop_and_resume(c, tmp_path, stop_after=1)
    assert resumed["gains"] == whole["gains"] and resumed["itae"] == whole["itae"]
    assert h1["best"] == h2["best"] and h1["combined"] == h2["combined"]
    assert "margin_check" in whole


def test_a_floor_over_worlds_is_their_worst_factor():
    """`Floors.factors` of a run over several scenarios: each group's largest factor over them
    (or, by `floor_over`, their mean or CVaR), the same on each; a run of one scenario keeps its
    own."""
    from exojax.tuning.floors import Floors  # noqa: PLC0415
    from exojax.tuning.state import Run  # noqa: PLC0415

    class Fixed:
        def __init__(self, table):
            self.table = np.asarray(table, float)

        def factor(self, gains):
            return np.broadcast_to(self.table, (len(gains), 3))

    floors = Floors([Fixed([1.0, 2.0, 1.0]), Fixed([3.0, 1.0, 1.5])], "mujoco")
    swarm_config = config.default_config().swarm
    zn = np.ones((3, 3))
    both = Run((0, 1), swarm_config, 0, zn, "per_joint", "mean", 0.1)
    one = Run((1,), swarm_config, 0, zn, "per_joint")
    gains = np.ones((2, 3, 3))
    np.testing.assert_array_equal(floors.factors(both, gains)[0], [[3.0, 2.0, 1.5]] * 2)
    np.testing.assert_array_equal(floors.factors(both, gains)[1], [[3.0, 2.0, 1.5]] * 2)
    np.testing.assert_array_equal(floors.factors(one, gains)[0], [[3.0, 1.0, 1.5]] * 2)
    # floor_over: the factors' mean, or their CVaR (alpha 0.5 of two worlds: the worse one), the
    # same on each world; one scenario keeps its own whatever it says.
    mean = dataclasses.replace(both, floor_over="mean")
    np.testing.assert_array_equal(floors.factors(mean, gains)[1], [[2.0, 1.5, 1.25]] * 2)
    cvar = dataclasses.replace(both, floor_over="cvar", alpha=0.5)
    np.testing.assert_array_equal(floors.factors(cvar, gains)[0], [[3.0, 2.0, 1.5]] * 2)
    wide = dataclasses.replace(both, floor_over="cvar", alpha=1.0)
    np.testing.assert_array_equal(floors.factors(wide, gains)[0], [[2.0, 1.5, 1.25]] * 2)
    alone = dataclasses.replace(one, floor_over="mean")
    np.testing.assert_array_equal(floors.factors(alone, gains)[0], [[3.0, 1.0, 1.5]] * 2)


def test_clopper_pearson_known_answers():
    """10/10 bounds the rate at 0.05^(1/10) = 0.741; 0 passing bounds it at 0."""
    assert risk.clopper_pearson_lower(10, 10) == pytest.approx(0.7411, abs=1e-4)
    assert risk.clopper_pearson_lower(1000, 1000) == pytest.approx(0.05**0.001)
    assert risk.clopper_pearson_lower(8, 10) == pytest.approx(0.4931, abs=1e-4)
    assert risk.clopper_pearson_lower(0, 5) == 0.0


@needs_native
def test_certify_on_eight_worlds_writes_its_three_files(tmp_path, capsys):
    """certify scores a gains file on 8 fresh worlds: the three files, a pass count that agrees
    with the per-world metrics and criteria, and the bound of that count."""
    gains = tmp_path / "gains.json"
    table = {k: {"kp": 200.0, "ki": 20.0, "kd": 5.0} for k in ("hip", "knee", "ankle")}
    gains.write_text(json.dumps({"gains": table}))
    (tmp_path / "c.toml").write_text(
        "[run]\nsteps = 40\n" + RANGES + LOOP_RANGES + "[certify]\nmax_error_deg = 3.0\n"
    )
    out = tmp_path / "cert"
    args = ["certify", "--gains", str(gains), "--config", str(tmp_path / "c.toml")]
    assert main([*args, "--draws", "8", "--out", str(out)]) == 0
    assert "worlds pass" in capsys.readouterr().out
    for name in ("certificate.json", "report.md", "certify.png"):
        assert (out / name).is_file()
    c = json.loads((out / "certificate.json").read_text())
    assert c["draws"] == 8 and len(c["per_world"]["itae"]) == 8
    ok = [
        (not d) and e <= 3.0 and s <= 0.1
        for d, e, s in zip(
            c["per_world"]["diverged"],
            c["per_world"]["max_error_deg"],
            c["per_world"]["saturation"],
            strict=True,
        )
    ]
    assert c["passed"] == sum(ok) == sum(c["per_world_passed"])
    assert c["lower_bound_95"] == pytest.approx(risk.clopper_pearson_lower(sum(ok), 8))
    assert len(c["worst"]) == 8 and "thigh_mass" in c["worst"][0]["world"]
    assert "Clopper" in (out / "report.md").read_text()
    # The worst worlds re-simulated: the worst's own max error again, from its redrawn world.
    traces = np.load(out / "worst-traces.npz")
    assert list(traces["world"]) == [w["world"]["index"] for w in c["worst"]]
    error = np.degrees(np.abs(traces["qref"][0] - traces["q"][0]).max())
    assert error == pytest.approx(c["worst"][0]["max_error_deg"], rel=1e-12)


def test_certify_spreads_its_worlds_over_the_cohorts_subjects(tmp_path, capsys):
    """`[certify] subjects = 3`: the subjects are the cohort sampler's (the worlds' seed), world i
    is drawn on subject i mod 3's own model and period, and each world's ITAE is that world's
    rollout on its subject alone."""
    from exojax.certify import score as certify_score  # noqa: PLC0415
    from exojax.cohort import patients  # noqa: PLC0415

    gains = tmp_path / "gains.json"
    table = {k: {"kp": 200.0, "ki": 20.0, "kd": 5.0} for k in ("hip", "knee", "ankle")}
    gains.write_text(json.dumps({"gains": table}))
    (tmp_path / "c.toml").write_text("[run]\nsteps = 40\n" + RANGES + "[certify]\nsubjects = 3\n")
    out = tmp_path / "cert"
    args = ["certify", "--gains", str(gains), "--config", str(tmp_path / "c.toml")]
    assert main([*args, "--draws", "5", "--out", str(out)]) == 0
    c = json.loads((out / "certificate.json").read_text())
    loaded = config.validate(config.load(tmp_path / "c.toml"))
    drawn = patients.sample(dataclasses.replace(loaded.cohort, n=3, seed=loaded.run.seed))
    assert [s["height_m"] for s in c["subjects"]] == [p.height for p in drawn]
    assert len({s["height_m"] for s in c["subjects"]}) == 3
    for w in c["worst"]:
        assert w["subject"] == c["subjects"][w["world"]["index"] % 3]
    p = drawn[4 % 3]
    subject = config.override(loaded, height=p.height, mass=p.mass, period=p.period, steps=40)
    (world,), (task,) = uncertainty.worlds_of(
        config.build_task(subject), loaded.uncertainty, 0, uncertainty.CERTIFY, 1, first=4
    )
    alone = certify_score.world_metrics([task], np.array([[200.0, 20.0, 5.0]] * 3))
    assert c["per_world"]["itae"][4] == pytest.approx(float(alone["itae"][0]), rel=1e-12)
    assert world.index == 4
    report = (out / "report.md").read_text()
    assert "Subjects: 3 drawn by the cohort's sampler" in report and "| subject |" in report


def test_a_batch_recorded_without_the_replay_state_is_the_same_batch(cycle_task):
    """`record_batch(replay=False)` leaves out the loading traces' state and nothing else: the
    same score, q, ctrl and tau as with it."""
    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:30])
    gains = np.tile([[200.0, 20.0, 5.0]], (3, 1))[None].repeat(2, 0)
    score, full = rollout_mujoco.record_batch((short,), np.zeros(2, int), gains)
    lean_score, lean = rollout_mujoco.record_batch((short,), np.zeros(2, int), gains, replay=False)
    assert "replay" in full and "replay" not in lean
    np.testing.assert_array_equal(lean_score, score)
    for key in ("q", "ctrl", "tau"):
        np.testing.assert_array_equal(lean[key], full[key])


def test_certify_counts_a_torque_limit_as_the_engines_do(cycle_task):
    """A world's saturation is the share of samples at which some command is at its limit as
    `metrics.at_limit` (and so the engines' counters) has it, not a stricter test of its own."""
    from exojax.certify import score as certify_score  # noqa: PLC0415
    from exojax.core import metrics  # noqa: PLC0415

    short = dataclasses.replace(cycle_task, qref=cycle_task.qref[:80])
    gains = np.tile([[4000.0, 0.0, 40.0]], (3, 1))  # stiff enough to hit the limits
    found = certify_score.world_metrics([short], gains)
    _, rec = rollout_mujoco.record_batch((short,), [0], gains[None])
    at = metrics.at_limit(rec["ctrl"], short.adr.torque_limit)  # (T, 1, 6)
    np.testing.assert_array_equal(at.sum(axis=0), rec["at_limit"])
    assert at.any() and found["saturation"][0] == at.any(axis=-1).mean()


@pytest.fixture(scope="module")
def harness_task():
    """A short task on the built-in model held by the harness (30 % of the weight)."""
    c = config.from_dict({"run": {"steps": 40}, "exo": {"support": "harness"}})
    return config.build_task(c)


def _harness_force(task) -> float:
    """The harness's upward force, N: the trunk's gravity compensation at its own weight."""
    import mujoco  # noqa: PLC0415

    m = task.mj_model
    hat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hat")
    return float(m.body_gravcomp[hat] * m.body_mass[hat] * -m.opt.gravity[2])


def test_a_harness_world_carries_its_share_of_the_worlds_weight(harness_task):
    """Under the harness a heavier trunk does not make the harness carry more than its share:
    the force stays the share (the model's, or the world's own) of the world's whole weight."""
    m0 = harness_task.mj_model
    g = -m0.opt.gravity[2]
    assert _harness_force(harness_task) == pytest.approx(0.3 * m0.body_mass.sum() * g)
    heavy = uncertainty.apply(harness_task, uncertainty.World(0, trunk_mass=1.2, thigh_mass=0.9))
    total = heavy.mj_model.body_mass.sum()
    assert total != pytest.approx(m0.body_mass.sum())
    assert _harness_force(heavy) == pytest.approx(0.3 * total * g, rel=1e-12)
    share = uncertainty.apply(harness_task, uncertainty.World(0, support_fraction=0.45))
    assert _harness_force(share) == pytest.approx(0.45 * m0.body_mass.sum() * g, rel=1e-12)


@pytest.mark.parametrize(
    "text, words",
    [
        (
            "[exo]\nsupport = 'harness'\n[uncertainty]\nsupport_stiffness = [0.8, 1.2]\n",
            "uncertainty.support_stiffness",
        ),
        ("[uncertainty]\nsupport_fraction = [0.2, 0.4]\n", "uncertainty.support_fraction"),
        (
            "[exo]\nsupport = 'harness'\n[uncertainty]\nsupport_fraction = [0.2, 1.4]\n",
            "uncertainty.support_fraction",
        ),
    ],
)
def test_a_support_range_the_support_lacks_is_one_line(tmp_path, capsys, text, words):
    """The bars' stiffness range under the harness, the harness's share under the bars, or a
    share past [0, 1]: refused in one line, status 2."""
    (tmp_path / "c.toml").write_text(text)
    status = main(["tune", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and words in err


def test_a_harness_share_range_draws_within_it():
    """`support_fraction = [low, high]` draws each world's share within it; the default keeps
    the model's (None), and adding the range leaves every other quantity's draw as it was."""
    u = config.from_dict(
        {"exo": {"support": "harness"}, "uncertainty": {"support_fraction": [0.2, 0.4]}}
    ).uncertainty
    worlds = uncertainty.draw_worlds(u, 3, uncertainty.TUNING, 5)
    assert all(0.2 <= w.support_fraction <= 0.4 for w in worlds)
    plain = uncertainty.draw_worlds(uncertainty.UncertaintyConfig(), 3, uncertainty.TUNING, 5)
    assert all(w.support_fraction is None for w in plain)
    assert [dataclasses.replace(w, support_fraction=None) for w in worlds] == plain


def test_a_world_that_rests_elsewhere_starts_at_its_own_rest(cycle_task):
    """On the bars a softer spring rests the trunk lower: the world starts there (as the task
    builder places the nominal one), not at the nominal start; a world that changes neither
    weight nor support keeps the nominal start exactly."""
    from exojax.body import addresses  # noqa: PLC0415

    soft = uncertainty.apply(cycle_task, uncertainty.World(0, support_stiffness=0.8))
    z = cycle_task.adr.trunk_z_qpos
    expected, _ = addresses.initial_state(soft.mj_model, cycle_task.qref[0])
    np.testing.assert_array_equal(soft.qpos0, expected)
    assert soft.qpos0[z] < cycle_task.qpos0[z] - 0.01  # about 2 cm lower
    same = uncertainty.apply(cycle_task, uncertainty.World(0, damping=1.3))
    assert same.qpos0 is cycle_task.qpos0
