"""A run's configuration: frozen dataclasses of scalars, read from TOML and checked strictly.

An experiment file (`experiments/*.toml`) has one table per part, each optional: `[run]` (mode,
sides, seed, backend, steps), `[subject]`, `[gait]`, `[control]` (the objective, the derivative
filter and the margin floor: `exojax.body.task.ControlConfig`), `[loop]` (the controller's rate,
delay, encoder and noise: `exojax.core.loop`), `[swarm]`, `[zn]`, `[exo]` (the built-in
exoskeleton's masses), `[model]` (a user's own MJCF and its role mapping, `[model.joints]` and
`[model.actuators]`), `[cohort]` (`python -m exojax cohort`'s patients, split and modes:
`CohortConfig`; see `exojax.cohort.patients`); its keys are the fields of the matching dataclass.
Anything unknown or mistyped is a `ConfigError` with one line naming the key, never a silent
default; so is a number that is not finite, or a horizon past `MAX_HORIZON_STEPS`. Files a config
names are relative to its folder (`load` resolves them).

- `exojax.config.schema`: the dataclasses (`Config`, `RunConfig`, `CohortConfig`), the
  constants and `default_config`.
- `exojax.config.checks`: every value's check (`validate`) and the optional packages'.
- `exojax.config.load`: TOML or JSON into a checked `Config` (`load`, `from_dict`), the files it
  names resolved, `to_dict` and `override`; `cfg.load` is the function.
- `exojax.config.build`: the model and the task a configuration describes.
"""

from exojax.config.build import build_model, build_task
from exojax.config.checks import (
    cohort_checks,
    horizon_message,
    require_gains_alone,
    require_method,
    require_mjx_impl,
    validate,
)
from exojax.config.load import (
    from_dict,
    load,
    override,
    resolve_cohort_files,
    resolve_files,
    resolve_gait_file,
    to_dict,
)
from exojax.config.schema import (
    BACKENDS,
    BUILTIN_TIMESTEP,
    FEATURES,
    MAX_HORIZON_STEPS,
    MJX_IMPLS,
    MODES,
    CohortConfig,
    Config,
    ConfigError,
    RunConfig,
    default_config,
    subject_is_default,
)

__all__ = [
    "BACKENDS",
    "BUILTIN_TIMESTEP",
    "FEATURES",
    "MAX_HORIZON_STEPS",
    "MJX_IMPLS",
    "MODES",
    "CohortConfig",
    "Config",
    "ConfigError",
    "RunConfig",
    "build_model",
    "build_task",
    "cohort_checks",
    "default_config",
    "from_dict",
    "horizon_message",
    "load",
    "override",
    "require_gains_alone",
    "require_method",
    "require_mjx_impl",
    "resolve_cohort_files",
    "resolve_files",
    "resolve_gait_file",
    "subject_is_default",
    "to_dict",
    "validate",
]
