"""Reading a configuration: TOML (or a run's `config.json`) into a checked `Config`.

Every table and key is checked against its dataclass (`_section`, `_check_value`): anything
unknown or mistyped is a `ConfigError` with one line naming the key, then the whole is
validated (`exojax.config.checks.validate`). Files a config names are made absolute from its
folder (`resolve_files`). `to_dict` writes a config back as `from_dict` reads it, `override`
applies the command line's changes.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import tomllib
import typing

from exojax.body import gait_file
from exojax.body.model import ModelSource
from exojax.config.checks import validate
from exojax.config.schema import Config, ConfigError
from exojax.core.joints import JOINT_NAMES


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
        gait_file.GaitError: its contents fail a check, plausibility with `[gait]`'s period and
            check keys included (joint ranges are checked with the model).
    """
    if not config.gait.file:
        return config
    path = pathlib.Path(config.gait.file).expanduser()
    path = (path if path.is_absolute() else pathlib.Path(folder) / path).resolve()
    if not path.is_file():
        raise ConfigError(f"gait.file not found: {path}")
    gait_file.read_cycle(path, gait=config.gait)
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
