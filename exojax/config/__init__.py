"""A run's configuration: frozen dataclasses of scalars, read from TOML and checked strictly.

An experiment file (`experiments/*.toml`) has one table per part, each optional:
`[run]` (mode, sides, seed, backend, steps), `[subject]`, `[gait]`, `[control]` (the objective,
the derivative filter and the margin floor: `exojax.body.task.ControlConfig`), `[loop]` (the
controller's rate, delay, encoder and noise: `exojax.core.loop`), `[swarm]`,
`[zn]`, `[exo]` (the built-in exoskeleton's masses), `[model]` (a user's own MJCF and its role
mapping, `[model.joints]` and `[model.actuators]`), `[cohort]` (`python -m exojax cohort`'s
patients, split and modes; see `exojax.cohort.patients`); its keys are the fields of the matching
dataclass. Anything unknown or mistyped is a `ConfigError` with one line naming the key, never a
silent default; so is a number that is not finite, or a horizon past `MAX_HORIZON_STEPS`. Files
a config names are relative to its folder (`load` resolves them).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import pathlib
import tomllib
import typing

from exojax import zn
from exojax.body import anthropometry, gait_file, model, task, trajectory, user_model
from exojax.body.model import ExoFrame, ModelSource
from exojax.cohort import patients as cohort_patients
from exojax.core import gainset
from exojax.core import loop as control_loop
from exojax.core.joints import JOINT_NAMES
from exojax.engines.names import BACKENDS, MJX_IMPLS  # noqa: F401  (part of the config's vocabulary)
from exojax.optim import search_space, swarm

# The longest horizon a run takes, in physics steps: 2 000 s of simulated gait at the built-in
# model's 2 ms step, far past any experiment's. The reference table, the traces and the rollouts'
# buffers hold every step, so a longer horizon is a typo (cycles = 1e12) that would exhaust
# memory before the first rollout.
MAX_HORIZON_STEPS = 1_000_000
# The built-in model's physics step (`models/exo_human.xml`), which a horizon in seconds is
# counted in before the model is built; a user's model.file is counted in its own (build_task).
BUILTIN_TIMESTEP = 0.002


class ConfigError(ValueError):
    """A configuration that cannot be run; the message is one line for the user."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    # "per_joint": one swarm per joint kind (per joint with separate sides) sharing one rollout
    # per particle (the paper's); "cooperative": the same swarms, each particle scored with the
    # others at their bests (K times the rollouts); "joint": one swarm over all the gains (9, or
    # 18 with separate sides), scored by the total.
    mode: str = "per_joint"
    seed: int = 0
    backend: str = "auto"
    steps: int = 0  # physics steps of the horizon; 0 takes the gait's cycles
    mjx_impl: str = "jax"  # the physics MJX runs, where the backend is MJX
    # "shared": left and right joints of a kind share one gain set (3 sets, ITAE summed over the
    # legs); "separate": each joint is tuned apart on its own ITAE (6 sets), for a patient with
    # one weaker side.
    sides: str = "shared"


@dataclasses.dataclass(frozen=True)
class Config:
    run: RunConfig = RunConfig()
    subject: anthropometry.Subject = anthropometry.Subject()
    gait: trajectory.GaitConfig = trajectory.GaitConfig()
    control: task.ControlConfig = task.ControlConfig()
    loop: control_loop.LoopConfig = control_loop.LoopConfig()
    swarm: swarm.SwarmConfig = swarm.SwarmConfig()
    zn: zn.ZNConfig = zn.ZNConfig()
    exo: ExoFrame = ExoFrame()
    model: ModelSource = ModelSource()
    cohort: cohort_patients.CohortConfig = cohort_patients.CohortConfig()


def require_method(method: str) -> None:
    """CMA-ES's optional package as one line, before anything runs."""
    if method == "cmaes" and importlib.util.find_spec("evosax") is None:
        raise ConfigError("swarm.method 'cmaes' needs evosax: pip install evosax==0.3.2")


def require_mjx_impl(impl: str) -> None:
    """A missing optional package as one line, before anything runs."""
    if impl == "warp" and importlib.util.find_spec("warp") is None:
        raise ConfigError(
            "MJX's warp implementation needs warp-lang: pip install warp-lang==1.18.0"
        )


def default_config() -> Config:
    return Config()


def _check_value(where: str, value, kind):
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        try:
            return float(value)
        except OverflowError:  # a JSON config's integer past float's range
            raise ConfigError(f"{where} must be a finite number, got {value}") from None
    if typing.get_origin(kind) is tuple:
        items = typing.get_args(kind)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where} must be a list, got {value!r}")
        if Ellipsis not in items and len(value) != len(items):
            raise ConfigError(f"{where} must have {len(items)} values, got {len(value)}")
        (item,) = {a for a in items if a is not Ellipsis}
        return tuple(_check_value(f"{where}[{i}]", v, item) for i, v in enumerate(value))
    if isinstance(value, bool) != (kind is bool) or not isinstance(value, kind):
        raise ConfigError(f"{where} must be {kind.__name__}, got {value!r}")
    return value


def _section(name: str, cls, table) -> object:
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}] must be a table")
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(table) - set(hints))
    if unknown:
        raise ConfigError(f"unknown key {name}.{unknown[0]} (known: {', '.join(hints)})")
    values = {k: _check_value(f"{name}.{k}", v, hints[k]) for k, v in table.items()}
    return cls(**values)


def _role_table(where: str, table) -> tuple[tuple[str, str], ...]:
    """`[model.joints]` or `[model.actuators]`: role -> name, as pairs in role order."""
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table of role = name")
    unknown = sorted(set(table) - set(JOINT_NAMES))
    if unknown:
        raise ConfigError(f"unknown key {where}.{unknown[0]} (roles: {', '.join(JOINT_NAMES)})")
    for role, name in table.items():
        if not isinstance(name, str) or not name:
            raise ConfigError(f"{where}.{role} must be a name (a non-empty string), got {name!r}")
    return tuple((role, table[role]) for role in JOINT_NAMES if role in table)


def _model_section(table) -> ModelSource:
    if not isinstance(table, dict):
        raise ConfigError("[model] must be a table")
    known = [f.name for f in dataclasses.fields(ModelSource)]
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"unknown key model.{unknown[0]} (known: {', '.join(known)})")
    file = _check_value("model.file", table.get("file", ""), str)
    roles = {k: _role_table(f"model.{k}", table[k]) for k in ("joints", "actuators") if k in table}
    return ModelSource(file=file, **roles)


def _exo_checks(exo: ExoFrame) -> list[tuple[bool, str]]:
    masses = [f.name for f in dataclasses.fields(ExoFrame) if f.name.endswith("_mass")]
    links = (
        ("waist_mass",),
        ("femur_bar_mass", "knee_motor_mass"),
        ("tibia_bar_mass", "ankle_motor_mass"),
        ("foot_plate_mass",),
    )
    return [
        *((getattr(exo, m) >= 0, f"exo.{m} must not be negative") for m in masses),
        *(
            (sum(getattr(exo, m) for m in link) > 0, f"exo.{' + exo.'.join(link)} must be positive")
            for link in links
        ),
        (0 < exo.heel_fraction < 1, "exo.heel_fraction must be within (0, 1)"),
        (exo.contact_radius > 0, "exo.contact_radius must be positive"),
        (exo.support_drop >= 0, "exo.support_drop must not be negative"),
        (exo.support_stiffness > 0, "exo.support_stiffness must be positive"),
    ]


def _model_checks(config: Config) -> list[tuple[bool, str]]:
    own = config.model.file != ""
    # A user's file is used as written: scaling it silently by neither would mislead.
    return [
        (
            own or not (config.model.joints or config.model.actuators),
            "model.joints and model.actuators map a model.file's names: set model.file",
        ),
        (
            not own or config.exo == ExoFrame(),
            f"[exo] sets the built-in exoskeleton's masses, not model.file {config.model.file}'s"
            ": remove one of them",
        ),
        (
            not own or subject_is_default(config),
            f"[subject] scales the built-in model, not model.file {config.model.file} (used as "
            "written): remove one of them",
        ),
    ]


def _finite_checks(config: Config) -> list[tuple[bool, str]]:
    """Every number of every section finite: no key means "unbounded" by inf, NaN passes every
    `> 0` check, and either would end in a traceback far from the key that set it."""
    checks = []
    for section in dataclasses.fields(config):
        part = getattr(config, section.name)
        for field in dataclasses.fields(part):
            value = getattr(part, field.name)
            items = enumerate(value) if isinstance(value, tuple) else [(None, value)]
            for i, item in items:
                if isinstance(item, float) and not math.isfinite(item):
                    where = f"{section.name}.{field.name}" + ("" if i is None else f"[{i}]")
                    checks.append((False, f"{where} must be a finite number, got {item!r}"))
    return checks


def horizon_message(what: str, steps: float, dt: float | None = None) -> str | None:
    """The one line refusing a horizon of `steps` physics steps; None within the limit.

    Args:
        what: what sets the horizon, as the user wrote it (`run.steps`, `gait.cycles x
            gait.period`, ...).
        steps: the horizon in physics steps (a float: NaN is refused too).
        dt: the physics step, s, where the horizon was given in seconds.
    """
    if steps <= MAX_HORIZON_STEPS:
        return None
    of_dt = "" if dt is None else f" of {dt * 1e3:g} ms"
    return (
        f"{what} makes a horizon of {steps:.4g} physics steps{of_dt}; the limit is "
        f"{MAX_HORIZON_STEPS} ({MAX_HORIZON_STEPS * BUILTIN_TIMESTEP:g} s at 2 ms)"
    )


def _horizon_checks(config: Config) -> list[tuple[bool, str]]:
    """Every horizon a config sets, in physics steps, against `MAX_HORIZON_STEPS`.

    In seconds they are counted in `loop.timestep`, else the built-in model's step; a user's
    model.file has its own, which `build_task` counts in once the model is read.
    """
    dt = config.loop.timestep or (None if config.model.file else BUILTIN_TIMESTEP)
    horizons = [("run.steps", config.run.steps, None)]
    if dt is not None:
        if not config.run.steps:
            horizons.append(("gait.cycles x gait.period", config.gait.duration / dt, dt))
        horizons.append(("cohort.duration_s", config.cohort.duration_s / dt, dt))
        horizons.append(("zn.duration", config.zn.duration / dt, dt))
    messages = (horizon_message(*h) for h in horizons)
    return [(m is None, m) for m in messages]


def validate(config: Config) -> Config:
    """Reject values that would make the run meaningless; returns config unchanged."""
    unsupported_subject = anthropometry.unsupported(config.subject)
    per_kind = {
        k: getattr(config.zn, k) for k in ("pose", "kp_start", "kp_step", "hold_kp", "hold_kd")
    }
    checks = [
        *_finite_checks(config),
        (config.swarm.particles >= 1, "swarm.particles must be at least 1"),
        (config.swarm.iterations >= 1, "swarm.iterations must be at least 1"),
        (
            config.swarm.method in swarm.METHODS,
            f"swarm.method must be one of {', '.join(swarm.METHODS)}",
        ),
        (config.swarm.restarts >= 1, "swarm.restarts must be at least 1"),
        (
            config.swarm.method != "cmaes" or config.swarm.particles >= 2,
            "swarm.particles must be at least 2 for cmaes (its population)",
        ),
        (config.swarm.cmaes_sigma > 0, "swarm.cmaes_sigma must be positive"),
        (
            config.swarm.space in search_space.SPACES,
            f"swarm.space must be one of {', '.join(search_space.SPACES)}",
        ),
        (
            0 < config.swarm.bound_low <= 1 <= config.swarm.bound_high,
            "swarm.bound_low and swarm.bound_high must satisfy 0 < bound_low <= 1 <= bound_high "
            "(Z-N in the box)",
        ),
        (config.run.mode in swarm.MODES, f"run.mode must be one of {', '.join(swarm.MODES)}"),
        (config.run.backend in BACKENDS, f"run.backend must be one of {', '.join(BACKENDS)}"),
        (
            config.run.sides in gainset.SIDES,
            f"run.sides must be one of {', '.join(gainset.SIDES)}",
        ),
        (config.run.steps >= 0, "run.steps must be 0 (whole gait) or more"),
        (
            config.run.mjx_impl in MJX_IMPLS,
            f"run.mjx_impl must be one of {', '.join(MJX_IMPLS)}",
        ),
        (
            config.subject.height > 0 and config.subject.mass > 0,
            "subject.height and subject.mass must be positive",
        ),
        (unsupported_subject is None, unsupported_subject),
        (
            config.gait.period > 0 and config.gait.cycles > 0,
            "gait.period and gait.cycles must be positive",
        ),
        (config.control.derivative_tau >= 0, "control.derivative_tau must not be negative"),
        (config.control.max_error > 0, "control.max_error must be positive"),
        (
            config.control.objective in task.OBJECTIVES,
            f"control.objective must be one of {', '.join(map(repr, task.OBJECTIVES))}",
        ),
        (config.control.effort_weight >= 0, "control.effort_weight must not be negative"),
        *(
            # inf and NaN are refused by _finite_checks, first.
            (getattr(config.control, key) >= 0, f"control.{key} must be 0 (off) or positive")
            for key in ("min_gain_margin_db", "min_phase_margin_deg")
        ),
        *control_loop.checks(config.loop),
        (config.swarm.max_velocity > 0, "swarm.max_velocity must be positive"),
        (config.swarm.bound_scale >= 1, "swarm.bound_scale must be at least 1 (Z-N in bounds)"),
        (0 <= config.swarm.init_spread <= 1, "swarm.init_spread must be within [0, 1]"),
        (config.zn.step > 0, "zn.step must be positive"),
        (0 < config.zn.pose_fraction < 1, "zn.pose_fraction must be within (0, 1)"),
        (config.zn.rung > 0, "zn.rung must be positive"),
        (config.zn.periods > 0, "zn.periods must be positive"),
        (config.zn.hold_frequency > 0, "zn.hold_frequency must be positive"),
        (config.zn.hold_damping_ratio >= 0, "zn.hold_damping_ratio must not be negative"),
        *(
            (
                len(values) in (0, 3),
                f"zn.{key} must be empty (derived) or three values: hip, knee, ankle",
            )
            for key, values in per_kind.items()
        ),
        (
            min(config.zn.kp_start + config.zn.kp_step, default=1) > 0,
            "zn.kp_start and zn.kp_step must be positive",
        ),
        (config.zn.candidates >= 2, "zn.candidates must be at least 2"),
        (
            config.zn.max_rungs >= config.zn.candidates,
            "zn.max_rungs must be at least zn.candidates",
        ),
        (0 < config.zn.precision < 1, "zn.precision must be within (0, 1)"),
        (config.zn.duration >= 0, "zn.duration must be 0 (derived) or positive"),
        (0 <= config.zn.settle < 1, "zn.settle must be within [0, 1)"),
        (0 < config.zn.decay_ratio <= 1, "zn.decay_ratio must be within (0, 1]"),
        (
            min(config.zn.hold_kp + config.zn.hold_kd, default=0) >= 0,
            "zn.hold_kp and zn.hold_kd must not be negative",
        ),
        *_exo_checks(config.exo),
        *_model_checks(config),
        *cohort_patients.checks(config.cohort),
        *_horizon_checks(config),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    return config


def from_dict(raw: dict) -> Config:
    """A validated Config from a TOML-shaped dict; ConfigError on an unknown table or value."""
    hints = typing.get_type_hints(Config)
    unknown = sorted(set(raw) - set(hints))
    if unknown:
        raise ConfigError(f"unknown table [{unknown[0]}] (known: {', '.join(hints)})")
    parts = {
        name: _model_section(table) if name == "model" else _section(name, hints[name], table)
        for name, table in raw.items()
    }
    swarm_table = raw.get("swarm")
    if (
        isinstance(swarm_table, dict)
        and "bound_scale" in swarm_table
        and "space" not in swarm_table
    ):
        # bound_scale is the linear box's: a [swarm] that sets it and no space means that box,
        # and a run's config.json written before the log box existed spells it out.
        parts["swarm"] = dataclasses.replace(parts["swarm"], space="linear")
    return validate(Config(**parts))


def resolve_files(config: Config, folder: str | pathlib.Path) -> Config:
    """The config with every file it names made absolute, relative ones taken from `folder`."""
    if config.model.file:
        file = pathlib.Path(folder) / pathlib.Path(config.model.file).expanduser()
        config = dataclasses.replace(
            config, model=dataclasses.replace(config.model, file=str(file.resolve()))
        )
    return resolve_cohort_files(resolve_gait_file(config, folder), folder)


def resolve_cohort_files(config: Config, folder: str | pathlib.Path) -> Config:
    """`[cohort] file` and `holdout_file` made absolute (relative ones from `folder`).

    Raises:
        ConfigError: a file that does not exist.
    """
    changes = {}
    for key in ("file", "holdout_file"):
        name = getattr(config.cohort, key)
        if not name:
            continue
        path = pathlib.Path(name).expanduser()
        path = (path if path.is_absolute() else pathlib.Path(folder) / path).resolve()
        if not path.is_file():
            raise ConfigError(f"cohort.{key} not found: {path}")
        changes[key] = str(path)
    if not changes:
        return config
    return dataclasses.replace(config, cohort=dataclasses.replace(config.cohort, **changes))


def load(path: str | pathlib.Path) -> Config:
    """Read and check an experiment file (TOML), or a run's resolved `config.json`."""
    path = pathlib.Path(path)
    parse = json.loads if path.suffix == ".json" else tomllib.loads
    try:
        raw = parse(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"cannot read config {path}: {err}") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ConfigError(f"malformed config {path}: {err}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"malformed config {path}: not a table of tables")
    try:
        return resolve_files(from_dict(raw), path.parent)
    except ConfigError as err:  # a bad key or value, told with the file it is in
        raise ConfigError(f"{path}: {err}") from None


def resolve_gait_file(config: Config, folder: str | pathlib.Path) -> Config:
    """`[gait] file` made absolute (a relative one is taken from `folder`, the config file's) and
    read once, so that a bad file is refused in one line before anything runs.

    Raises:
        ConfigError: the file does not exist.
        gait_file.GaitError: its contents fail a check (joint ranges are checked with the model).
    """
    if not config.gait.file:
        return config
    path = pathlib.Path(config.gait.file).expanduser()
    path = (path if path.is_absolute() else pathlib.Path(folder) / path).resolve()
    if not path.is_file():
        raise ConfigError(f"gait.file not found: {path}")
    gait_file.read_cycle(path)
    return dataclasses.replace(config, gait=dataclasses.replace(config.gait, file=str(path)))


def to_dict(config: Config) -> dict:
    """The resolved configuration, every field spelled out (written beside a run's checkpoints)."""
    out = dataclasses.asdict(config)
    # As written in a TOML file: role = name tables, which from_dict reads back.
    out["model"] = {
        "file": config.model.file,
        "joints": dict(config.model.joints),
        "actuators": dict(config.model.actuators),
    }
    return out


def override(config: Config, **changes) -> Config:
    """Command-line overrides: `override(c, particles=8)`; None leaves a field as it is.

    The keys: swarm's particles, iterations, method, restarts; run's seed, backend, mode, steps,
    mjx_impl, sides; the subject's height and mass; the gait's period.
    """
    sections = {
        "swarm": {"particles", "iterations", "method", "restarts"},
        "run": {"seed", "backend", "mode", "steps", "mjx_impl", "sides"},
        "subject": {"height", "mass"},
        "gait": {"period"},
    }
    unknown = set(changes).difference(*sections.values())
    if unknown:
        raise ConfigError(f"unknown override {sorted(unknown)[0]}")
    parts = {
        name: dataclasses.replace(
            getattr(config, name),
            **{k: v for k, v in changes.items() if k in keys and v is not None},
        )
        for name, keys in sections.items()
    }
    return validate(dataclasses.replace(config, **parts))


def subject_is_default(config: Config) -> bool:
    return config.subject == anthropometry.Subject()


def build_model(config: Config):
    """The configuration's model: the user's file (checked) or the built-in one for its subject
    and exoskeleton (the file itself where both are the defaults)."""
    if config.model.file:
        return user_model.load_source(config.model)
    if subject_is_default(config) and config.exo == ExoFrame():
        return model.load_model()
    return model.load_model(config.subject, config.exo)


def build_task(config: Config) -> task.Task:
    """The tracking task a configuration describes (its model, its gait, horizon).

    Raises:
        ConfigError: the horizon is longer than `MAX_HORIZON_STEPS` in the model's own step (a
            model.file's, which `validate` could not know).
        model.ModelError, gait_file.GaitError: see `task.make_task`.
    """
    steps = config.run.steps or None
    try:
        mj_model = build_model(config)
        dt = config.loop.timestep or mj_model.opt.timestep
        if steps is None:
            message = horizon_message("gait.cycles x gait.period", config.gait.duration / dt, dt)
            if message is not None:
                raise ConfigError(message)
        return task.make_task(mj_model, config.gait, config.control, steps, loop=config.loop)
    except model.ModelError as err:
        if not config.model.file or str(err).startswith(config.model.file):
            raise
        raise model.ModelError(f"{config.model.file}: {err}") from None
