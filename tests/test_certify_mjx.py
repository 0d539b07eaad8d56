"""`certify` on MJX: the worlds as one scenario batch, scored as the C engine scores them.

The float32 tests run the same three worlds of the same config (so the second compiles nothing
the first did not: the persistent cache serves it), 150 steps of 2 ms: one MJX program, about half
a minute to compile on two cores; the float64 test compiles one more.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from exojax import config
from exojax.body import uncertainty
from exojax.certify import score as certify_score
from exojax.cli import main
from exojax.engines.mujoco import native

# The worlds of benchmarks/gpu-robust/robust.toml: model fields only, one loop for all.
RANGES = (
    "[uncertainty]\ntrunk_mass = 0.2\nthigh_mass = 0.2\nshank_mass = 0.2\nfoot_mass = 0.2\n"
    "exo_mass = 0.15\nmotor_lag = [0.7, 2.0]\ndamping = [0.7, 1.5]\nfrictionloss = [0.0, 1.0]\n"
    "contact_friction = [0.6, 1.2]\ncontact_timeconst = [0.7, 1.5]\n"
    "support_stiffness = [0.8, 1.2]\nweak_side = 0.3\n"
)
TEXT = "[run]\nsteps = 150\n" + RANGES + "[certify]\nmax_error_deg = 30.0\nmax_saturation = 0.95\n"
WORLDS = 3
# Stiff enough to sit at the torque limits for most samples, so that the saturation compared
# is not 0 against 0; the error still stays inside [control] max_error.
GAINS = {"hip": [4000.0, 0.0, 40.0], "knee": [4000.0, 0.0, 40.0], "ankle": [4000.0, 0.0, 40.0]}
needs_native = pytest.mark.skipif(not native.available(), reason="the native loop (numba)")


@pytest.fixture(scope="module")
def conf(tmp_path_factory):
    path = tmp_path_factory.mktemp("certify-mjx") / "c.toml"
    path.write_text(TEXT)
    return path


def _gains_file(tmp_path):
    table = {k: dict(zip(("kp", "ki", "kd"), v, strict=True)) for k, v in GAINS.items()}
    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"gains": table}))
    return path


def _close(mjx: dict, c: dict, steps: int) -> None:
    """MJX's per-world metrics against the C engine's: ITAE and the max error to 1e-3 relative,
    the same divergence, the saturation within two samples (float32 against float64, with
    contacts, puts a command just at its limit on either side)."""
    np.testing.assert_array_equal(mjx["diverged"], c["diverged"])
    np.testing.assert_allclose(mjx["itae"], c["itae"], rtol=1e-3)
    np.testing.assert_allclose(mjx["max_error_deg"], c["max_error_deg"], rtol=1e-3)
    np.testing.assert_allclose(mjx["saturation"], c["saturation"], atol=2 / steps)


def test_mjx_world_metrics_equal_the_c_engines(conf):
    """Each world's ITAE, max error, divergence and saturation on MJX (reduced inside the scan)
    equal the C engine's recorded traces' on the same worlds."""
    c = config.load(conf)
    task = config.build_task(c)
    _, tasks = uncertainty.worlds_of(task, c.uncertainty, 0, uncertainty.CERTIFY, WORLDS)
    assert len({t.mj_model.body_mass.sum() for t in tasks}) == WORLDS  # three worlds, not one
    gains = np.array(list(GAINS.values()))
    on_c = certify_score.world_metrics(tasks, gains)
    on_mjx, seconds = certify_score.world_metrics_mjx(tasks, gains)
    assert set(seconds) == {"put_s", "compile_s", "run_s"}
    assert (on_c["saturation"] > 0.5).all() and (on_c["saturation"] < 1).all()
    assert not on_c["diverged"].any()
    _close(on_mjx, on_c, task.steps)


@needs_native
def test_certify_in_float64_over_subjects_equals_the_c_engine(tmp_path):
    """`certify --backend mjx --precision float64` with the worlds spread over two subjects of the
    cohort's sampler (their models differ, so each world is put in full): every world's ITAE,
    max error and saturation are the C engine's to 1e-9 (float32 is held to 1e-3 above), with
    the same subjects; Warp's kernels refuse float64."""
    conf = tmp_path / "subjects.toml"
    conf.write_text(TEXT + "subjects = 2\n")
    gains = _gains_file(tmp_path)
    args = ["certify", "--gains", str(gains), "--config", str(conf), "--draws", str(WORLDS)]
    assert main([*args, "--out", str(tmp_path / "c")]) == 0
    assert (
        main([*args, "--out", str(tmp_path / "m"), "--backend", "mjx", "--precision", "float64"])
        == 0
    )
    on_c, on_mjx = (json.loads((tmp_path / d / "certificate.json").read_text()) for d in "cm")
    assert on_mjx["mjx_precision"] == "float64" and len(on_c["subjects"]) == 2
    assert on_mjx["subjects"] == on_c["subjects"]
    for key in ("itae", "max_error_deg", "saturation"):
        np.testing.assert_allclose(
            on_mjx["per_world"][key], on_c["per_world"][key], rtol=1e-9, err_msg=key
        )
    tasks = [config.build_task(config.load(conf))]
    with pytest.raises(ValueError, match="JAX's kernels only"):
        certify_score.world_metrics_mjx(tasks, np.ones((3, 3)), impl="warp", precision="float64")


@needs_native
def test_certify_on_mjx_writes_the_c_engines_files(tmp_path, capsys, conf):
    """`certify --backend mjx` writes the files the C engine's certify writes, with the same
    worlds, pass count and worst worlds (their traces re-simulated on the C engine), and records
    its engine; the default stays the C engine."""
    gains = _gains_file(tmp_path)
    args = ["certify", "--gains", str(gains), "--config", str(conf), "--draws", str(WORLDS)]
    assert main([*args, "--out", str(tmp_path / "c")]) == 0
    assert main([*args, "--out", str(tmp_path / "mjx"), "--backend", "mjx"]) == 0
    out = capsys.readouterr().out
    assert "engine: mjx (asked for)" in out, out
    files = {p.name for p in (tmp_path / "c").iterdir()}
    assert files == {p.name for p in (tmp_path / "mjx").iterdir()}
    assert {"certificate.json", "report.md", "certify.png", "worst-traces.npz"} <= files
    on_c, on_mjx = (
        json.loads((tmp_path / d / "certificate.json").read_text()) for d in "c mjx".split()
    )
    assert (on_c["engine"], on_mjx["engine"]) == ("mujoco", "mjx")
    assert on_mjx["mjx_impl"] == "jax" and on_mjx["device"].startswith("cpu:")
    assert on_mjx["mjx_precision"] == "float32" and "mjx_precision" not in on_c
    assert {"worlds_s", "put_s", "compile_s", "run_s", "metrics_s"} <= set(on_mjx["seconds"])
    per_c, per_mjx = on_c["per_world"], on_mjx["per_world"]
    _close(
        {k: np.array(v) for k, v in per_mjx.items()},
        {k: np.array(v) for k, v in per_c.items()},
        150,
    )
    assert on_mjx["passed"] == on_c["passed"]
    assert on_mjx["per_world_passed"] == on_c["per_world_passed"]
    # The same worst worlds in the same order (failures first, then by max error), one passing.
    assert on_mjx["worst"][0]["world"] == on_c["worst"][0]["world"]
    order = [[w["world"]["index"] for w in c["worst"]] for c in (on_c, on_mjx)]
    assert order[0] == order[1] and sorted(order[0]) == list(range(WORLDS))
    assert 0 < on_c["passed"] < WORLDS
    assert "MJX (jax, cpu:" in (tmp_path / "mjx" / "report.md").read_text()
    assert "the C engine," in (tmp_path / "c" / "report.md").read_text()
    # The worst worlds' traces are the C engine's, whichever engine scored them.
    traces = [np.load(tmp_path / d / "worst-traces.npz") for d in ("c", "mjx")]
    for key in ("world", "q", "ctrl"):
        np.testing.assert_array_equal(traces[1][key], traces[0][key])


def test_certify_refuses_worlds_of_their_own_loop_on_mjx(tmp_path, capsys):
    """Worlds that draw their own delay or noise cannot share one MJX program: --backend mjx
    refuses them in one line before anything is written; auto takes the C engine for them."""
    conf = tmp_path / "loop.toml"
    conf.write_text("[run]\nsteps = 20\n[uncertainty]\ndelay_periods = [0, 2]\n")
    gains = _gains_file(tmp_path)
    argv = ["certify", "--gains", str(gains), "--config", str(conf), "--out", str(tmp_path / "o")]
    code = main([*argv, "--backend", "mjx"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "--backend mujoco" in err and not (tmp_path / "o").exists()
    c = config.load(conf)
    choice = certify_score.choose_engine(c, "auto", 1000, 4000)
    assert choice.backend == "mujoco" and "own loop" in choice.reason


def test_certify_refuses_float64_on_warps_kernels(tmp_path, capsys):
    """--precision float64 is JAX's kernels' alone: on Warp's it is one line and exit 2, before
    anything is written."""
    conf = tmp_path / "warp.toml"
    conf.write_text('[run]\nsteps = 20\nmjx_impl = "warp"\n' + RANGES)
    gains = _gains_file(tmp_path)
    argv = ["certify", "--gains", str(gains), "--config", str(conf), "--out", str(tmp_path / "o")]
    code = main([*argv, "--backend", "mjx", "--precision", "float64"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "JAX's kernels only" in err and not (tmp_path / "o").exists()
