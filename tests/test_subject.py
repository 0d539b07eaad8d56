"""The patient travels with the gains: every result.json, gains.yaml and metrics.json names the
subject in one "subject" block, and `exojax evaluate` (and `exojax.evaluate`) simulates the
subject the gains were tuned for, refusing a contradiction in one line."""

import json
import pathlib

import numpy as np
import pytest
import yaml

from exojax import api, cli, evaluation
from exojax import config as cfg
from exojax.core.gainset import GainsError
from exojax.runs import gains_files, run_dir

ROOT = pathlib.Path(__file__).resolve().parent.parent
LEGS = ROOT / "tests" / "models" / "hanging_legs.toml"
BLOCK_KEYS = {"height", "mass", "period", "sides", "model"}
GAINS = {
    "gains": {
        "hip": {"kp": 150.0, "ki": 5.0, "kd": 8.0},
        "knee": {"kp": 120.0, "ki": 4.0, "kd": 6.0},
        "ankle": {"kp": 60.0, "ki": 2.0, "kd": 3.0},
    }
}
PATIENTS = "id,height,mass,period\na,1.62,58,1.8\nb,1.86,90,2.2\n"

# Each subject's Z-N computed once for the module (conftest.zn_once).
pytestmark = pytest.mark.usefixtures("zn_once")


def _one_line_exit_2(capsys, argv):
    code = cli.main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """A tiny cohort (two training patients, one held out) with per-patient tunes and the robust
    set, at test size on the C engine: (its directory, cohort.json)."""
    folder = tmp_path_factory.mktemp("subject_cohort")
    (folder / "patients.csv").write_text(PATIENTS)
    (folder / "held.csv").write_text("id,height,mass\nd,1.70,66\n")
    (folder / "cohort.toml").write_text(
        "[run]\nsteps = 100\nbackend = 'mujoco'\n[swarm]\nparticles = 3\niterations = 2\n"
        "[cohort]\nfile = 'patients.csv'\nholdout_file = 'held.csv'\n"
        "modes = ['per_patient', 'robust']\n"
    )
    out = folder / "out"
    assert cli.main(["cohort", "--config", str(folder / "cohort.toml"), "--out", str(out)]) == 0
    return out, json.loads((out / "cohort.json").read_text())


@pytest.fixture(scope="module")
def tune(tmp_path_factory):
    """A tiny tune of the default subject: its run directory."""
    folder = tmp_path_factory.mktemp("subject_tune")
    short = folder / "short.toml"
    short.write_text(
        "[run]\nsteps = 30\nbackend = 'mujoco'\n[swarm]\nparticles = 2\niterations = 1\n"
    )
    run = folder / "run"
    assert cli.main(["tune", "--config", str(short), "--out", str(run)]) == 0
    return run


def _exojax_keys(path: pathlib.Path) -> dict:
    """gains.yaml's exojax keys: the exojax_tuning node's parameters."""
    return yaml.safe_load(path.read_text())["exojax_tuning"]["ros__parameters"]


def _patient_config(out: pathlib.Path, pid: str) -> cfg.Config:
    """The config a cohort tuned patient `pid` in: the cohort's, with its subject and period."""
    from exojax.cohort import pipeline

    return pipeline.plan(cfg.load(out / "config.json")).configs[pid]


@pytest.mark.parametrize("name", ["result.json", "gains.yaml"])
def test_a_cohort_patients_gains_are_simulated_for_that_patient(cohort, tmp_path, capsys, name):
    """The wrong-patient probe: p's gains evaluated with the cohort's config.json simulate p (its
    height, mass and period), as p's own re-simulation does, and metrics.json names p."""
    out, result = cohort
    gains = out / "patients" / "a" / name
    ev = tmp_path / "ev"
    argv = ["evaluate", "--gains", str(gains), "--config", str(out / "config.json")]
    assert cli.main([*argv, "--out", str(ev), "--backend", "mujoco"]) in (0, 1)
    said = capsys.readouterr().out.splitlines()[0]
    assert said == f"height 1.62 m, mass 58 kg, period 1.8 s from {gains}", said
    report = json.loads((ev / "metrics.json").read_text())
    own, _ = evaluation.simulate(_patient_config(out, "a"), gains_files.load(gains))
    assert report["itae"] == json.loads(json.dumps(own["itae"]))
    assert report["itae"]["total"] == pytest.approx(result["per_patient"]["a"]["itae"]["total"])
    subject = report["subject"]
    assert (subject["height"], subject["mass"], subject["period"]) == (1.62, 58.0, 1.8)
    assert subject["model"] == "built-in" and subject["sides"] == "shared"
    assert report["subject_from"] == "gains"
    assert report["gains_subject"]["height"] == 1.62
    # The Python API decides the same way, through the same function.
    metrics = api.evaluate(gains, out / "config.json")
    assert metrics.itae == report["itae"] and metrics.data["subject"] == subject


def test_a_contradiction_is_refused_in_one_line(cohort, tmp_path, capsys):
    """A flag or a config that names another subject than the gains were tuned for is one line,
    exit 2, naming both values and --subject-from, before anything is written."""
    out, _ = cohort
    gains = out / "patients" / "a" / "result.json"
    ev = tmp_path / "ev"
    base = ["evaluate", "--gains", str(gains), "--config", str(out / "config.json")]
    line = _one_line_exit_2(capsys, [*base, "--out", str(ev), "--mass", "90"])
    assert "mass 58 kg" in line and "--mass 90 kg" in line and "--subject-from" in line, line
    assert not ev.exists()
    other = tmp_path / "other.toml"
    other.write_text("[subject]\nheight = 1.9\nmass = 95\n[gait]\nperiod = 2.4\n")
    argv = ["evaluate", "--gains", str(gains), "--config", str(other), "--out", str(ev)]
    line = _one_line_exit_2(capsys, argv)
    assert "the config's height 1.9 m" in line and "period 2.4 s" in line, line
    assert "height 1.62 m" in line and "--subject-from config" in line, line
    assert not ev.exists()
    # --subject-from gains takes the gains' subject over a config's, but not over a flag.
    assert cli.main([*argv, "--subject-from", "gains", "--backend", "mujoco"]) in (0, 1)
    assert json.loads((ev / "metrics.json").read_text())["subject"]["mass"] == 58.0
    capsys.readouterr()
    argv = [*base, "--out", str(tmp_path / "ev2"), "--subject-from", "gains", "--period", "2"]
    assert "--period 2 s" in _one_line_exit_2(capsys, argv)
    with pytest.raises(GainsError, match="--subject-from"):
        api.evaluate(gains, other)


def test_subject_from_config_is_accepted_and_recorded(cohort, tmp_path, capsys):
    """--subject-from config simulates the config's subject and the flags' deliberately: one
    line on stderr says so, and metrics.json records it beside what the gains were tuned for."""
    out, _ = cohort
    gains = out / "patients" / "a" / "result.json"
    ev = tmp_path / "ev"
    argv = ["evaluate", "--gains", str(gains), "--config", str(out / "config.json")]
    argv += ["--out", str(ev), "--subject-from", "config", "--mass", "80"]
    assert cli.main(argv) in (0, 1)
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(err) == 1 and "--subject-from config" in err[0], err
    assert "mass 80 kg" in err[0] and "mass 58 kg" in err[0], err
    report = json.loads((ev / "metrics.json").read_text())
    assert (report["subject"]["height"], report["subject"]["mass"]) == (1.755, 80.0)
    assert report["subject_from"] == "config"
    assert report["gains_subject"]["mass"] == 58.0
    metrics = api.evaluate(gains, out / "config.json", subject_from="config", mass=80.0)
    assert metrics.itae == report["itae"]


def test_every_output_of_a_cohort_holds_the_subject_block(cohort):
    """Each patient's result.json and gains.yaml (its exojax_tuning node) name the patient; the
    robust set names the patients it was tuned over."""
    out, result = cohort
    for patient in result["patients"]:
        if patient["id"] not in result["per_patient"]:
            continue
        folder = out / "patients" / patient["id"]
        block = json.loads((folder / "result.json").read_text())["subject"]
        assert set(block) == BLOCK_KEYS
        expected = (patient["height"], patient["mass"], patient["period"], "built-in")
        assert (block["height"], block["mass"], block["period"], block["model"]) == expected
        from_yaml = _exojax_keys(folder / "gains.yaml")["subject"]
        assert from_yaml == block
        assert gains_files.load_made_for(folder / "gains.yaml")["mass"] == patient["mass"]
    robust = result["robust"]["subject"]
    assert robust["patients"] == ["a", "b"] and robust["height"] is None
    assert BLOCK_KEYS <= set(robust)


def test_every_output_of_a_tune_holds_the_subject_block(tune, tmp_path, capsys):
    """A tune's result.json, gains.yaml and the metrics.json of its evaluation name the subject;
    evaluating the result with its own config.json changes nothing."""
    result = json.loads((tune / "result.json").read_text())
    block = {"height": 1.755, "mass": 74.2, "period": 2.0, "sides": "shared", "model": "built-in"}
    assert result["subject"] == block
    assert _exojax_keys(tune / "gains.yaml")["subject"] == block
    ev = tmp_path / "ev"
    assert cli.main(["evaluate", "--gains", str(tune / "result.json"), "--out", str(ev)]) in (0, 1)
    assert capsys.readouterr().out.startswith("ITAE ")
    report = json.loads((ev / "metrics.json").read_text())
    assert report["subject"] == block and report["gains_subject"] == block
    # metrics.json read as a gains file keeps the subject its gains were tuned for.
    assert gains_files.load_made_for(ev / "metrics.json") == block


def test_gains_without_a_subject_behave_as_before(tmp_path, capsys):
    """Hand-written gains record no subject: the config's (and the flags') is simulated, as
    before; --subject-from gains is refused for them."""
    gains = tmp_path / "g.json"
    gains.write_text(json.dumps(GAINS))
    short = tmp_path / "short.toml"
    short.write_text("[run]\nsteps = 30\n")
    ev = tmp_path / "ev"
    argv = ["evaluate", "--gains", str(gains), "--config", str(short), "--out", str(ev)]
    assert cli.main([*argv, "--mass", "80"]) == 0
    report = json.loads((ev / "metrics.json").read_text())
    assert report["subject"]["mass"] == 80.0 and report["gains_subject"] is None
    assert "subject_from" not in report
    line = _one_line_exit_2(capsys, [*argv[:-1], str(tmp_path / "x"), "--subject-from", "gains"])
    assert "record no subject" in line, line


def test_made_for_reads_every_form():
    """made_for reads the subject block of result.json, gains.yaml's and metrics.json's
    "gains_subject", and the older file of `cohort predict`; nothing from other files."""
    block = {"height": 1.6, "mass": 55.0, "period": 2.2, "sides": "shared", "model": "built-in"}
    assert gains_files.made_for({**GAINS, "subject": block}) == block
    assert gains_files.made_for({"exojax": {"subject": block}}) == block
    assert gains_files.made_for({**GAINS, "subject": {"height": 1.6}, "gains_subject": None}) == {}
    predicted = {**GAINS, "subject": {"height": 1.6, "mass": 55}, "period": 2.2, "schedule": "s"}
    assert gains_files.made_for(predicted) == {"height": 1.6, "mass": 55.0, "period": 2.2}
    assert gains_files.made_for({**GAINS, "subject": {"height": 1.6, "mass": 55}}) == {}
    with pytest.raises(GainsError, match="subject.period"):
        gains_files.made_for({**GAINS, "subject": {**block, "period": -1}})


def test_a_model_file_is_named_by_its_path_and_digest():
    """With a user's MJCF the block names the file and its sha256 (run_dir's digest), height and
    mass null; gains tuned on the built-in model are refused in its config, and the digest of
    another file is told apart."""
    config = cfg.load(LEGS)
    block = gains_files.subject_block(config, "shared")
    assert block["model"] == config.model.file and block["height"] is None
    assert block["model_sha256"] == run_dir.input_digests(config)[config.model.file]
    built_in = {"period": 2.0, "sides": "shared", "model": "built-in"}
    with pytest.raises(GainsError, match="not the built-in model"):
        gains_files.subject_for(config, built_in)
    moved = gains_files.subject_for(config, {**block, "model": "/elsewhere/legs.xml"})
    assert moved.subject_from == "gains"
    with pytest.raises(GainsError, match="sha256 differs"):
        gains_files.subject_for(config, {**block, "model_sha256": "0" * 64})
    chosen = gains_files.subject_for(config, built_in, subject_from="config")
    assert chosen.notice is not None and chosen.subject_from == "config"
    assert np.isclose(chosen.config.gait.period, config.gait.period)
