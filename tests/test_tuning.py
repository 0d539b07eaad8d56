"""The tuner end to end at reduced size: outputs in the contract's shape, checkpoint and resume."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from exojax import cli, config
from exojax.control import margins
from exojax.core import gainset
from exojax.core.joints import JOINT_KINDS, JOINT_NAMES
from exojax.engines import choice as engine_choice

ROOT = pathlib.Path(__file__).resolve().parent.parent
QUICK = ROOT / "experiments" / "quick.toml"
PAPER = ROOT / "experiments" / "paper.toml"


def _config(
    tmp_path,
    steps=200,
    particles=6,
    iterations=5,
    backend="mujoco",
    method="apso",
    sides="shared",
    mode="per_joint",
):
    path = tmp_path / f"c_{steps}_{particles}_{iterations}_{backend}_{method}_{sides}_{mode}.toml"
    path.write_text(
        f"[run]\nsteps = {steps}\nbackend = '{backend}'\nsides = '{sides}'\nmode = '{mode}'\n"
        f"[swarm]\nparticles = {particles}\niterations = {iterations}\nmethod = '{method}'\n"
    )
    return path


def _tune(config_path, out, *extra):
    code = cli.main(["tune", "--config", str(config_path), "--out", str(out), *extra])
    assert code == 0
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick") / "run"
    return out, _tune(QUICK, out, "--backend", "mujoco")


def test_result_has_the_contract_shape(quick_run):
    """result.json holds method, backend, device, gains, itae, zn, sizes, seed and wall time."""
    out, result = quick_run
    for key in (
        "method",
        "backend",
        "device",
        "gains",
        "itae",
        "zn",
        "iterations",
        "particles",
        "seed",
        "wall_s",
    ):
        assert key in result
    assert result["backend"] == "mujoco" and result["method"] == "apso"
    assert "sides" not in result, "a shared run keeps the contract's keys"
    assert set(result["gains"]) == set(JOINT_KINDS)
    for kind in JOINT_KINDS:
        assert set(result["gains"][kind]) == {"kp", "ki", "kd"}
        assert {"ku", "tu", "kp", "ki", "kd", "itae"} <= set(result["zn"][kind])
        assert np.isfinite(result["itae"][kind])
    assert result["itae"]["total"] == pytest.approx(sum(result["itae"][k] for k in JOINT_KINDS))


def test_result_holds_the_tuned_sets_margins(quick_run):
    """result.json's margins are those of the tuned set, per joint kind, with their flags."""
    out, result = quick_run
    run_config = config.load(out / "config.json")
    task = config.build_task(run_config)
    gains = gainset.from_table(result["gains"])
    expected = margins.margins(task, gains, run_config.gait.period, zn_config=run_config.zn)
    assert result["margins"] == expected  # the same computation: floats survive JSON exactly
    assert list(result["margins"]) == list(JOINT_KINDS)
    assert result["margin_flags"] == margins.flags(expected)


def test_run_directory_holds_every_output(quick_run):
    """The run directory holds config, zn.json, history, result, the ros2 gains and a figure."""
    out, result = quick_run
    for name in (
        "config.json",
        "zn.json",
        "history.json",
        "result.json",
        "gains.yaml",
        "convergence.png",
    ):
        assert (out / name).is_file(), name
    history = json.loads((out / "history.json").read_text())
    assert len(history["w"]) == result["iterations"]
    for kind in JOINT_KINDS:
        best = history["best"][kind]
        assert len(best) == result["iterations"]
        assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
    ros = yaml.safe_load((out / "gains.yaml").read_text())
    gains = ros["joint_trajectory_controller"]["ros__parameters"]["gains"]
    assert set(gains) == {f"{k}_{s}" for k in JOINT_KINDS for s in ("l", "r")}
    assert gains["knee_r"]["p"] == result["gains"]["knee"]["kp"]
    zn = json.loads((out / "zn.json").read_text())
    assert zn["hip"]["kp"] == result["zn"]["hip"]["kp"]


def test_tuned_gains_rescore_equals_evaluate(quick_run, tmp_path):
    """The ITAE in result.json is that of the final gain set re-simulated by `evaluate`."""
    out, result = quick_run
    assert (
        cli.main(
            [
                "evaluate",
                "--gains",
                str(out / "result.json"),
                "--out",
                str(tmp_path / "ev"),
                "--config",
                str(QUICK),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    for kind in JOINT_KINDS:
        assert report["itae"][kind] == pytest.approx(result["itae"][kind], rel=1e-9)


def test_evaluate_reads_the_runs_config_beside_its_result(quick_run, tmp_path):
    """`evaluate --gains run/result.json` re-simulates on that run's horizon by default."""
    out, result = quick_run
    assert (
        cli.main(["evaluate", "--gains", str(out / "result.json"), "--out", str(tmp_path / "ev")])
        == 0
    )
    report = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert report["steps"] == 200
    assert report["itae"]["hip"] == pytest.approx(result["itae"]["hip"], rel=1e-9)


def test_pso_baseline_runs(tmp_path):
    """The PSO baseline runs through the same driver and records constant coefficients."""
    out = tmp_path / "pso"
    result = _tune(_config(tmp_path, iterations=3, method="pso"), out)
    history = json.loads((out / "history.json").read_text())
    assert result["method"] == "pso"
    assert history["w"] == [1.2] * 3 and history["c1"] == [2.0] * 3


@pytest.mark.parametrize(
    "backend, size",
    [("mujoco", dict(iterations=6)), ("mjx", dict(steps=20, particles=3, iterations=6))],
)
def test_stopped_run_resumes_to_the_same_gains(tmp_path, backend, size):
    """A run stopped after some iterations and resumed ends with an uninterrupted run's gains,
    on the C engine and on MJX (whose loop queues the next iteration ahead of the checkpoint)."""
    from exojax import config, tuning

    cfg = config.load(_config(tmp_path, backend=backend, **size))
    whole = tuning.run(cfg, tmp_path / "whole")
    assert tuning.run(cfg, tmp_path / "part", stop_after=2) == {}
    assert not (tmp_path / "part" / "result.json").exists()
    seen = []
    resumed = tuning.run(cfg, tmp_path / "part", resume=True, progress=lambda k, *_: seen.append(k))
    assert seen == [3, 4, 5, 6], "a resume runs only the iterations the stopped run had left"
    assert resumed["gains"] == whole["gains"]
    assert resumed["itae"] == whole["itae"]
    h1 = json.loads((tmp_path / "whole" / "history.json").read_text())
    h2 = json.loads((tmp_path / "part" / "history.json").read_text())
    for key in ("best", "combined", "w", "c1", "c2"):
        assert h1[key] == h2[key], key


def test_a_run_in_a_noisy_loop_resumes_to_the_same_gains(tmp_path, stop_and_resume):
    """With measurement noise (seeded per iteration, not drawn from a global state), delay and
    encoder counts, a stopped and resumed run ends with an uninterrupted run's gains; its
    result.json names the loop it was tuned in."""
    from exojax import config

    path = _config(tmp_path, steps=100, particles=4, iterations=4)
    path.write_text(
        path.read_text() + "[loop]\ncontrol_every = 2\ndelay_periods = 1\n"
        "encoder_counts = 16384\nnoise_std = 2e-4\nnoise_seed = 5\n"
    )
    whole, resumed, h1, h2 = stop_and_resume(config.load(path), tmp_path)
    assert resumed["gains"] == whole["gains"] and resumed["itae"] == whole["itae"]
    assert h1["best"] == h2["best"] and h1["combined"] == h2["combined"]
    controller = whole["controller"]
    assert controller["loop"]["noise_seed"] == 5 and controller["control_period_s"] == 0.004
    assert controller["physics_step_s"] == 0.002


def test_auto_resume_stays_on_the_engine_the_run_started_on(tmp_path, monkeypatch):
    """A run `auto` put on the C engine resumes there where JAX now sees an accelerator (whose
    figures would pick MJX); naming the other engine is refused with one line."""
    from exojax import config, tuning
    from exojax.runs import run_dir

    cfg = config.load(_config(tmp_path, iterations=3, backend="auto"))
    assert tuning.run(cfg, tmp_path / "run", stop_after=1) == {}
    run_info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run_info == {"backend": "mujoco", "why": "JAX sees no accelerator"}
    monkeypatch.setattr(engine_choice, "accelerator_present", lambda: True)  # as on a GPU machine
    # No figures: auto would take MJX.
    monkeypatch.setattr(engine_choice, "throughput_table", lambda: {})
    with pytest.raises(run_dir.RunError, match="tuned on mujoco"):
        tuning.run(config.override(cfg, backend="mjx"), tmp_path / "run", resume=True)
    result = tuning.run(cfg, tmp_path / "run", resume=True)
    assert result["backend"] == "mujoco" and result["backend_why"] == "the run was started on it"


# A throughput entry where MJX is far slower than the C engine at small batches.
SLOW_MJX = {
    "mjx": [[30, 10.0], [4096, 1000.0]],
    "mjx_compile_s": 1.0,
    "mujoco_thread_steps_per_s": 1e5,
    "mujoco_step_overhead_s": 1e-5,
    "threads": 2,
}


def test_auto_takes_the_engine_the_figures_predict(tmp_path, monkeypatch):
    """With an accelerator and figures where MJX is far slower at this batch, auto takes the C
    engine, and run.json says why with both predictions."""
    from exojax import config, tuning

    monkeypatch.setattr(engine_choice, "accelerator_present", lambda: True)
    monkeypatch.setattr(engine_choice, "device_name", lambda backend: "gpu:Card")
    monkeypatch.setattr(engine_choice, "throughput_table", lambda: {"gpu:Card": SLOW_MJX})
    cfg = config.load(_config(tmp_path, iterations=2, backend="auto"))
    assert tuning.run(cfg, tmp_path / "run", stop_after=0) == {}
    run_info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run_info["backend"] == "mujoco"
    assert run_info["predicted_s"]["mujoco"] < run_info["predicted_s"]["mjx"]
    assert "7 rollouts x 2 calls" in run_info["why"]


def test_auto_counts_every_run_of_a_batch(tmp_path, monkeypatch):
    """Runs iterated together are one engine call of all their rollouts: auto sizes the batch by
    all of them (7 rollouts a run here), so many runs can take the engine one run would not."""
    from exojax import config

    monkeypatch.setattr(engine_choice, "accelerator_present", lambda: True)
    monkeypatch.setattr(engine_choice, "device_name", lambda backend: "gpu:Card")
    monkeypatch.setattr(engine_choice, "throughput_table", lambda: {"gpu:Card": SLOW_MJX})
    cfg = config.load(_config(tmp_path, iterations=2, backend="auto"))
    assert "7 rollouts x 2 calls" in engine_choice.choose_backend(cfg, 20).reason
    assert "42 rollouts x 2 calls" in engine_choice.choose_backend(cfg, 20, runs=6).reason


def test_auto_never_predicts_one_mjx_implementation_from_the_others_figures(tmp_path, monkeypatch):
    """One implementation's figures never stand in for the other's: with `mjx_impl = "warp"` auto
    looks for the warp one's own (an entry named "device (warp)") and says so where there are
    none."""
    from exojax import config

    monkeypatch.setattr(engine_choice, "accelerator_present", lambda: True)
    monkeypatch.setattr(engine_choice, "device_name", lambda backend: "gpu:Card")
    cfg = config.override(
        config.load(_config(tmp_path, iterations=2, backend="auto")), mjx_impl="warp"
    )
    monkeypatch.setattr(engine_choice, "throughput_table", lambda: {"gpu:Card": SLOW_MJX})
    choice = engine_choice.choose_backend(cfg, 20)
    assert (
        choice.backend == "mjx"
        and choice.reason == "no throughput figures for gpu:Card (warp); taking MJX"
    )
    monkeypatch.setattr(engine_choice, "throughput_table", lambda: {"gpu:Card (warp)": SLOW_MJX})
    assert engine_choice.choose_backend(cfg, 20).backend == "mujoco"
    jax_cfg = config.override(cfg, mjx_impl="jax")  # and the JAX one never reads the warp figures
    assert (
        engine_choice.choose_backend(jax_cfg, 20).reason
        == "no throughput figures for gpu:Card; taking MJX"
    )


def test_auto_takes_the_c_engine_for_the_paper_tune_on_an_h100_with_warp(monkeypatch):
    """By the packaged H100 figures (MJX on Warp's kernels: 82 k steps/s at 31 simulations, the C
    engine's native loop 2.3 M on 16 threads), the paper's 31 rollouts x 150 calls finish first
    on the C engine, as the tunes measured on that kind of machine did (35 s against 237 s; the
    prediction counts the rollouts' physics only)."""
    from exojax import config

    monkeypatch.setattr(engine_choice, "accelerator_present", lambda: True)
    monkeypatch.setattr(engine_choice, "device_name", lambda backend: "gpu:NVIDIA H100 80GB HBM3")
    monkeypatch.setattr(engine_choice.os, "cpu_count", lambda: 16)
    paper = config.override(config.load(PAPER), backend="auto", mjx_impl="warp")
    choice = engine_choice.choose_backend(paper, 4000)
    assert choice.backend == "mujoco" and "figures of" not in choice.reason
    assert 5 < choice.predicted_s["mujoco"] < 30 < 200 < choice.predicted_s["mjx"] < 400


def test_unreadable_run_files_give_one_line(tmp_path, capsys):
    """A corrupt config.json to resume, or an --out under a file, ends with one line and exit 2."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{broken")
    assert cli.main(["tune", "--out", str(run), "--resume"]) == 2
    for wrong_shape in ("[1]", "{}"):  # valid JSON, not a configuration
        (run / "config.json").write_text(wrong_shape)
        assert cli.main(["tune", "--config", str(QUICK), "--out", str(run), "--resume"]) == 2
    (tmp_path / "afile").write_text("x")
    assert cli.main(["tune", "--config", str(QUICK), "--out", str(tmp_path / "afile" / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("exojax: error:") for line in err), err


def test_kill_9_then_resume_equals_uninterrupted(tmp_path):
    """kill -9 in the middle of a run, --resume, and the gains equal an uninterrupted run's."""
    cfg_path = _config(tmp_path, steps=300, particles=8, iterations=40)
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    argv = [sys.executable, "-m", "exojax", "tune", "--config", str(cfg_path), "--out"]
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [*argv, str(killed)],
        env=env,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    checkpoints = killed / "checkpoints"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        steps = [int(p.name) for p in checkpoints.glob("*") if p.name.isdigit()]
        if steps and max(steps) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "result.json").exists(), "the run finished before it could be killed"
    resumed = subprocess.run(
        [*argv, str(killed), "--resume"],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert resumed.returncode == 0, resumed.stderr
    whole = tmp_path / "whole"
    subprocess.run(
        [*argv, str(whole)], env=env, cwd=ROOT, check=True, capture_output=True, timeout=300
    )
    r1 = json.loads((killed / "result.json").read_text())
    r2 = json.loads((whole / "result.json").read_text())
    assert r1["gains"] == r2["gains"]
    assert r1["itae"] == r2["itae"]


def test_mjx_backend_end_to_end_compiles_its_iteration_once(tmp_path):
    """The tuner runs on the MJX backend at a tiny size, and the rollout program is compiled
    once for the whole run, final re-scores included (one evaluator of one width): a host array
    passed where a device one was, or a second width, would compile it again."""
    import logging

    import jax

    compiled = []

    class Compiles(logging.Handler):
        def emit(self, record):
            if record.getMessage().startswith("Compiling jit(rollout)"):
                compiled.append(record.getMessage())

    handler = Compiles()
    logging.getLogger("jax").addHandler(handler)
    out = tmp_path / "mjx"
    try:
        with jax.log_compiles(True):
            result = _tune(
                _config(tmp_path, steps=60, particles=4, iterations=3, backend="mjx"), out
            )
    finally:
        logging.getLogger("jax").removeHandler(handler)
    assert len(compiled) == 1, compiled
    assert result["backend"] == "mjx"
    assert all(np.isfinite(result["itae"][k]) for k in JOINT_KINDS)
    history = json.loads((out / "history.json").read_text())
    assert len(history["best"]["hip"]) == 3


def test_cooperative_mode_runs_end_to_end(tmp_path):
    """Cooperative swarms (each particle scored beside the other joints' bests) tune end to end,
    with three rollouts per particle and bests that never worsen."""
    cfg_path = _config(tmp_path, iterations=4, mode="cooperative")
    out = tmp_path / "coop"
    result = _tune(cfg_path, out)
    assert result["mode"] == "cooperative"
    history = json.loads((out / "history.json").read_text())
    for kind in JOINT_KINDS:
        best = history["best"][kind]
        assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
        assert np.isfinite(result["itae"][kind])


@pytest.fixture(scope="module")
def separate_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("separate")
    out = tmp / "run"
    return out, _tune(_config(tmp, particles=4, iterations=3, sides="separate"), out)


def test_separate_sides_tune_six_joints_apart(separate_run):
    """With sides "separate", six swarms tune the joints apart: result.json, history and
    gains.yaml hold both sides; Z-N stays per kind, its ITAE the sum of its two sides."""
    out, result = separate_run
    assert result["sides"] == "separate"
    assert list(result["gains"]) == list(JOINT_NAMES)
    assert list(result["itae"]) == [*JOINT_NAMES, "total"]
    assert result["itae"]["total"] == pytest.approx(sum(result["itae"][j] for j in JOINT_NAMES))
    assert result["gains"]["hip_l"] != result["gains"]["hip_r"], "the sides were tuned apart"
    assert list(result["margins"]) == list(JOINT_NAMES)
    for kind in JOINT_KINDS:
        sides = result["zn_itae"][f"{kind}_l"] + result["zn_itae"][f"{kind}_r"]
        assert result["zn"][kind]["itae"] == pytest.approx(sides)
    history = json.loads((out / "history.json").read_text())
    assert list(history["best"]) == list(JOINT_NAMES)
    for best in history["best"].values():
        assert all(b2 <= b1 for b1, b2 in zip(best, best[1:], strict=False))
    ros = yaml.safe_load((out / "gains.yaml").read_text())
    assert ros["exojax_tuning"]["ros__parameters"]["sides"] == "separate"
    pid = ros["pid_controller"]["ros__parameters"]["gains"]
    assert pid["knee_r"]["p"] == result["gains"]["knee_r"]["kp"]
    assert pid["knee_l"]["p"] == result["gains"]["knee_l"]["kp"]


@pytest.mark.parametrize("gains_file", ["result.json", "gains.yaml"])
def test_separate_result_and_gains_yaml_evaluate_per_joint(separate_run, tmp_path, gains_file):
    """`evaluate --gains` on a separate run's result.json or gains.yaml re-simulates the six
    joints' gains and reproduces the run's ITAE per joint."""
    out, result = separate_run
    ev = tmp_path / "ev"
    assert cli.main(["evaluate", "--gains", str(out / gains_file), "--out", str(ev)]) == 0
    report = json.loads((ev / "metrics.json").read_text())
    assert report["sides"] == "separate" and report["gains"] == result["gains"]
    for joint in (*JOINT_NAMES, "total"):
        assert report["itae"][joint] == pytest.approx(result["itae"][joint], rel=1e-9)


@pytest.mark.parametrize("mode", ["per_joint", "cooperative", "joint"])
def test_separate_sides_resume_to_the_same_gains(separate_run, tmp_path, mode, stop_and_resume):
    """With the sides apart (six swarms, or one over 18 gains), a stopped and resumed run ends
    with an uninterrupted run's gains and history."""
    from exojax import config

    cfg = config.load(
        _config(tmp_path, steps=100, particles=3, iterations=4, sides="separate", mode=mode)
    )
    # The default model's Z-N stage, as the separate run computed it: shared to save time.
    zn_result = json.loads((separate_run[0] / "zn.json").read_text())
    whole, resumed, h1, h2 = stop_and_resume(cfg, tmp_path, zn_result=zn_result)
    assert list(whole["gains"]) == list(JOINT_NAMES)
    assert resumed["gains"] == whole["gains"] and resumed["itae"] == whole["itae"]
    names = ["total"] if mode == "joint" else list(JOINT_NAMES)
    assert list(h1["best"]) == names
    for key in ("best", "combined", "w", "c1", "c2"):
        assert h1[key] == h2[key], key


def test_a_run_started_before_sides_existed_resumes(tmp_path):
    """A config.json written before `run.sides` existed (no such key) resumes as the shared run
    it was, instead of being refused as another configuration."""
    from exojax import config, tuning

    cfg = config.load(_config(tmp_path, steps=100, particles=3, iterations=2))
    assert tuning.run(cfg, tmp_path / "run", stop_after=1) == {}
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    del stored["run"]["sides"]
    (tmp_path / "run" / "config.json").write_text(json.dumps(stored))
    result = tuning.run(cfg, tmp_path / "run", resume=True)
    assert set(result["gains"]) == set(JOINT_KINDS)


@pytest.mark.parametrize("method", ["spso", "cmaes"])
def test_spso_and_cmaes_tune_and_resume_with_restarts(tmp_path, method):
    """SPSO and CMA-ES tune through the same driver with 2 restarts (result keys present), and a
    run stopped after one iteration resumes to an uninterrupted run's gains (CMA-ES's state,
    evosax's inside, is restored as the type it was saved as)."""
    from exojax import config, tuning

    path = _config(tmp_path, steps=100, particles=4, iterations=3, method=method)
    cfg = config.override(config.load(path), restarts=2)
    whole = tuning.run(cfg, tmp_path / "whole")
    for key in ("restarts", "search_box", "at_bound", "above_zn", "gains", "itae"):
        assert key in whole, key
    assert whole["method"] == method and whole["restarts"] == 2
    assert whole["search_box"]["space"] == "log"
    assert tuning.run(cfg, tmp_path / "part", stop_after=1) == {}
    resumed = tuning.run(cfg, tmp_path / "part", resume=True)
    assert resumed["gains"] == whole["gains"]
    assert resumed["itae"] == whole["itae"]
    history = json.loads((tmp_path / "whole" / "history.json").read_text())
    assert len(history["best"]["hip"]) == 3
