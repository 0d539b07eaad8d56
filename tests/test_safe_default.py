"""Safe by default: the config a user starts from for a patient tunes in a robot-like loop with
the 6 dB / 30 deg floor; every result.json says in `margin_check` whether its set meets a floor
(the run's own, else the design floor), and the tune says so in one line when it is missed."""

import dataclasses
import json
import pathlib
import tomllib

import pytest

from exojax import api, cli, config
from exojax.control import margin_floor, margins
from exojax.core import loop as control_loop
from exojax.tuning import result as result_json

ROOT = pathlib.Path(__file__).resolve().parent.parent
QUICK = ROOT / "experiments" / "quick.toml"
PATIENT = ROOT / "experiments" / "patient.toml"
HARDWARE = ROOT / "experiments" / "hardware.toml"


def _group(gm, pm, stable=True):
    """One gain group's `margins` entry, as `margins.of_task` writes it."""
    return {
        "gain_margin_db": gm,
        "gain_margin_joint": "x",
        "gain_margin_pose": 0.5,
        "phase_margin_deg": pm,
        "phase_margin_joint": "x",
        "phase_margin_pose": 0.5,
        "stable": stable,
    }


# The README's `make tune` set: knee PM 2.6 deg, ankle GM 4.7 dB below the floor.
MISSING = {"hip": _group(9.0, 31.0), "knee": _group(20.0, 2.6), "ankle": _group(4.7, 40.0)}
MEETING = {"hip": _group(9.0, 31.0), "knee": _group(20.0, 33.0), "ankle": _group(None, None)}


def test_patient_config_tunes_in_the_hardware_loop_held_to_the_floor():
    """experiments/patient.toml loads with hardware.toml's [loop] (and the velocity its law
    reads), the law pid_controller runs and the 6 dB / 30 deg floor."""
    loaded = config.load(PATIENT)
    hardware = config.load(HARDWARE)
    assert dataclasses.replace(loaded.loop, velocity_noise_std=0.0) == hardware.loop
    assert hardware.loop != control_loop.default_loop_config()
    assert loaded.control.law == "ros2"
    assert tuple(loaded.control.reference_and_state_interfaces) == ("position", "velocity")
    assert loaded.loop.velocity_noise_std == pytest.approx(2**0.5 * 1e-4 / 1e-3, rel=0.02)
    assert (loaded.loop.timestep, loaded.loop.delay_periods) == (0.001, 1)
    assert (loaded.control.min_gain_margin_db, loaded.control.min_phase_margin_deg) == (6.0, 30.0)
    assert margin_floor.floor_of(loaded.control).on


def test_margin_check_is_the_runs_floor_else_the_design_floor():
    off, own = margin_floor.Floor(), margin_floor.Floor(3.0, 2.0)
    assert result_json.margin_check(off, MISSING) == {
        "min_gain_margin_db": 6.0,
        "min_phase_margin_deg": 30.0,
        "met": False,
        "held_to_floor": False,
    }
    assert result_json.margin_check(off, MEETING)["met"] is True
    held = result_json.margin_check(own, MISSING)
    assert held == {
        "min_gain_margin_db": 3.0,
        "min_phase_margin_deg": 2.0,
        "met": True,
        "held_to_floor": True,
    }
    unstable = dict(MEETING, knee=_group(20.0, 33.0, stable=False))
    assert result_json.margin_check(off, unstable)["met"] is False


def test_a_run_without_a_floor_records_the_design_floor_check(tmp_path, capsys):
    """A tune without [control] floors (quick.toml, cut short) writes `margin_check` against the
    6 dB / 30 deg design floor, held_to_floor false, met as the margins' flags say; no
    `margin_floor`; and, its loop the ideal one, the tune says its gains are for that loop."""
    short = tmp_path / "quick.toml"
    short.write_text(
        QUICK.read_text().replace("\nsteps = 200\n", "\nsteps = 60\n", 1)
        + "\n[zn]\nperiods = 3.0\nprecision = 0.1\n"
    )
    assert "\nsteps = 60\n" in short.read_text()
    run = tmp_path / "run"
    argv = ["tune", "--config", str(short), "--out", str(run), "--backend", "mujoco"]
    assert cli.main([*argv, "--particles", "2", "--iterations", "1"]) == 0
    printed = capsys.readouterr().out
    result = json.loads((run / "result.json").read_text())
    assert "margin_floor" not in result
    check = result["margin_check"]
    assert set(check) == {"min_gain_margin_db", "min_phase_margin_deg", "met", "held_to_floor"}
    assert check["held_to_floor"] is False
    assert (check["min_gain_margin_db"], check["min_phase_margin_deg"]) == (6.0, 30.0)
    assert check["met"] is (not margins.flags(result["margins"], 6.0, 30.0))
    warned = [line for line in printed.splitlines() if "stability-margin floor" in line]
    assert len(warned) == (0 if check["met"] else 1), printed
    ideal = [line for line in printed.splitlines() if line.startswith("loop: ideal")]
    assert len(ideal) == 1 and "ideal loop" in ideal[0], printed


def _fake_tune(monkeypatch, by_group, floor, itae=None):
    data = {
        "method": "apso",
        "backend": "mujoco",
        "backend_why": "asked for",
        "itae": itae or {"hip": 0.4, "knee": 0.5, "ankle": 0.4, "total": 1.3},
        "zn_itae": {"hip": 12.0, "knee": 8.0, "ankle": 8.0, "total": 28.0},
        "wall_s": 1.0,
        "margins": by_group,
        "margin_flags": margins.flags(by_group),
        "margin_check": result_json.margin_check(floor, by_group),
        "at_bound": [],
        "above_zn": [],
    }
    monkeypatch.setattr(api, "tune", lambda *a, **k: api.Result(data))


@pytest.mark.parametrize("config_file", [QUICK, PATIENT])
def test_a_run_that_misses_the_floor_prints_one_warning_line(
    tmp_path, capsys, monkeypatch, config_file
):
    floor = margin_floor.floor_of(config.load(config_file).control)
    _fake_tune(monkeypatch, MISSING, floor)
    argv = ["tune", "--config", str(config_file), "--out", str(tmp_path / "run")]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    warned = [line for line in printed if "stability-margin floor" in line]
    assert len(warned) == 1, printed
    assert warned[0].startswith(
        "warning: the gains miss the 6 dB / 30 deg stability-margin floor "
        "(knee PM 2.6 deg, ankle GM 4.7 dB); "
    )
    assert warned[0].endswith("or see docs/margins.md")
    # Unheld (quick.toml): the way out is the floor; held (patient.toml): more search.
    held = floor.on
    assert ("hardware.toml's [control] floor" in warned[0]) is not held
    assert [line.startswith("loop: ideal") for line in printed].count(True) == (0 if held else 1)


def test_a_run_that_meets_the_floor_prints_no_warning(tmp_path, capsys, monkeypatch):
    _fake_tune(monkeypatch, MEETING, margin_floor.Floor())
    assert cli.main(["tune", "--config", str(QUICK), "--out", str(tmp_path / "run")]) == 0
    assert "stability-margin floor" not in capsys.readouterr().out


def test_a_set_that_diverged_says_so_in_one_line(tmp_path, capsys, monkeypatch):
    inf = float("inf")
    diverged = {"hip": inf, "knee": 0.5, "ankle": inf, "total": inf}
    _fake_tune(monkeypatch, MEETING, margin_floor.Floor(), itae=diverged)
    assert cli.main(["tune", "--config", str(QUICK), "--out", str(tmp_path / "run")]) == 0
    printed = capsys.readouterr().out.splitlines()
    warned = [line for line in printed if "the set diverged" in line]
    assert len(warned) == 1 and warned[0].startswith("warning: the set diverged"), printed
    assert "(hip, ankle)" in warned[0]


def test_the_readmes_patient_example_is_experiments_patient_toml():
    """The README's tune-your-patient TOML parses and sets what experiments/patient.toml sets
    (subject, gait period and cycles, sides, law, floors, loop), so the page shows the file."""
    import re  # noqa: PLC0415

    readme = (ROOT / "README.md").read_text()
    block = re.search(r"```toml\n(subject = .*?)```", readme, re.S).group(1)
    shown = tomllib.loads(block)
    patient = tomllib.loads((ROOT / "experiments" / "patient.toml").read_text())
    for table, keys in shown.items():
        for key, value in keys.items():
            assert patient[table][key] == value, (table, key)
    assert {"subject", "gait", "run", "control", "loop"} <= set(shown)
