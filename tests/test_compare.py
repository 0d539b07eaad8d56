"""The comparison (Z-N vs PSO vs APSO) end to end at a tiny size: its report's numbers are the C
engine's re-simulation, the very numbers `python -m exojax evaluate` gives for the same gains."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from exojax import cli
from exojax.core.joints import JOINT_KINDS, JOINT_NAMES
from exojax.experiments import compare, render, report
from exojax.tuning import result as tuning_result

ROOT = pathlib.Path(__file__).resolve().parent.parent
SEEDS = 2


def _config(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(
        "[run]\nsteps = 200\nbackend = 'mujoco'\n[swarm]\nparticles = 4\niterations = 3\n"
    )
    return path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A finished tiny comparison: (config path, out dir, results.json, report.md)."""
    tmp = tmp_path_factory.mktemp("compare")
    config, out = _config(tmp), tmp / "cmp"
    code = compare.main(["--config", str(config), "--out", str(out), "--seeds", str(SEEDS)])
    assert code == 0
    return (
        config,
        out,
        json.loads((out / "results.json").read_text()),
        (out / "report.md").read_text(),
    )


def _one_line_exit_2(capsys, argv):
    code = compare.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_stats_use_the_sample_sd_and_one_value_has_none():
    """sd is the sample standard deviation (ddof 1); a single value (Z-N) has sd 0."""
    assert report.stats([1.0, 3.0])["sd"] == pytest.approx(np.sqrt(2.0))
    assert report.stats([2.5]) == {"mean": 2.5, "sd": 0.0, "min": 2.5, "max": 2.5, "n": 1}


def test_improvement_and_median_seed():
    """Improvement is the fall in % of the base; the median seed is the middle total ITAE."""
    assert report.improvement(0.76, 1.0) == pytest.approx(24.0)
    assert report.improvement(1.2, 1.0) == pytest.approx(-20.0)
    runs = [
        {"seed": s, "metrics": {"itae": {"total": v}}} for s, v in ((0, 3.0), (1, 1.0), (2, 2.0))
    ]
    assert report.median_seed(runs) == 2


def test_results_hold_every_method_seed_and_aggregate(tiny):
    """results.json: Z-N once, PSO and APSO per seed, each with gains and metrics, and the stats."""
    _, out, results, _ = tiny
    assert results["seeds"] == list(range(SEEDS)) and results["verify_backend"] == "mujoco"
    assert [r["seed"] for r in results["methods"]["zn"]] == [None]
    for method in ("pso", "apso"):
        runs = results["methods"][method]
        assert [r["seed"] for r in runs] == list(range(SEEDS))
        for r in runs:
            assert set(r["gains"]) == set(JOINT_KINDS)
            assert (out / r["run_dir"] / "result.json").exists()
        agg = results["summary"]["aggregate"][method]["metrics"]
        for k in JOINT_KINDS:
            values = [r["metrics"]["mean_error_deg"][k] for r in runs]
            assert agg["mean_error_deg"][k]["mean"] == pytest.approx(np.mean(values))
            assert agg["r2"][k]["n"] == SEEDS
    zn_agg = results["summary"]["aggregate"]["zn"]
    assert all(zn_agg["gains"][k][g]["sd"] == 0.0 for k in JOINT_KINDS for g in ("kp", "ki", "kd"))
    impr = results["summary"]["improvement_mean_error_pct"]
    assert set(impr["apso_vs_pso"]) == set(JOINT_KINDS) == set(impr["apso_vs_zn"])
    assert results["median_seed"] in results["seeds"]


def test_numbers_are_those_of_python_m_exojax_evaluate(tiny, tmp_path, capsys):
    """A gain set's metrics in results.json and report.md equal `exojax evaluate`'s for it."""
    config, out, results, report = tiny
    for method, index in (("apso", SEEDS - 1), ("zn", 0)):
        run = results["methods"][method][index]
        code = cli.main(
            [
                "evaluate",
                "--gains",
                str(out / run["gains_file"]),
                "--config",
                str(config),
                "--out",
                str(tmp_path / method),
            ]
        )
        assert code == 0, capsys.readouterr().err
        evaluated = json.loads((tmp_path / method / "metrics.json").read_text())
        for key in (
            "max_error_deg",
            "mean_error_deg",
            "rmse_deg",
            "r2",
            "itae",
            "peak_torque_nm",
            "ankle_point_error_m",
        ):
            assert run["metrics"][key] == evaluated[key], key
    # Z-N is one gain set, so its report cells are its evaluated numbers with sd 0.
    zn = results["methods"]["zn"][0]["metrics"]
    assert f"| hip | mean error (°) | {zn['mean_error_deg']['hip']:.3f} ± 0.000 |" in report
    assert f"| knee | R² | {zn['r2']['knee']:.5f} ± 0.00000 |" in report
    # The tuner's own ITAE (same engine) agrees with the re-simulation.
    assert results["tune_vs_verify_itae_rel"] < 1e-9


def test_report_has_the_papers_tables_and_figures(tiny):
    """report.md holds Table 3, Table 5 (per joint, four metrics, ITAE, torque, ankle point),
    the improvement over PSO and Z-N, and names the median seed; every figure is written."""
    _, out, results, report = tiny
    for heading in (
        "## Table 3",
        "## Table 5",
        "## APSO's improvement in mean error",
        "Wall time",
        f"seed {results['median_seed']}, the seed whose APSO result is the median",
    ):
        assert heading in report
    for k in JOINT_KINDS:
        for label in (
            "Kp",
            "Ki",
            "Kd",
            "max error (°)",
            "mean error (°)",
            "RMSE (°)",
            "R²",
            "ITAE",
            "peak torque (N·m)",
        ):
            assert any(line.startswith(f"| {k} | {label}") for line in report.splitlines()), (
                k,
                label,
            )
    assert "ankle point error (m)" in report and "| Z-N | PSO | APSO |" in report
    for name in ("tracking", "errors", "torques", "convergence", "schedules"):
        assert (out / f"{name}.png").stat().st_size > 20_000, name


def test_report_has_every_methods_margins_flags_and_bounds(tiny):
    """Each swarm run's margins, flags and gains at a bound in results.json are its result.json's;
    Z-N's are its set's margins in the same loop; report.md's table holds their mean ± sd per
    joint kind, the sets flagged and the gains at a bound, per method."""
    from exojax import config as cfg
    from exojax.core import gainset

    config, out, results, text = tiny
    for method in ("pso", "apso"):
        for run in results["methods"][method]:
            kept = json.loads((out / run["run_dir"] / "result.json").read_text())
            for key in ("margins", "margin_flags", "disk_margins", "at_bound"):
                assert json.dumps(run[key]) == json.dumps(kept[key]), (method, key)
    zn = results["methods"]["zn"][0]
    loaded = cfg.load(config)
    expected = tuning_result.stability_margins(
        cfg.build_task(loaded), loaded, gainset.from_table(zn["gains"])
    )
    assert zn["margins"] == json.loads(json.dumps(expected["margins"]))
    assert zn["margin_flags"] == expected["margin_flags"] and "at_bound" not in zn

    found = results["summary"]["margins"]
    lines = text.splitlines()
    assert "## Stability margins" in text and results["margin_floors"]["gain_margin_db"] == 6.0
    for k in JOINT_KINDS:
        for key, label in (
            ("gain_margin_db", "worst gain margin (dB)"),
            ("phase_margin_deg", "worst phase margin (°)"),
        ):
            cells = []
            for method in report.METHODS:
                values = [r["margins"][k][key] for r in results["methods"][method]]
                stat = found[method]["margins"][k][key]
                if None in values:
                    cells.append(None)
                    continue
                assert stat["mean"] == pytest.approx(np.mean(values)), (method, k, key)
                assert stat["min"] == min(values) and stat["infinite"] == 0
                cells.append(report._pm(stat, "{:.1f}"))
            row = next(line for line in lines if line.startswith(f"| {k} | {label} |"))
            for cell in cells:
                assert cell is None or f" {cell} " in row, (row, cell)
    flagged, bound = [], []
    for method in report.METHODS:
        runs = results["methods"][method]
        assert found[method]["flagged"] == sum(bool(r["margin_flags"]) for r in runs)
        flagged.append(f"{found[method]['flagged']}/{len(runs)}")
        if method != "zn":
            gains = sum(len(r["at_bound"]) for r in runs)
            sets = sum(bool(r["at_bound"]) for r in runs)
            bound.append(f"{gains} gains in {sets}/{len(runs)}")
    assert f"| all | sets flagged | {' | '.join(flagged)} |" in lines
    assert f"| all | at a bound of the search box | – | {' | '.join(bound)} |" in lines


def test_margins_summary_counts_flags_bounds_and_infinite_margins():
    """margins_summary: the finite margins' stats, the infinite ones counted apart, a set
    flagged where it has any flag line, at_bound summed over sets; the report's cells say so;
    runs without margins (an older comparison) give no section."""

    def run(seed, gm, pm, flags=(), at_bound=None):
        entry = {
            "seed": seed,
            "margins": {"hip": {"gain_margin_db": gm, "phase_margin_deg": pm}},
            "margin_flags": list(flags),
        }
        return entry if at_bound is None else {**entry, "at_bound": at_bound}

    methods = {
        "zn": [run(None, 12.0, None)],
        "pso": [
            run(0, 5.0, 40.0, ["hip: gain margin 5.0 dB < 6 dB"], []),
            run(1, 9.0, None, [], []),
        ],
        "apso": [run(0, 8.0, 50.0, [], [["hip", "kp"], ["hip", "kd"]]), run(1, 10.0, 60.0, [], [])],
    }
    found = report.margins_summary(methods)
    pso = found["pso"]["margins"]["hip"]
    assert pso["gain_margin_db"]["mean"] == 7.0 and pso["gain_margin_db"]["min"] == 5.0
    assert pso["phase_margin_deg"]["mean"] == 40.0 and pso["phase_margin_deg"]["infinite"] == 1
    assert found["zn"]["margins"]["hip"]["phase_margin_deg"]["mean"] is None
    assert (found["pso"]["flagged"], found["apso"]["flagged"], found["zn"]["flagged"]) == (1, 0, 0)
    assert (found["apso"]["at_bound_sets"], found["apso"]["at_bound_gains"]) == (1, 2)
    assert found["zn"]["at_bound_sets"] is None
    results = {"summary": {"margins": found}, "methods": methods}
    lines = report._margins(results)
    assert "| hip | worst phase margin (°) | ∞ | 40.0 ± 0.0 (and 1 ∞) | 55.0 ± 7.1 |" in lines
    assert "| all | sets flagged | 0/1 | 1/2 | 0/2 |" in lines
    assert "| all | at a bound of the search box | – | 0 gains in 0/2 | 2 gains in 1/2 |" in lines
    assert "- PSO seed 0: hip: gain margin 5.0 dB < 6 dB" in lines
    older = {m: [{"seed": r["seed"]} for r in runs] for m, runs in methods.items()}
    assert report.margins_summary(older) == {}
    assert report._margins({"summary": {}, "methods": older}) == []


def test_a_run_without_kept_margins_gets_them_computed(tiny):
    """A tune's result.json written before margins were kept: the comparison computes them as
    `exojax.tuning.result.finished_result` would have, and at_bound as
    `exojax.tuning.result.at_bound`; kept ones are read."""
    from exojax import config as cfg
    from exojax.core import gainset

    config, out, results, _ = tiny
    run = results["methods"]["apso"][0]
    kept = json.loads((out / run["run_dir"] / "result.json").read_text())
    loaded = cfg.override(cfg.load(config), method="apso", seed=run["seed"])
    task = cfg.build_task(loaded)
    older = {k: v for k, v in kept.items() if k not in ("margins", "margin_flags", "at_bound")}
    computed = compare._checks(loaded, task, older, results["zn"])
    assert json.loads(json.dumps(computed)) == {k: kept[k] for k in computed}
    sentinel = {**kept, "margins": {"hip": "kept"}, "margin_flags": ["kept"], "at_bound": []}
    sentinel["disk_margins"] = {"kept": True}
    found = compare._checks(loaded, task, sentinel, results["zn"])
    assert found["margins"] == {"hip": "kept"} and found["disk_margins"] == {"kept": True}
    # Kept before the disk margins were: those alone computed, the rest read.
    no_disk = {k: v for k, v in sentinel.items() if k != "disk_margins"}
    found = compare._checks(loaded, task, no_disk, results["zn"])
    assert found["margins"] == {"hip": "kept"}
    assert json.dumps(found["disk_margins"]) == json.dumps(computed["disk_margins"])
    assert (
        tuning_result.at_bound(loaded, gainset.from_table(kept["gains"]).values, results["zn"])
        == (kept["at_bound"])
    )


def test_existing_comparison_is_refused_then_resumed(tiny, capsys):
    """An existing comparison is refused without --resume; --resume reads the tunes back."""
    config, out, results, _ = tiny
    line = _one_line_exit_2(capsys, ["--config", str(config), "--out", str(out)])
    assert "--resume" in line
    assert (
        compare.main(
            ["--config", str(config), "--out", str(out), "--seeds", str(SEEDS), "--resume"]
        )
        == 0
    )
    again = json.loads((out / "results.json").read_text())
    assert again["summary"]["mean_error_deg"] == results["summary"]["mean_error_deg"]
    assert "read back" in capsys.readouterr().out


@pytest.mark.parametrize("change", ["[subject]\nheight = 1.9\n", "[exo]\nknee_motor_mass = 2.5\n"])
def test_resume_refuses_a_zn_stage_of_another_model(tiny, tmp_path, capsys, change):
    """--resume with another subject or exoskeleton frame would seed from a Z-N of another
    model: one line naming zn.json, exit 2, and the comparison's files untouched."""
    config, out, _, _ = tiny
    other = tmp_path / "other.toml"
    other.write_text(config.read_text() + change)
    before = (out / "results.json").read_text()
    line = _one_line_exit_2(
        capsys, ["--config", str(other), "--out", str(out), "--seeds", str(SEEDS), "--resume"]
    )
    assert "zn.json" in line and "--force" in line
    assert (out / "results.json").read_text() == before


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--particles", "0"], "--particles"),
        (["--iterations", "x"], "--iterations"),
        (["--seeds", "0"], "--seeds"),
        (["--backend", "gpu"], "--backend"),
    ],
)
def test_bad_sizes_and_backend_end_with_one_line(tmp_path, capsys, extra, needle):
    """Bad sizes or an unknown backend: one line, exit status 2, nothing written."""
    line = _one_line_exit_2(
        capsys, ["--config", str(_config(tmp_path)), "--out", str(tmp_path / "out"), *extra]
    )
    assert needle in line
    assert not (tmp_path / "out").exists()


def test_missing_config_ends_with_one_line(tmp_path, capsys):
    """A missing config file: one line naming it, exit status 2."""
    line = _one_line_exit_2(
        capsys, ["--config", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")]
    )
    assert "nope.toml" in line


def test_render_without_gl_ends_with_one_line(tmp_path):
    """With no usable GL (a bogus MUJOCO_GL), --render stops before tuning: one line, exit 2."""
    env = dict(os.environ, MUJOCO_GL="nonexistent", JAX_PLATFORMS="cpu")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "exojax.experiments.compare",
            "--config",
            str(_config(tmp_path)),
            "--out",
            str(tmp_path / "out"),
            "--render",
        ],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "MUJOCO_GL=nonexistent" in lines[0]
    assert not (tmp_path / "out" / "results.json").exists()


def test_render_replays_the_simulated_motion(tiny, tmp_path):
    """The rendered replay reproduces the C-engine traces (trunk included) and writes the files."""
    try:
        render.run_child(["--probe"])
    except render.RenderError as err:
        pytest.skip(f"no offscreen GL here: {err}")
    config, out, results, _ = tiny
    traces = out / "eval" / f"apso_seed{results['median_seed']}" / "traces.npz"
    info = json.loads(
        render.run_child(["--config", str(config), "--traces", str(traces), "--out", str(tmp_path)])
        .strip()
        .splitlines()[-1]
    )
    assert info["replay_max_joint_gap_rad"] < 1e-9
    assert info["trunk_x_travel_m"] > 0.0  # the trunk slides along the bars
    assert (tmp_path / "filmstrip.png").stat().st_size > 20_000
    assert (tmp_path / "gait.gif").stat().st_size > 20_000


def test_separate_sides_compare_shows_both_sides(tmp_path):
    """With the sides tuned apart, results.json and report.md's tables have a row per joint
    (both sides), Z-N's gains on both sides, and the numbers are the re-simulation's."""
    config = tmp_path / "separate.toml"
    config.write_text(
        "[run]\nsteps = 100\nbackend = 'mujoco'\nsides = 'separate'\n"
        "[swarm]\nparticles = 3\niterations = 2\n"
    )
    out = tmp_path / "cmp"
    assert compare.main(["--config", str(config), "--out", str(out), "--seeds", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    text = (out / "report.md").read_text()
    assert results["sides"] == "separate" and results["summary"]["names"] == list(JOINT_NAMES)
    zn = results["methods"]["zn"][0]
    assert zn["gains"]["hip_l"] == zn["gains"]["hip_r"], "Z-N seeds both sides alike"
    apso = results["methods"]["apso"][0]
    assert set(apso["gains"]) == set(JOINT_NAMES) == set(apso["swarm_best_itae"])
    for joint in JOINT_NAMES:
        assert apso["metrics"]["itae"][joint] == pytest.approx(apso["tune_itae"][joint], rel=1e-9)
        for label in ("Kp", "mean error (°)", "ITAE"):
            assert any(line.startswith(f"| {joint} | {label}") for line in text.splitlines())
    assert "sides separate" in text


def _without(record: dict, *keys) -> dict:
    return {k: v for k, v in record.items() if k not in keys}


def test_batched_tunes_equal_the_tunes_run_one_by_one(tiny, tmp_path):
    """The comparison tunes every method and seed together, yet each run directory's result and
    history are those `exojax.tuning.run` gives that run alone (the seconds aside)."""
    from exojax import config as cfg
    from exojax import tuning

    _, out, results, _ = tiny
    for method in ("pso", "apso"):
        for run in results["methods"][method]:
            path = out / run["run_dir"]
            config = cfg.from_dict(json.loads((path / "config.json").read_text()))
            assert (config.swarm.method, config.run.seed) == (method, run["seed"])
            alone = tuning.run(config, tmp_path / path.name, zn_result=results["zn"])
            batched = json.loads((path / "result.json").read_text())
            assert _without(batched, "wall_s") == _without(
                json.loads(json.dumps(alone)), "wall_s"
            ), path.name
            seconds = ("iteration_s", "host_s", "elapsed_s")
            assert _without(json.loads((path / "history.json").read_text()), *seconds) == (
                _without(json.loads((tmp_path / path.name / "history.json").read_text()), *seconds)
            )
            assert run["gains"] == alone["gains"] and run["tune_itae"] == alone["itae"]
    assert results["wall_s"]["total"] == pytest.approx(
        sum(results["wall_s"][k] for k in ("zn", "tune_batch", "verify"))
    )


def test_killed_batch_resumes_to_the_same_comparison(tiny, tmp_path, monkeypatch):
    """The tunes run in one engine call per iteration; a comparison killed after one iteration
    resumes from the batch's checkpoint and ends with the uninterrupted one's gains."""
    from exojax import config as cfg
    from exojax.engines import scenarios

    config_path, _, results, _ = tiny
    calls = []
    make_evaluator = scenarios.make_evaluator

    def counted(*args, **kwargs):
        score = make_evaluator(*args, **kwargs)
        return lambda gains, stream=None: calls.append(len(gains)) or score(gains, stream)

    monkeypatch.setattr(scenarios, "make_evaluator", counted)
    out = tmp_path / "cmp"
    config = cfg.load(config_path)
    assert compare.compare(config, out, list(range(SEEDS)), stop_after=1) == {}
    assert calls == [2 * SEEDS], "one call scores every method's and seed's particles"
    assert not any((out / "runs").glob("*/result.json"))
    argv = ["--config", str(config_path), "--out", str(out), "--seeds", str(SEEDS), "--resume"]
    assert compare.main(argv) == 0
    iterations = config.swarm.iterations
    assert calls == [2 * SEEDS] * (iterations + 1), "the rest of the iterations, then the finish"
    again = json.loads((out / "results.json").read_text())
    for method in ("pso", "apso"):
        assert [r["gains"] for r in again["methods"][method]] == [
            r["gains"] for r in results["methods"][method]
        ]
    assert json.loads((out / "batch" / "runs.json").read_text())["runs"] == [
        f"{m}_seed{s}" for m in ("pso", "apso") for s in range(SEEDS)
    ]
