"""The benchmark's contract at a tiny size: results.json's rows and card, the crossover, one line
and exit status 2 for bad input."""

import json

import pytest

from exojax.engines.mujoco import native
from exojax.experiments import bench


def test_tiny_benchmark_writes_the_results_contract(tmp_path):
    out = tmp_path / "bench"
    # 3 and 1024 C-engine simulations: with the native loop a step of 64 costs little more than
    # one of 3 on two cores, so timing noise could hide the growth the crossover is fitted from.
    argv = ["--out", str(out), "--batches", "3", "--cpu-batches", "3", "1024", "--steps", "20"]
    assert bench.main([*argv, "--repeats", "1", "--no-tune", "--option", "iterations=2"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["card"] == results["rows"][0]["device"] and results["card"].startswith("cpu")
    assert [(r["backend"], r["batch"]) for r in results["rows"]] == [
        ("mjx", 3),
        ("mujoco", 3),
        ("mujoco_open_loop", 3),
        ("mujoco", 1024),
        ("mujoco_open_loop", 1024),
    ]
    for row in results["rows"]:
        assert row["steps"] == 20 and row["steps_per_s"] > 0
    for c_row, floor in zip(results["rows"][1::2], results["rows"][2::2], strict=True):
        # The ratio of the two rows measured side by side, exojax's over the floor.
        ratio = c_row["steps_per_s"] / floor["steps_per_s"]
        assert c_row["open_loop_ratio"] == pytest.approx(ratio)
        assert c_row["native_loop"] == native.available()  # the loop the row timed
    mjx = results["rows"][0]
    assert mjx["first_call_s"] >= mjx["wall_s"] and mjx["finite_fraction"] == 1.0
    assert results["throughput_model_options"] == ["iterations=2"]
    assert results["mjx_impl"] == "jax" and results["rows"][0]["mjx_impl"] == "jax"
    # Both engines measured, so the crossover is given (its value means little at 20 steps).
    assert 1 <= results["crossover_batch"] <= 65536
    assert (out / "throughput.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--batches", "0"], "at least 1"),
        (["--repeats", "x"], "--repeats"),
        (["--option", "bogus=1"], "bogus"),
        (["--option", "iterations=x"], "iterations"),
        (["--option", "iterations=0"], "at least 1"),
        (["--option", "timestep=0.001"], "timestep"),
        (["--tune-config", "/nonexistent.toml"], "nonexistent"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, extra, needle):
    assert bench.main(["--out", str(tmp_path / "b"), *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("exojax bench: error:") and needle in err[0], err
    assert not (tmp_path / "b" / "results.json").exists()


def test_parity_command_writes_its_figures_and_refuses_bad_sizes(tmp_path, capsys):
    from exojax.experiments import parity

    out = tmp_path / "parity.json"
    assert parity.main(["--steps", "20", "--particles", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["steps"] == 20 and len(report["itae_mjx"]) == 2
    assert report["max_relative_itae_difference"] < 1e-3
    capsys.readouterr()
    assert parity.main(["--particles", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--particles" in err[0], err
    assert parity.main(["--option", "iterations=0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "iterations" in err[0], err
    assert json.loads(out.read_text()) == report  # the refused run left the figures alone


def test_tune_timing_records_the_parts_of_a_shortened_tune(tmp_path):
    """--tune-iterations times a tune shorter than its config's; the record splits Z-N and set-up,
    the first (compiling) iteration and the steady ones."""
    config = tmp_path / "tiny.toml"
    config.write_text("[run]\nsteps = 20\n[swarm]\nparticles = 3\niterations = 50\n")
    out = tmp_path / "bench"
    argv = ["--out", str(out), "--batches", "--cpu-batches", "--tune-backends", "mujoco"]
    assert bench.main([*argv, "--tune-config", str(config), "--tune-iterations", "3"]) == 0
    tune = json.loads((out / "results.json").read_text())["tune"]["mujoco"]
    assert tune["iterations"] == 3
    assert tune["before_first_iteration_s"] > 0 and tune["iteration_median_s"] > 0
    assert tune["wall_s"] >= tune["before_first_iteration_s"] + tune["first_iteration_s"]


HLO = """HloModule jit_f, entry_computation_layout={(f32[3]{0})->f32[3]{0}}

%fused_computation (param_0: f32[3]) -> f32[3] {
  %param_0 = f32[3]{0} parameter(0)
  %multiply = f32[3]{0} multiply(%param_0, %param_0), metadata={op_name="x"}
  ROOT %add = f32[3]{0} add(%multiply, %multiply)
}

%body (arg_tuple: (s32[], /*index=1*/f32[3])) -> (s32[], f32[3]) {
  %arg_tuple = (s32[], f32[3]{0}) parameter(0)
  %gte = f32[3]{0} get-tuple-element(%arg_tuple), index=1
  %fusion = f32[3]{0} fusion(%gte), kind=kLoop, calls=%fused_computation
  ROOT %t = (s32[], f32[3]{0}) tuple(%gte, %fusion)
}

%cond (arg: (s32[], f32[3])) -> pred[] {
  %arg = (s32[], f32[3]{0}) parameter(0)
  ROOT %lt = pred[] compare(%arg, %arg), direction=LT
}

%region_sum (a: f32[], b: f32[]) -> f32[] {
  %a = f32[] parameter(0)
  %b = f32[] parameter(1)
  ROOT %sum = f32[] add(%a, %b)
}

%branch_0 (p: f32[3]) -> f32[3] {
  %p = f32[3]{0} parameter(0)
  ROOT %neg = f32[3]{0} negate(%p)
}

ENTRY %main (x: f32[3]) -> f32[3] {
  %x = f32[3]{0} parameter(0)
  %dot = f32[3]{0} dot(%x, %x), lhs_contracting_dims={}
  %wide = WIDE while(%x), condition=%cond, body=%body
  %r = f32[] reduce(%x, %x), dimensions={0}, to_apply=%region_sum
  %c = f32[3]{0} conditional(%r, %x), branch_computations={%branch_0, %branch_0}
  ROOT %copy = f32[3]{0} copy(%dot)
}
""".replace("WIDE", "(s32[], f32[3]{0}, f32[3]{0}, f32[3]{0}, f32[3]{0}, /*index=5*/f32[3]{0})")


def test_step_cost_counts_what_runs_outside_fusions():
    """What ENTRY reaches through loops and branches counts; fusion bodies and reducers are one
    instruction of their caller; renames and bundles are free; a wide tuple type's index
    comments do not hide its instruction."""
    from exojax.experiments import step_cost

    assert step_cost.hlo_counts(HLO) == {
        "fusion": 1,
        "dot": 1,
        "while": 1,
        "compare": 1,
        "reduce": 1,
        "conditional": 1,
        "negate": 1,
        "copy": 1,
    }


def test_step_cost_counts_by_loop_depth():
    """The loop's body and condition run once a trip (depth 1); the rest once a call."""
    from exojax.experiments import step_cost

    assert step_cost.hlo_counts_by_loop_depth(HLO) == {0: 6, 1: 2}


def test_step_cost_counts_primitives_inside_loops():
    import jax
    import jax.numpy as jnp

    from exojax.experiments import step_cost

    def f(x):
        return jax.lax.while_loop(lambda c: c[0] < 3, lambda c: (c[0] + 1, c[1] * 2.0), (0, x))

    counts = step_cost.jaxpr_counts(jax.make_jaxpr(f)(jnp.ones(3)).jaxpr)
    assert counts["while"] == 1 and counts["mul"] == 1 and counts["lt"] == 1


def test_cohort_rows_time_own_models_beside_one_shared_model(tmp_path):
    """--cohort adds, per patient count, the patients' own models and one shared model, timed
    at the same batch, with the shared-over-own ratio (the C engine at a tiny size)."""
    out = tmp_path / "bench"
    argv = ["--out", str(out), "--batches", "--cpu-batches", "--steps", "20", "--no-tune"]
    cohort = ["--cohort", "--cohort-patients", "3", "--cohort-particles", "2"]
    assert bench.main([*argv, *cohort, "--cohort-backends", "mujoco", "--repeats", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["rows"] == []
    rows = results["cohort"]
    assert [(r["backend"], r["models"], r["patients"], r["batch"]) for r in rows] == [
        ("mujoco", "per_scenario", 3, 6),
        ("mujoco", "shared", 3, 6),
    ]
    for row in rows:
        assert row["steps"] == 20 and row["s_per_iteration"] > 0 and row["finite_fraction"] == 1
        assert row["devices"] == 1 and "collectives" not in row
    assert rows[0]["throughput_vs_shared"] == pytest.approx(
        rows[1]["s_per_iteration"] / rows[0]["s_per_iteration"]
    )


def test_more_cohort_devices_than_jax_sees_is_one_line(tmp_path, capsys):
    argv = ["--out", str(tmp_path / "b"), "--batches", "--cpu-batches", "--no-tune", "--cohort"]
    more = ["--cohort-patients", "2", "--cohort-backends", "mjx", "--cohort-devices", "1", "64"]
    assert bench.main([*argv, *more, "--steps", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cohort-devices 64" in err[0], err


def test_cohort_patients_span_the_fit_range():
    """The sampled patients differ and stay within the stated heights, masses and periods."""
    tasks = bench.cohort_tasks(8, steps=10)
    masses = [t.mj_model.body_mass.sum() for t in tasks]
    assert len(set(masses)) == 8 and all(t.steps == 10 for t in tasks)
    assert len({t.qref[5].tobytes() for t in tasks}) == 8  # their own gait periods
