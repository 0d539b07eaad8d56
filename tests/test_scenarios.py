"""Tests of scenarios as a batch axis (exojax.scenarios, scenarios_mjx, sharding): one engine
call for several subjects and gaits scores each as that subject's own task alone, on the C
engine and on MJX, on one device or split over four, as does a whole MJX cohort run.

The cohort: three very different subjects walking three gait periods, over one short horizon.
"""

import dataclasses
import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from exojax import config as cfg
from exojax.engines import scenarios
from exojax.engines.mjx import sharding
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco

REPO = pathlib.Path(__file__).resolve().parents[1]
# (height m, mass kg, gait period s): a small light subject on a quick gait, the paper's
# subject, a tall heavy one on a slow gait.
SUBJECTS = ((1.50, 45.0, 1.6), (1.755, 74.2, 2.0), (1.95, 110.0, 2.6))
STEPS = 200
PARTICLES = 2
BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
UNSTABLE = np.tile([-2000.0, 0.0, 0.0], (3, 1))  # positive feedback at full torque
# (S, P, 3, 3): each scenario's own gains, around gains that track.
GAINS = BASE * np.random.default_rng(3).uniform(0.5, 2.0, (len(SUBJECTS), PARTICLES, 3, 3))


def subject_task(height: float, mass: float, period: float, steps: int = STEPS):
    """The task of one subject walking one gait period, built as a run's config builds it."""
    config = cfg.override(cfg.default_config(), height=height, mass=mass, steps=steps)
    config = dataclasses.replace(config, gait=dataclasses.replace(config.gait, period=period))
    return cfg.build_task(config)


def cohort_tasks(steps: int = STEPS):
    return [subject_task(*s, steps=steps) for s in SUBJECTS]


@pytest.fixture(scope="module")
def tasks():
    return cohort_tasks()


@pytest.fixture(scope="module")
def cohort(tasks):
    return scenarios.stack(tasks)


@pytest.fixture(scope="module")
def mjx_scores(cohort):
    """The MJX scenario evaluator's ITAE of GAINS on one device (compiled once a module)."""
    jax = pytest.importorskip("jax")
    score = scenarios.make_evaluator(cohort, "mjx", devices=jax.devices()[:1])
    return score(GAINS)


def test_the_cohort_differs_in_models_and_references(tasks):
    """The test means something: the subjects' masses and their references differ."""
    masses = [t.mj_model.body_mass.sum() for t in tasks]
    assert masses[0] < masses[1] < masses[2]
    assert not np.allclose(tasks[0].qref, tasks[2].qref)


@pytest.mark.parametrize("native_loop", [True, False], ids=["native", "numpy"])
def test_one_batch_scores_each_subject_as_its_own_task_alone(tasks, cohort, native_loop):
    """One C-engine call over all scenarios gives each scenario's ITAE of that subject's own
    task evaluated alone, a diverging particle's +inf included, on either loop."""
    if native_loop and not native.available():
        pytest.skip("the native loop does not load")
    gains = GAINS.copy()
    gains[1, 0] = UNSTABLE
    together = scenarios.evaluate(cohort, gains, native_loop=native_loop)
    assert together.shape == (len(tasks), PARTICLES, 3)
    for s, t in enumerate(tasks):
        alone = rollout_mujoco.evaluate(t, gains[s], native_loop=native_loop)
        np.testing.assert_allclose(together[s], alone, rtol=1e-9, atol=0)
    assert np.isinf(together[1, 0]).all() and np.isfinite(np.delete(together, 1, 0)).all()
    reference = scenarios.evaluate(cohort, gains, one_call=False, native_loop=native_loop)
    np.testing.assert_allclose(together, reference, rtol=1e-9, atol=0)


def test_simulations_in_any_order_run_their_own_scenario(tasks):
    """evaluate_batch reads each simulation's scenario from its index, not from its place in
    the batch: interleaved simulations score as the same gains on their task alone."""
    scenario = np.array([2, 0, 1, 0, 2, 1])
    gains = GAINS[scenario, np.arange(6) % PARTICLES]
    mixed = rollout_mujoco.evaluate_batch(tasks, scenario, gains)
    for i, s in enumerate(scenario):
        alone = rollout_mujoco.evaluate(tasks[s], gains[i : i + 1])
        np.testing.assert_allclose(mixed[i], alone[0], rtol=1e-9, atol=0)
    with pytest.raises(ValueError, match="indices below 3"):
        rollout_mujoco.evaluate_batch(tasks, np.array([0, 3]), gains[:2])


def test_a_batch_of_tasks_with_other_controls_or_horizons_is_refused(tasks):
    """Tasks that cannot share one batch are refused in one line, naming what differs."""
    other = dataclasses.replace(
        tasks[1], control=dataclasses.replace(tasks[1].control, max_error=0.5)
    )
    with pytest.raises(scenarios.ScenarioError, match="control"):
        scenarios.stack([tasks[0], other])
    with pytest.raises(scenarios.ScenarioError, match="horizon"):
        scenarios.stack([tasks[0], subject_task(*SUBJECTS[1], steps=STEPS + 1)])
    slower = dataclasses.replace(tasks[1], loop=dataclasses.replace(noisy_loop(1), control_every=2))
    with pytest.raises(scenarios.ScenarioError, match="loop"):
        scenarios.stack([dataclasses.replace(tasks[0], loop=noisy_loop(0)), slower])
    # Worlds of their own noise (or delay) batch on the C engine's native loop; MJX refuses them.
    noisy = dataclasses.replace(tasks[1], loop=noisy_loop(1))
    worlds = scenarios.stack([dataclasses.replace(tasks[0], loop=noisy_loop(0)), noisy])
    with pytest.raises(scenarios.ScenarioError, match="C engine"):
        scenarios.make_evaluator(worlds, "mjx")
    with pytest.raises(ValueError, match="one row per scenario|S = 3"):
        scenarios.evaluate(scenarios.stack(tasks), GAINS[:2])


def noisy_loop(seed: int):
    """A loop with measurement noise large enough that two streams score apart by more than
    the engines' parity tolerance."""
    from exojax.core import loop as control_loop  # noqa: PLC0415

    return control_loop.LoopConfig(noise_std=0.01, noise_seed=seed)


def test_mjx_reads_the_noise_stream_asked_for(tasks):
    """With noise on, MJX's scenario evaluator asked for a stream scores what the C engine does
    on that stream (the device's noise leaf swapped), and the evaluation stream otherwise."""
    jax = pytest.importorskip("jax")
    from exojax.core import loop as control_loop  # noqa: PLC0415

    short = [dataclasses.replace(t, qref=t.qref[:60], loop=noisy_loop(0)) for t in tasks[:2]]
    batch = scenarios.stack(short)
    gains = GAINS[:2]
    stream = control_loop.tuning_stream(4)
    score = scenarios.make_evaluator(batch, "mjx", devices=jax.devices()[:1])
    c_stream = scenarios.evaluate(batch, gains, stream=stream)
    c_evaluation = scenarios.evaluate(batch, gains)
    assert np.abs(c_stream / c_evaluation - 1).max() > 1e-2  # the streams score apart
    np.testing.assert_allclose(score(gains, stream), c_stream, rtol=1e-3)
    np.testing.assert_allclose(score(gains), c_evaluation, rtol=1e-3)


def test_stacking_identical_tasks_stacks_no_leaf():
    """Two separately built tasks of the same subject and gait share every device leaf."""
    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    same = scenarios.stack([subject_task(*SUBJECTS[1]), subject_task(*SUBJECTS[1])])
    assert scenarios_mjx.stacked_leaves(scenarios_mjx.put(same)) == []


def test_stacked_fields_are_each_subjects_own_compiled_constants(tasks, cohort):
    """Every stacked leaf's row s is scenario s's own: its compiled model's mass-derived
    constants (not scenario 0's, not rescaled), its reference and initial state."""
    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    stacked = scenarios_mjx.put(cohort)
    paths = scenarios_mjx.stacked_leaves(stacked)
    derived = ("body_subtreemass", "body_invweight0", "dof_invweight0", "actuator_acc0")
    for name in ("body_mass", "body_inertia", *derived):
        assert f".mjx_model.{name}" in paths
        rows = np.asarray(getattr(stacked.device.mjx_model, name))
        for s, t in enumerate(tasks):
            np.testing.assert_allclose(rows[s], getattr(t.mj_model, name), rtol=1e-6)
    assert ".qref" in paths
    np.testing.assert_allclose(np.asarray(stacked.device.qref)[2], tasks[2].qref, rtol=1e-6)
    # Shared where equal: the joint ranges and the torque limits do not depend on the subject.
    assert ".mjx_model.jnt_range" not in paths and ".limit" not in paths


def test_mjx_stacked_matches_the_c_engine_per_scenario(cohort, mjx_scores):
    """The stacked MJX program's ITAE per scenario equals the C engine's for that subject's
    own task to 1e-3 relative (the engines' parity, as for one task)."""
    c_engine = scenarios.evaluate(cohort, GAINS)
    assert np.isfinite(c_engine).all()
    np.testing.assert_allclose(mjx_scores, c_engine, rtol=1e-3)


def test_the_split_pads_the_cheaper_axis_with_copies_of_a_real_row():
    """plan pads the axis that adds fewer simulations; pad appends copies of row 0."""
    assert sharding.plan((3, 2), 4) == (0, 4)  # 8 simulations, not 12
    assert sharding.plan((1, 30), 8) == (1, 32)  # a single patient splits its particles
    assert sharding.plan((256, 30), 8) == (0, 256)
    x = np.arange(6).reshape(3, 2)
    np.testing.assert_array_equal(sharding.pad(x, 0, 4), [[0, 1], [2, 3], [4, 5], [0, 1]])
    np.testing.assert_array_equal(sharding.pad(x, 1, 3), [[0, 1, 0], [2, 3, 2], [4, 5, 4]])
    assert sharding.pad(x, 0, 3) is x


# A tiny MJX cohort: 6 scenarios (the default subject, 3 training and 2 held-out patients), the
# per-patient tunes and the robust set in one batch of 9 rows x 3 rollouts, which 4 devices
# split with padding; Z-N on short tests with a coarse bracket, which only sets the start.
COHORT_PATIENTS = "id,height,mass,period\na,1.62,58,1.8\nb,1.75,72,2.0\nc,1.86,90,2.2\n"
COHORT_HELD = "id,height,mass,period\nd,1.70,66,2.0\ne,1.80,95,2.4\n"
COHORT_TOML = """[run]
steps = 50
backend = "mjx"
seed = 0
[swarm]
particles = 2
iterations = 2
[cohort]
file = "patients.csv"
holdout_file = "held.csv"
modes = ["per_patient", "robust"]
robust = "cvar"
alpha = 0.5
[zn]
periods = 3.0
precision = 0.1
"""

# The cohort CLI on however many host devices XLA_FLAGS made, recording the size of every mesh
# the MJX evaluator built (1 where it built none), so that the test sees the batch was split,
# and the cross-device operations compiled into each evaluator's call (its last one's shapes).
SHARDED_COHORT = """
import json, sys
import jax
jax.config.update("jax_compilation_cache_dir", sys.argv[1])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
from exojax import cli
from exojax.engines.mjx import scenarios as scenarios_mjx
from exojax.engines.mjx import sharding
assert jax.device_count() == int(sys.argv[4]), jax.devices()
meshes, batch_mesh = [], sharding.batch_mesh
def recorded(devices=None):
    mesh = batch_mesh(devices)
    meshes.append(1 if mesh is None else mesh.size)
    return mesh
sharding.batch_mesh = recorded
made, make_evaluator = [], scenarios_mjx.make_evaluator
def recording(*args, **kwargs):
    score, last = make_evaluator(*args, **kwargs), {}
    def scored(gains, stream=None):
        last["gains"] = gains
        return score(gains, stream)
    scored.collectives = score.collectives
    made.append((score, last))
    return scored
scenarios_mjx.make_evaluator = recording
assert cli.main(["cohort", "--config", sys.argv[2], "--out", sys.argv[3]]) == 0
collectives = [score.collectives(last["gains"]) for score, last in made]
print(json.dumps([meshes, collectives]))
"""


def _cohort_on(devices: int, folder: pathlib.Path) -> tuple[dict, list, list]:
    """The tiny cohort run by the CLI in a subprocess on `devices` host devices: cohort.json,
    the sizes of the meshes its evaluators split over and the collectives in their calls."""
    env = dict(
        os.environ,
        XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}",
        JAX_PLATFORMS="cpu",
    )
    env.pop(sharding.DISTRIBUTED_ENV, None)
    out = folder / f"on{devices}"
    args = [str(REPO / ".jax_cache"), str(folder / "cohort.toml"), str(out), str(devices)]
    done = subprocess.run(
        [sys.executable, "-c", SHARDED_COHORT, *args],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    meshes, collectives = json.loads(done.stdout.strip().splitlines()[-1])
    return json.loads((out / "cohort.json").read_text()), meshes, collectives


def _numbers(tree, path: str = "") -> dict:
    """Every number in a JSON tree by its path ("per_patient/a/gains/hip/kp": value)."""
    if isinstance(tree, dict):
        return {
            k: v for key, sub in tree.items() for k, v in _numbers(sub, f"{path}/{key}").items()
        }
    if isinstance(tree, int | float) and not isinstance(tree, bool):
        return {path: float(tree)}
    return {}


def test_collectives_are_counted_as_instructions_not_names():
    hlo = """
  %a = f32[4]{0} all-gather(f32[1]{0} %x), dimensions={0}
  %b = pred[] all-reduce(pred[] %y), to_apply=%or, metadata={op_name="all-gather(x)"}
  %c = (f32[1], f32[4]) all-gather-start(f32[1]{0} %z)
  %d = f32[4]{0} add(f32[4]{0} %all-reduce.2, f32[4]{0} %a)
"""
    counts = sharding.collectives(hlo)
    assert counts["all-gather"] == 2 and counts["all-reduce"] == 1
    assert sum(counts.values()) == 3


def test_a_cohort_on_four_devices_ends_as_on_one(tmp_path):
    """The cohort's MJX batch split over 4 host devices gives every patient the gains and ITAE
    it gets on one device: the per-patient tunes, the robust set and the held-out scores."""
    (tmp_path / "patients.csv").write_text(COHORT_PATIENTS)
    (tmp_path / "held.csv").write_text(COHORT_HELD)
    (tmp_path / "cohort.toml").write_text(COHORT_TOML)
    one, one_meshes, _ = _cohort_on(1, tmp_path)
    four, four_meshes, four_collectives = _cohort_on(4, tmp_path)
    # The batch's one evaluator (the iterations' and the final sets') splits over all four,
    # and each device rolls its share out alone: no cross-device operation in its call
    # (jit's own partitioning of the same program holds an all-reduce in the solver's loop).
    assert one_meshes == [1] and four_meshes == [4]
    assert len(four_collectives) == 1
    assert all(count == 0 for ops in four_collectives for count in ops.values()), four_collectives
    assert sorted(one["per_patient"]) == ["a", "b", "c", "d", "default", "e"]
    for key in ("per_patient", "robust", "held_out"):
        expected, got = _numbers(one[key]), _numbers(four[key])
        assert got.keys() == expected.keys() and any("gains" in k for k in expected)
        # float32 sums over other per-device shapes may round apart by a few ulp (1.2e-6 seen
        # in the scenario test above; this cohort came out equal to the bit on one CPU), and a
        # swarm only compares scores far further apart than that; a row scored on the wrong
        # patient, or a padding row kept, would be off by percent.
        np.testing.assert_allclose(
            list(got.values()), list(expected.values()), rtol=1e-5, err_msg=key
        )


def test_warp_stacked_matches_the_c_engine_per_scenario(cohort):
    """On MuJoCo Warp's kernels, whose worlds read a batched model field at world % n, each
    scenario still runs on its own subject (scenario innermost) and matches the C engine."""
    pytest.importorskip("warp")
    score = scenarios.make_evaluator(cohort, "mjx", impl="warp", batch=PARTICLES)
    np.testing.assert_allclose(score(GAINS), scenarios.evaluate(cohort, GAINS), rtol=1e-3)


def test_warps_dof_length_may_differ_only_while_nothing_sleeps():
    """Warp's per-dof length differs between subjects and is read only for sleeping: one program
    takes scenarios that differ in it (scenario 0's is used), unless a model enables sleep."""
    import mujoco  # noqa: PLC0415

    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    class Replaceable:  # MJX's dataclasses' replace
        def replace(self, **changes):
            return dataclasses.replace(self, **changes)

    @dataclasses.dataclass(frozen=True)
    class Impl(Replaceable):
        dof_length: np.ndarray

    @dataclasses.dataclass(frozen=True)
    class Model(Replaceable):
        _impl: Impl

    @dataclasses.dataclass(frozen=True)
    class Device:
        mjx_model: Model

        def _replace(self, **changes):
            return dataclasses.replace(self, **changes)

    xml = "<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>"
    awake, sleeping = (mujoco.MjModel.from_xml_string(xml) for _ in range(2))
    sleeping.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    devices = [Device(Model(Impl(np.array([0.4 + i])))) for i in range(2)]
    aligned = scenarios_mjx._align_static(devices, [awake, awake])
    assert [d.mjx_model._impl.dof_length.tolist() for d in aligned] == [[0.4], [0.4]]
    with pytest.raises(ValueError, match="dof_length"):
        scenarios_mjx._align_static(devices, [awake, sleeping])


def test_worlds_put_from_the_first_equal_their_own_puts():
    """Worlds that differ in model fields are built from the first world's put with their own
    fields, leaf for leaf what a put of each gives; a world that differs in a field the first
    three did not vary is put in full, and is still its own."""
    import jax  # noqa: PLC0415

    from exojax.body import uncertainty  # noqa: PLC0415
    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415
    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    config = cfg.load(pathlib.Path(__file__).parents[1] / "benchmarks/gpu-robust/robust.toml")
    base = cfg.build_task(config)
    _, tasks = uncertainty.worlds_of(base, config.uncertainty, 0, uncertainty.CERTIFY, 6)
    tasks = list(tasks)
    tasks[5].mj_model.geom_margin[0] += 1e-3  # a field no other world varies
    built = scenarios_mjx._put_distinct(tasks, "jax", None)
    assert scenarios_mjx._fields_put(tasks[:3], built[:3]) is not None  # the fast path ran
    for task, device in zip(tasks, built, strict=True):
        own = rollout_mjx.put(task, "jax", None)
        same = jax.tree_util.tree_map(scenarios_mjx._same, device, own)
        assert jax.tree_util.tree_all(same)
    assert not scenarios_mjx._same(built[5].mjx_model.geom_margin, built[0].mjx_model.geom_margin)


def test_warps_data_is_one_axis_to_vmap():
    """MuJoCo Warp's Data is one vmappable value to JAX: its scenario axis is one entry (None
    where no field varies), and a field that varies between scenarios is refused."""
    from mujoco.mjx.warp import types as warp_types  # noqa: PLC0415

    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    fields = [f.name for f in warp_types.DataWarp.fields()]
    shared = warp_types.DataWarp(**dict.fromkeys(fields))
    assert scenarios_mjx.vmap_axes({"data0": {"_impl": shared}, "qref": 0}) == {
        "data0": {"_impl": None},
        "qref": 0,
    }
    varied = warp_types.DataWarp(**{**dict.fromkeys(fields), fields[0]: 0})
    with pytest.raises(ValueError, match="Warp Data differ"):
        scenarios_mjx.vmap_axes({"data0": {"_impl": varied}})
