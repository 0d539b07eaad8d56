"""A configuration's checks: every value refused with one line naming its key (`validate`).

Each section's checks are (ok, message) pairs, run in order by `validate`; the first that fails
is the `ConfigError`. `require_method` and `require_mjx_impl` refuse a missing optional package
before anything runs.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import typing

from exojax.body import anthropometry, model, task, uncertainty
from exojax.body.model import ExoFrame
from exojax.config.schema import (
    BACKENDS,
    BUILTIN_TIMESTEP,
    FEATURES,
    MAX_COUNT,
    MAX_HORIZON_STEPS,
    MJX_IMPLS,
    MODES,
    PERIOD_RANGE,
    SEED_MAX,
    CohortConfig,
    Config,
    ConfigError,
    subject_is_default,
)
from exojax.core import gainset, pid, risk
from exojax.core import loop as control_loop
from exojax.optim import search_space, swarm


def require_method(method: str) -> None:
    """CMA-ES's optional package as one line, before anything runs."""
    if method == "cmaes" and importlib.util.find_spec("evosax") is None:
        raise ConfigError("swarm.method 'cmaes' needs evosax: pip install evosax==0.3.2")


def require_gains_alone(config: Config, what: str) -> None:
    """Refuse, in one line, a configuration that tunes the filter's Tf (`[control]
    tune_derivative_tau`) where `what` (the cohort, the methods study) tunes the gains alone."""
    if config.control.tune_derivative_tau:
        raise ConfigError(
            f"{what} tunes the gains alone: set control.tune_derivative_tau = false (it is "
            "tuned by exojax tune and exojax compare)"
        )


def require_mjx_impl(impl: str) -> None:
    """A missing optional package as one line, before anything runs."""
    if impl == "warp" and importlib.util.find_spec("warp") is None:
        raise ConfigError(
            "MJX's warp implementation needs warp-lang: pip install warp-lang==1.18.0"
        )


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
        (
            exo.support in model.SUPPORTS,
            f"exo.support must be one of {', '.join(model.SUPPORTS)}, not {exo.support!r}",
        ),
        (0 <= exo.support_fraction <= 1, "exo.support_fraction must be within [0, 1]"),
        (exo.support_damping >= 0, "exo.support_damping must not be negative"),
        (exo.harness_stiffness >= 0, "exo.harness_stiffness must not be negative"),
        (
            exo.harness_stiffness == 0 or exo.support == "harness",
            'exo.harness_stiffness is the harness\'s spring: set exo.support = "harness"',
        ),
        (exo.trunk_pitch_stiffness >= 0, "exo.trunk_pitch_stiffness must not be negative"),
        (exo.trunk_pitch_damping >= 0, "exo.trunk_pitch_damping must not be negative"),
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
        # Closing the gait needs the leg's planar geometry, which only the built-in model gives.
        (
            not own or not config.gait.close,
            f"gait.close closes the gait on the built-in model's legs, not model.file "
            f"{config.model.file}'s: set gait.close = false",
        ),
        (
            0 < config.gait.clearance <= 0.1,
            "gait.clearance must be within (0, 0.1] m (the mid-swing target of gait.close)",
        ),
        (
            config.exo.harness_stiffness == 0 or config.gait.close,
            "exo.harness_stiffness needs gait.close = true: the spring rests at the closed gait's "
            "mean waist height",
        ),
    ]


def _type_problem(where: str, value, kind) -> str | None:
    """Why `value` is not of the annotation `kind` (int, float, str, bool, tuple[...]), or None.

    An int is a float's value too (as TOML's `period = 2`); a bool is neither an int nor a float
    (True would pass for particles = 1), nor a float an int (particles = 4.5)."""
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, tuple):
            return f"{where} must be a tuple, got {type(value).__name__} {value!r}"
        items = typing.get_args(kind)
        if Ellipsis in items:
            kinds = [items[0]] * len(value)
        elif len(value) != len(items):
            return f"{where} must have {len(items)} values, got {len(value)}"
        else:
            kinds = list(items)
        for i, (item, item_kind) in enumerate(zip(value, kinds, strict=True)):
            if (problem := _type_problem(f"{where}[{i}]", item, item_kind)) is not None:
                return problem
        return None
    if kind is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if ok:
        return None
    return f"{where} must be {kind.__name__}, got {type(value).__name__} {value!r}"


def type_problem(config: Config) -> str | None:
    """The first value of `config` whose type is not its dataclass field's annotation, as one
    line naming the key; None where every one is. A Config built in Python (dataclasses.replace)
    skips the TOML reader's checks; this is the same check, on the built object."""
    if not isinstance(config, Config):
        return f"config must be a Config, got {type(config).__name__}"
    for section, cls in typing.get_type_hints(Config).items():
        part = getattr(config, section)
        if type(part) is not cls:
            return f"[{section}] must be a {cls.__name__}, got {type(part).__name__} {part!r}"
        for key, kind in typing.get_type_hints(cls).items():
            problem = _type_problem(f"{section}.{key}", getattr(part, key), kind)
            if problem is not None:
                return problem
    return None


def _bound_checks(config: Config) -> list[tuple[bool, str]]:
    """Counts and seeds within what the libraries take (`MAX_COUNT`, `SEED_MAX`)."""
    counts = [
        ("swarm.particles", config.swarm.particles),
        ("swarm.iterations", config.swarm.iterations),
        ("swarm.restarts", config.swarm.restarts),
        ("zn.candidates", config.zn.candidates),
        ("zn.max_rungs", config.zn.max_rungs),
        ("cohort.n", config.cohort.n),
    ]
    seeds = [("run.seed", config.run.seed), ("cohort.seed", config.cohort.seed)]
    return [
        *(
            (value <= MAX_COUNT, f"{key} must be at most {MAX_COUNT}, got {value}")
            for key, value in counts
        ),
        *(
            (
                0 <= value <= SEED_MAX,
                f"{key} must be within [0, {SEED_MAX}] (a uint32 seed), got {value}",
            )
            for key, value in seeds
        ),
        (
            -1 <= config.loop.noise_seed <= SEED_MAX,
            f"loop.noise_seed must be -1 (none) or within [0, {SEED_MAX}] (a uint32 seed), "
            f"got {config.loop.noise_seed}",
        ),
        (
            config.loop.control_every <= MAX_HORIZON_STEPS,
            f"loop.control_every must be at most {MAX_HORIZON_STEPS} physics steps",
        ),
        (
            config.loop.encoder_counts <= 2**31 - 1,
            "loop.encoder_counts must be at most 2**31 - 1 (an int32)",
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


def cohort_checks(cohort: CohortConfig) -> list[tuple[bool, str]]:
    """`[cohort]`'s own checks, as `validate` runs them: (ok, message) pairs."""
    (h_lo, h_hi), (b_lo, b_hi), (p_lo, p_hi) = (
        cohort.height_range,
        cohort.bmi_range,
        cohort.period_range,
    )
    return [
        (cohort.n >= 2, "cohort.n must be at least 2 (one to train on, one to hold out)"),
        (0 < h_lo <= h_hi, "cohort.height_range must be [low, high] with 0 < low <= high"),
        (0 < b_lo <= b_hi, "cohort.bmi_range must be [low, high] with 0 < low <= high"),
        (0 < p_lo <= p_hi, "cohort.period_range must be [low, high] with 0 < low <= high"),
        (
            PERIOD_RANGE[0] <= p_lo and p_hi <= PERIOD_RANGE[1],
            f"cohort.period_range must be within the supported {PERIOD_RANGE[0]:g}-"
            f"{PERIOD_RANGE[1]:g} s a gait cycle, got [{p_lo:g}, {p_hi:g}]",
        ),
        (cohort.mass_max > 0, "cohort.mass_max must be positive"),
        (0 <= cohort.holdout < 1, "cohort.holdout must be within [0, 1)"),
        (bool(cohort.modes), "cohort.modes must name at least one of " + ", ".join(MODES)),
        (
            set(cohort.modes) <= set(MODES),
            f"cohort.modes must be a subset of {', '.join(MODES)}, got {list(cohort.modes)}",
        ),
        (
            "schedule" not in cohort.modes or "per_patient" in cohort.modes,
            "cohort.modes: schedule is fitted to the per_patient gains: add per_patient",
        ),
        (
            cohort.robust in risk.AGGREGATES,
            f"cohort.robust must be one of {', '.join(risk.AGGREGATES)}",
        ),
        (0 < cohort.alpha <= 1, "cohort.alpha must be within (0, 1]"),
        (cohort.max_error_deg > 0, "cohort.max_error_deg must be positive"),
        (cohort.duration_s >= 0, "cohort.duration_s must be 0 (derived) or positive"),
        (
            set(cohort.schedule_features) <= set(FEATURES)
            and len(set(cohort.schedule_features)) == len(cohort.schedule_features),
            f"cohort.schedule_features must be distinct names among {', '.join(FEATURES)}",
        ),
    ]


def _worlds_checks(config: Config) -> list[tuple[bool, str]]:
    """`[uncertainty]` and `[certify]`: ranges, counts and criteria (`exojax.body.uncertainty`)."""
    u, c = config.uncertainty, config.certify
    return [
        # The support ranges against [exo]'s support on the built-in model (a user's model is
        # checked against its own bodies when its worlds are drawn, `uncertainty.check_model`).
        *uncertainty.checks(
            u, config.loop.delay_periods, None if config.model.file else config.exo
        ),
        (u.draws <= MAX_COUNT, f"uncertainty.draws must be at most {MAX_COUNT}"),
        (u.seed <= SEED_MAX, f"uncertainty.seed must be at most {SEED_MAX} (a uint32 seed)"),
        (1 <= c.draws <= MAX_COUNT, f"certify.draws must be within [1, {MAX_COUNT}]"),
        (
            -1 <= c.seed <= SEED_MAX,
            f"certify.seed must be -1 (the run's) or within [0, {SEED_MAX}]",
        ),
        (c.max_error_deg > 0, "certify.max_error_deg must be positive"),
        (
            0 <= c.subjects <= c.draws,
            "certify.subjects must be 0 (the one subject) or within [1, certify.draws]",
        ),
        (0 <= c.max_saturation <= 1, "certify.max_saturation must be a fraction within [0, 1]"),
        (c.min_gain_margin_db >= 0, "certify.min_gain_margin_db must be 0 (none) or positive"),
        (c.min_phase_margin_deg >= 0, "certify.min_phase_margin_deg must be 0 (none) or positive"),
    ]


def _tau_checks(config: Config) -> list[tuple[bool, str]]:
    """`[control] tune_derivative_tau` and its box: the exojax law (the only one with a filter),
    a box 0 < lo < hi holding derivative_tau (the search's centre), the log box."""
    control = config.control
    bounds = tuple(control.derivative_tau_bounds)
    box_ok = len(bounds) == 2 and 0 < bounds[0] < bounds[1]
    if not control.tune_derivative_tau:
        return [(box_ok, "control.derivative_tau_bounds must be [lo, hi] s with 0 < lo < hi")]
    return [
        (box_ok, "control.derivative_tau_bounds must be [lo, hi] s with 0 < lo < hi"),
        (
            control.law == "exojax",
            'control.tune_derivative_tau needs control.law = "exojax" (the ros2 law has no '
            "derivative filter)",
        ),
        (
            not box_ok or bounds[0] <= control.derivative_tau <= bounds[1],
            "control.derivative_tau must lie within control.derivative_tau_bounds (it is the "
            "search's centre) where control.tune_derivative_tau is on",
        ),
        (
            config.swarm.space == "log",
            'control.tune_derivative_tau needs swarm.space = "log" (the filter\'s box is '
            "searched in log space)",
        ),
    ]


def validate(config: Config) -> Config:
    """Reject values that would make the run meaningless; returns config unchanged.

    However the Config was built (read from TOML, or `dataclasses.replace` in Python), every
    field's type is checked against its annotation first, then every value.

    Raises:
        ConfigError: one line naming the first key at fault.
    """
    if (problem := type_problem(config)) is not None:
        raise ConfigError(problem)
    unsupported_subject = anthropometry.unsupported(config.subject)
    per_kind = {
        k: getattr(config.zn, k) for k in ("pose", "kp_start", "kp_step", "hold_kp", "hold_kd")
    }
    checks = [
        *_finite_checks(config),
        *_bound_checks(config),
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
        (
            config.control.law in pid.LAWS,
            f"control.law must be one of {', '.join(map(repr, pid.LAWS))}",
        ),
        (
            config.control.antiwindup_strategy in pid.ANTIWINDUP,
            f"control.antiwindup_strategy must be one of {', '.join(map(repr, pid.ANTIWINDUP))}",
        ),
        (
            config.control.tracking_time_constant >= 0,
            "control.tracking_time_constant must be 0 (control_toolbox's default) or positive",
        ),
        (config.control.i_clamp_min <= 0, "control.i_clamp_min must be 0 (none) or negative"),
        (config.control.i_clamp_max >= 0, "control.i_clamp_max must be 0 (none) or positive"),
        (
            config.control.u_clamp_min <= 0,
            "control.u_clamp_min must be 0 (minus the torque limit) or negative",
        ),
        (
            config.control.u_clamp_max >= 0,
            "control.u_clamp_max must be 0 (the torque limit) or positive",
        ),
        (config.control.error_deadband >= 0, "control.error_deadband must not be negative"),
        (
            tuple(config.control.reference_and_state_interfaces) in pid.INTERFACES,
            'control.reference_and_state_interfaces must be ["position"] or '
            '["position", "velocity"]',
        ),
        (
            tuple(config.control.reference_and_state_interfaces) == pid.POSITION
            or config.control.law == "ros2",
            'control.reference_and_state_interfaces = ["position", "velocity"] needs '
            'control.law = "ros2" (the exojax law differentiates the angle\'s error)',
        ),
        (
            config.loop.velocity_noise_std == 0
            or tuple(config.control.reference_and_state_interfaces) == pid.POSITION_VELOCITY,
            "loop.velocity_noise_std needs control.reference_and_state_interfaces = "
            '["position", "velocity"] (no other law reads a velocity)',
        ),
        *_tau_checks(config),
        *(
            # inf and NaN are refused by _finite_checks, first.
            (getattr(config.control, key) >= 0, f"control.{key} must be 0 (off) or positive")
            for key in ("min_gain_margin_db", "min_phase_margin_deg")
        ),
        (
            config.control.margin_floor_weight > 0,
            "control.margin_floor_weight must be positive",
        ),
        (
            0 <= config.control.max_limit_fraction < 1,
            "control.max_limit_fraction must be 0 (off) or a fraction within (0, 1)",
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
        *cohort_checks(config.cohort),
        *_horizon_checks(config),
        *_worlds_checks(config),
    ]
    for ok, message in checks:
        if not ok:
            raise ConfigError(message)
    return config
