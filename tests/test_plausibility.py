"""Parseable but implausible inputs, refused in one line that names the check and the way to
turn it off or fix it: a gait file in radians, with a gap in its phases, far outside walking, or
recorded at another period; a user MJCF whose joint moves the wrong way or whose sides are
swapped; a cohort's blank or unsupported period; a Config of the wrong types built in Python; an
unknown evaluation backend; gains keyed p/i/d; an unstable loop's summary."""

import dataclasses
import pathlib

import numpy as np
import pytest

from exojax import cli, evaluation
from exojax import config as cfg
from exojax.body import addresses, gait_file, model, trajectory, user_model
from exojax.body.gait_file import GaitError
from exojax.cohort import patients as cohort_patients
from exojax.cohort.patients import CohortError
from exojax.control import margins
from exojax.core import gainset

ROOT = pathlib.Path(__file__).resolve().parents[1]
MODELS = ROOT / "tests" / "models"
LEGS_XML = MODELS / "hanging_legs.xml"
LEGS_TOML = MODELS / "hanging_legs.toml"
SHARED = np.array([[400.0, 50.0, 20.0]] * 3)


def _normative_rows() -> np.ndarray:
    """The built-in cycle's rows (phase, hip, knee, ankle in degrees), closed at phase 1."""
    table = np.loadtxt(gait_file.NORMATIVE_PATH, delimiter=",", comments="#", skiprows=11)
    return np.vstack([table, [1.0, *table[0, 1:]]])


def _write(path: pathlib.Path, rows: np.ndarray, clock: str = "phase") -> pathlib.Path:
    lines = [f"{clock},hip,knee,ankle"] + [",".join(f"{v:.6g}" for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _toml(folder: pathlib.Path, gait: str, **keys) -> pathlib.Path:
    extra = "".join(
        f"{k} = {str(v).lower() if isinstance(v, bool) else v}\n" for k, v in keys.items()
    )
    path = folder / "x.toml"
    path.write_text(f'[gait]\nfile = "{gait}"\n{extra}')
    return path


def _refused_load(path: pathlib.Path, *fragments: str) -> str:
    with pytest.raises(GaitError) as err:
        cfg.load(path)
    message = str(err.value)
    assert "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, message
    return message


# --- gait files ----------------------------------------------------------------------------------


def test_todays_gaits_pass_the_plausibility_checks():
    """The built-in normative cycle and experiments/example_gait.csv pass every check."""
    gait_file.cycle_for(trajectory.GaitConfig())
    gait_file.read_cycle(ROOT / "experiments" / "example_gait.csv", gait=trajectory.GaitConfig())
    cfg.load(ROOT / "experiments" / "own-gait.toml")


def test_a_gait_file_in_radians_is_refused(tmp_path):
    """The normative cycle written in radians (knee peak about 1.0 "deg") would tune a standing
    reference: refused, naming the check's key; check_units = false (or check = false) takes it."""
    rows = _normative_rows()
    rows[:, 1:] = np.radians(rows[:, 1:])
    _write(tmp_path / "rad.csv", rows)
    _refused_load(_toml(tmp_path, "rad.csv"), "look like radians", "[gait] check_units = false")
    assert cfg.load(_toml(tmp_path, "rad.csv", check_units=False)).gait.check_units is False
    cfg.load(_toml(tmp_path, "rad.csv", check=False))


def test_a_gait_file_that_leaves_half_the_cycle_out_is_refused(tmp_path):
    """Phases 0-0.48 only: the spline would invent the other half."""
    rows = _normative_rows()
    _write(tmp_path / "half.csv", rows[rows[:, 0] <= 0.48])
    message = _refused_load(
        _toml(tmp_path, "half.csv"), "no row between phases 0.48 and 1", "check_coverage = false"
    )
    assert "0.52 of the cycle" in message
    cfg.load(_toml(tmp_path, "half.csv", check_coverage=False))


def test_a_gait_file_far_outside_walking_is_refused(tmp_path):
    """A hip at 85 deg is within the model's range but far outside walking's."""
    rows = _normative_rows()
    rows[10, 1] = 85.0
    _write(tmp_path / "far.csv", rows)
    _refused_load(
        _toml(tmp_path, "far.csv"),
        "line 12, column hip: 85 deg is far outside walking's hip angles",
        "check_walking = false",
    )
    cfg.load(_toml(tmp_path, "far.csv", check_walking=False))


def test_a_time_file_of_another_period_is_refused(tmp_path):
    """A 1.2 s recording played at [gait] period 2.0 s would be stretched without a word; at
    period 1.2 s (or within 10 %) it is taken."""
    rows = _normative_rows()
    rows[:, 0] *= 1.2
    _write(tmp_path / "timed.csv", rows, clock="time")
    _refused_load(
        _toml(tmp_path, "timed.csv"),
        "records a cycle of 1.2 s, but [gait] period is 2 s",
        "set [gait] period = 1.2",
        "check_period = false",
    )
    assert cfg.load(_toml(tmp_path, "timed.csv", period=1.2)).gait.period == 1.2
    cfg.load(_toml(tmp_path, "timed.csv", period=1.3))
    cfg.load(_toml(tmp_path, "timed.csv", check_period=False))
    # A task built in Python from the same file is checked as well.
    gait = trajectory.GaitConfig(file=str(tmp_path / "timed.csv"))
    with pytest.raises(GaitError, match="records a cycle of 1.2 s"):
        gait_file.cycle_for(gait)


def test_cli_refuses_a_radian_gait_in_one_line_before_writing(tmp_path, capsys):
    rows = _normative_rows()
    rows[:, 1:] = np.radians(rows[:, 1:])
    _write(tmp_path / "rad.csv", rows)
    out = tmp_path / "run"
    assert cli.main(["tune", "--config", str(_toml(tmp_path, "rad.csv")), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "look like radians" in err
    assert not out.exists()


# --- a user's model --------------------------------------------------------------------------


def _legs_source(path) -> model.ModelSource:
    return dataclasses.replace(cfg.load(LEGS_TOML).model, file=str(path))


def test_the_users_legs_and_the_built_in_model_move_the_right_way():
    user_model.load_source(_legs_source(LEGS_XML))
    built_in = model.load_model()
    assert user_model.wrong_way(built_in, addresses.addresses(built_in)) is None


@pytest.mark.parametrize(
    ("old", "new", "fragments"),
    [
        (
            '<default class="kneej"><joint type="hinge" axis="0 1 0"',
            '<default class="kneej"><joint type="hinge" axis="0 -1 0"',
            (
                "model.joints.knee_l = 'LKneeFlex'",
                "ankle",
                "forward, not behind the knee",
                'flip the joint\'s axis in the MJCF (axis="0 1 0")',
            ),
        ),
        (
            '<default class="hipj"><joint type="hinge" axis="0 -1 0"',
            '<default class="hipj"><joint type="hinge" axis="0 1 0"',
            (
                "model.joints.hip_l = 'LHipFlex'",
                "knee",
                "back, not forward",
                "flip the joint's axis",
            ),
        ),
        (
            '<default class="anklej"><joint type="hinge" axis="0 -1 0"',
            '<default class="anklej"><joint type="hinge" axis="0 1 0"',
            ("model.joints.ankle_l = 'LAnkleDF'", "toe", "down, not up", "flip the joint's axis"),
        ),
    ],
)
def test_a_joint_that_moves_the_wrong_way_is_refused(tmp_path, old, new, fragments):
    """A flipped axis (+1 rad of 'flexion' bending the leg the other way) is refused with the
    axis to write."""
    text = LEGS_XML.read_text()
    assert text.count(old) == 1
    path = tmp_path / "flipped.xml"
    path.write_text(text.replace(old, new))
    with pytest.raises(model.ModelError) as err:
        user_model.load_source(_legs_source(path))
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(path))
    for fragment in fragments:
        assert fragment in message, message


def test_left_roles_on_the_right_leg_are_refused():
    source = _legs_source(LEGS_XML)
    swapped = {
        "hip_l": "RHipFlex",
        "knee_l": "RKneeFlex",
        "ankle_l": "RAnkleDF",
        "hip_r": "LHipFlex",
        "knee_r": "LKneeFlex",
        "ankle_r": "LAnkleDF",
    }
    source = dataclasses.replace(source, joints=tuple(swapped.items()), actuators=())
    with pytest.raises(
        model.ModelError,
        match=r"hip_l = 'RHipFlex' is 20 cm right of "
        r"model.joints.hip_r = 'LHipFlex'.*map the left leg's joints",
    ):
        user_model.load_source(source)


# --- a cohort's periods ----------------------------------------------------------------------


def test_a_blank_period_is_refused_not_defaulted():
    text = "id,height,mass,period\na,1.7,70,2.0\nb,1.7,70,\n"
    with pytest.raises(CohortError, match=r"p.csv line 3: period is blank"):
        cohort_patients.read_csv(text, "p.csv")
    # Without the column every patient takes [gait] period, as before.
    assert cohort_patients.read_csv("id,height,mass\na,1.7,70\n")[0].period is None


@pytest.mark.parametrize("period", ["0.4", "30", "0.79", "4.01"])
def test_a_period_outside_the_supported_range_is_refused(period):
    text = f"id,height,mass,period\na,1.7,70,{period}\n"
    with pytest.raises(
        CohortError,
        match=r"line 2: patient a: period .* outside the supported "
        r"0.8-4 s",
    ):
        cohort_patients.read_csv(text, "p.csv")


def test_the_supported_periods_are_taken():
    text = "id,height,mass,period\na,1.7,70,0.8\nb,1.7,70,4.0\n"
    assert [p.period for p in cohort_patients.read_csv(text)] == [0.8, 4.0]
    bad = dataclasses.replace(cfg.default_config().cohort, period_range=(0.4, 2.0))
    with pytest.raises(cfg.ConfigError, match="cohort.period_range must be within the supported"):
        cfg.validate(dataclasses.replace(cfg.default_config(), cohort=bad))


# --- a Config built in Python ----------------------------------------------------------------


def _with(section: str, **changes) -> cfg.Config:
    base = cfg.default_config()
    return dataclasses.replace(
        base, **{section: dataclasses.replace(getattr(base, section), **changes)}
    )


@pytest.mark.parametrize(
    ("section", "changes", "message"),
    [
        ("swarm", {"particles": "4"}, "swarm.particles must be int, got str '4'"),
        ("swarm", {"particles": 4.5}, "swarm.particles must be int, got float 4.5"),
        ("swarm", {"particles": True}, "swarm.particles must be int, got bool True"),
        ("run", {"steps": 150.5}, "run.steps must be int, got float 150.5"),
        ("run", {"seed": np.int64(3)}, "run.seed must be int"),
        ("run", {"backend": 1}, "run.backend must be str, got int 1"),
        ("gait", {"period": "2"}, "gait.period must be float, got str '2'"),
        ("gait", {"check": 0}, "gait.check must be bool, got int 0"),
        ("cohort", {"modes": ["robust"]}, "cohort.modes must be a tuple, got list"),
        ("cohort", {"height_range": (1.5,)}, "cohort.height_range must have 2 values, got 1"),
        ("zn", {"pose": (0.1, "x", 0.2)}, "zn.pose[1] must be float, got str 'x'"),
        ("swarm", {"particles": 10**9}, "swarm.particles must be at most 1000000"),
        ("swarm", {"iterations": 10**7}, "swarm.iterations must be at most 1000000"),
        ("run", {"seed": 2**64}, "run.seed must be within [0, 4294967295]"),
        ("run", {"seed": -1}, "run.seed must be within [0, 4294967295]"),
        ("loop", {"noise_seed": 2**40}, "loop.noise_seed must be -1 (none) or within"),
        ("run", {"backend": "mjx2"}, "run.backend must be one of"),
        ("run", {"sides": "both"}, "run.sides must be one of"),
        ("run", {"mode": "solo"}, "run.mode must be one of"),
        ("run", {"mjx_impl": "cuda"}, "run.mjx_impl must be one of"),
        ("swarm", {"method": "ga"}, "swarm.method must be one of"),
    ],
)
def test_validate_checks_every_fields_type_however_the_config_was_built(section, changes, message):
    with pytest.raises(cfg.ConfigError) as err:
        cfg.validate(_with(section, **changes))
    assert str(err.value).startswith(message), str(err.value)


def test_a_section_of_the_wrong_class_is_refused():
    config = dataclasses.replace(cfg.default_config(), run={"seed": 1})
    with pytest.raises(cfg.ConfigError, match=r"\[run\] must be a RunConfig, got dict"):
        cfg.validate(config)


def test_an_int_where_a_float_is_meant_is_still_taken():
    cfg.validate(_with("gait", period=2))


def test_an_unknown_evaluation_backend_is_refused_before_anything_runs():
    config = cfg.override(cfg.default_config(), steps=10)
    with pytest.raises(
        cfg.ConfigError, match=r"backend must be one of 'mujoco', 'mjx', got 'mjx2'"
    ):
        evaluation.simulate(config, SHARED, backend="mjx2")
    import exojax  # noqa: PLC0415

    with pytest.raises(cfg.ConfigError, match=r"got 'mjx2'"):
        exojax.evaluate(SHARED, config, backend="mjx2")


# --- messages that name the fix --------------------------------------------------------------


@pytest.mark.parametrize("keys", [("p", "i", "d"), ("P", "I", "D")])
def test_gains_keyed_p_i_d_name_the_keys_they_must_have(keys):
    table = {
        kind: dict(zip(keys, (1.0, 2.0, 3.0), strict=True)) for kind in ("hip", "knee", "ankle")
    }
    with pytest.raises(gainset.GainsError) as err:
        gainset.coerce(table)
    assert str(err.value) == (
        f"gains.hip must have the keys kp, ki, kd: missing kp, ki, kd, found {', '.join(keys)}"
    )


def test_an_unstable_loops_summary_says_unstable():
    group = {
        "gain_margin_db": -157.9,
        "phase_margin_deg": None,
        "stable": False,
        "gain_margin_joint": "knee_l",
        "gain_margin_pose": 0.25,
        "phase_margin_joint": "knee_l",
        "phase_margin_pose": 0.25,
    }
    stable = dict(group, gain_margin_db=9.1, phase_margin_deg=41.0, stable=True)
    text = margins.summary({"hip": stable, "knee": group, "ankle": stable})
    assert "unstable (knee" in text and "dB" not in text and "inf" not in text
    assert margins.summary({"hip": stable}) == "margins GM 9.1 dB PM 41 deg"
