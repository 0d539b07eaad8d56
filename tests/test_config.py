"""A config's numbers: every one finite, every horizon within `config.MAX_HORIZON_STEPS`, each
refusal one `ConfigError` line naming the key, before anything is built or written."""

import dataclasses
import math
import pathlib

import pytest

from exojax import config as cfg
from exojax.body import model

MODELS = pathlib.Path(__file__).resolve().parent / "models"
INF = math.inf


@pytest.mark.parametrize(
    "raw, expect",
    [
        ({"gait": {"period": INF}}, "gait.period must be a finite number, got inf"),
        ({"gait": {"period": math.nan}}, "gait.period must be a finite number, got nan"),
        ({"cohort": {"duration_s": INF}}, "cohort.duration_s must be a finite number"),
        ({"cohort": {"period_range": [1.6, INF]}}, "cohort.period_range[1] must be a finite"),
        ({"cohort": {"height_range": [-INF, 1.9]}}, "cohort.height_range[0] must be a finite"),
        ({"cohort": {"bmi_range": [18.5, math.nan]}}, "cohort.bmi_range[1] must be a finite"),
        ({"control": {"max_error": INF}}, "control.max_error must be a finite number"),
        ({"zn": {"rung": INF}}, "zn.rung must be a finite number"),
        ({"loop": {"timestep": math.nan}}, "loop.timestep must be a finite number"),
        ({"gait": {"period": 10**400}}, "gait.period must be a finite number"),  # JSON's ints
        ({"run": {"steps": 10**12}}, "run.steps makes a horizon of 1e+12 physics steps"),
        ({"gait": {"cycles": 1e12}}, "gait.cycles x gait.period makes a horizon of 1e+15"),
        ({"cohort": {"duration_s": 1e12}}, "cohort.duration_s makes a horizon of 5e+14"),
        ({"zn": {"duration": 1e12}}, "zn.duration makes a horizon"),
        ({"loop": {"timestep": 1e-6}, "gait": {"cycles": 1000.0}}, "steps of 0.001 ms"),
    ],
)
def test_non_finite_and_huge_numbers_are_one_line(raw, expect):
    """inf, NaN and a horizon past the limit are each refused in one line naming the key."""
    with pytest.raises(cfg.ConfigError) as err:
        cfg.from_dict(raw)
    message = str(err.value)
    assert expect in message and "\n" not in message, message
    if "horizon" in expect:
        assert f"the limit is {cfg.MAX_HORIZON_STEPS} (2000 s at 2 ms)" in message, message


def test_the_horizon_limit_is_inclusive():
    """A horizon of exactly the limit is taken, one step more is not, however it is set."""
    limit = cfg.MAX_HORIZON_STEPS
    assert cfg.from_dict({"run": {"steps": limit}}).run.steps == limit
    with pytest.raises(cfg.ConfigError, match="run.steps makes a horizon"):
        cfg.from_dict({"run": {"steps": limit + 1}})
    seconds = limit * cfg.BUILTIN_TIMESTEP  # 2000 s
    cfg.from_dict({"gait": {"period": 2.0, "cycles": seconds / 2.0}})
    cfg.from_dict({"cohort": {"duration_s": seconds}})
    with pytest.raises(cfg.ConfigError, match="gait.cycles x gait.period"):
        cfg.from_dict({"gait": {"period": 2.0, "cycles": seconds / 2.0 + 0.01}})
    # With run.steps set, the gait's cycles do not make the horizon.
    cfg.from_dict({"run": {"steps": 200}, "gait": {"cycles": 1e12}})


def test_a_config_built_in_python_is_held_to_the_same_numbers():
    """validate (which override and the API call) refuses a non-finite value that a Config built
    in Python holds, without a TOML file's type checks on the way."""
    config = cfg.default_config()
    spoiled = dataclasses.replace(config, gait=dataclasses.replace(config.gait, period=INF))
    with pytest.raises(cfg.ConfigError, match="gait.period must be a finite number"):
        cfg.validate(spoiled)
    with pytest.raises(cfg.ConfigError, match="run.steps makes a horizon"):
        cfg.override(config, steps=10**9)


def test_the_builtin_timestep_is_the_built_in_models():
    """Horizons in seconds are counted in the built-in model's own physics step."""
    assert model.load_model().opt.timestep == cfg.BUILTIN_TIMESTEP


def test_a_model_files_horizon_is_counted_in_its_own_step(tmp_path):
    """A model.file's step is known once it is read: validate lets its horizon pass, build_task
    refuses it in one line before the reference table is made."""
    toml = (MODELS / "hanging_legs.toml").read_text().replace("steps = 200\n", "")
    path = tmp_path / "legs.toml"
    path.write_text(
        toml.replace('file = "hanging_legs.xml"', f'file = "{MODELS / "hanging_legs.xml"}"')
        + "\n[gait]\ncycles = 1e7\n"
    )
    config = cfg.load(path)
    with pytest.raises(cfg.ConfigError, match="gait.cycles x gait.period makes a horizon"):
        cfg.build_task(config)


def test_override_sets_the_gait_period():
    """override(period=...) replaces the gait's period, checked with the rest; None keeps it."""
    config = cfg.default_config()
    assert cfg.override(config, period=2.2).gait.period == 2.2
    assert cfg.override(config, period=None).gait == config.gait
    assert cfg.override(config, height=1.6, period=2.2).subject.height == 1.6
    with pytest.raises(cfg.ConfigError, match="unknown override cycles"):
        cfg.override(config, cycles=3.0)
