"""A tune's run directory: the refusals before anything is written, what a run records there, and
its outputs (result.json, history.json, gains.yaml for ros2_control's pid_controller -- its
content is `exojax.runs.export`'s -- and convergence.png).

The lifecycle itself (refuse, force, resume, checkpoint) is `exojax.runs.lifecycle.RunDir`'s; this
module names a tune's files and adds what a tune's resume must match. Every refusal is a
`RunError`, one line for the user, raised before a file is touched.
"""

from __future__ import annotations

import hashlib
import json
import pathlib

from exojax import config as cfg
from exojax.engines.choice import Choice
from exojax.runs import export, jsonio, lifecycle
from exojax.runs.lifecycle import (
    RunError as RunError,  # the refusals' type, where callers look for it
)

RUN_FILES = (
    "run.json",
    "config.json",
    "zn.json",
    "history.json",
    "result.json",
    "gains.yaml",
    "convergence.png",
    "checkpoints",
)


def directory(out: pathlib.Path) -> lifecycle.RunDir:
    """A tune's run directory: its files, resumable once it holds config.json."""
    return lifecycle.RunDir(out, RUN_FILES, kind="run", resume_from="config.json")


def check(out: pathlib.Path, resume: bool, force: bool) -> None:
    """Refuse to overwrite a run unless asked; checked before anything is written."""
    directory(out).check(resume, force)


def _stored(out: pathlib.Path, name: str) -> dict:
    return directory(out).read_json(name)


def started_backend(out: pathlib.Path) -> str | None:
    """The engine a run directory's run was started on (None for a new run)."""
    return _stored(out, "run.json").get("backend") if (out / "run.json").exists() else None


def without_backend(config_dict: dict) -> dict:
    """A configuration's dict less its engine: what a resumed or reused run must match."""
    run = config_dict.get("run")
    if not isinstance(run, dict):
        return config_dict
    return {**config_dict, "run": {k: v for k, v in run.items() if k != "backend"}}


def matches(stored: dict, config: cfg.Config) -> bool:
    """Whether a run's stored config.json is `config`, the engine aside. The stored one is read
    through `config.from_dict` first, so a key added since it was written (`run.sides`) takes its
    default, as it did for that run."""
    return difference(stored, config) is None


def difference(stored: dict, config: cfg.Config) -> str | None:
    """Where a run's stored config.json and `config` first differ, the engine aside, as
    `swarm.particles: 30 in the run, 8 now`; None where they match (`matches`)."""
    try:
        stored = cfg.to_dict(cfg.from_dict(stored))
    except (cfg.ConfigError, TypeError) as err:
        return f"its config.json does not read as a configuration ({err})"
    current = without_backend(json.loads(json.dumps(cfg.to_dict(config))))
    return _first_difference(without_backend(json.loads(json.dumps(stored))), current)


_ABSENT = object()


def _first_difference(then, now, key: str = "") -> str | None:
    """The first dotted key (in the configuration's order) whose value differs, with both."""
    if isinstance(then, dict) and isinstance(now, dict):
        for name in [*now, *(k for k in then if k not in now)]:
            found = _first_difference(
                then.get(name, _ABSENT), now.get(name, _ABSENT), f"{key}.{name}" if key else name
            )
            if found is not None:
                return found
        return None
    if then == now:
        return None
    return f"{key or 'the configuration'}: {_shown(then)} in the run, {_shown(now)} now"


def _shown(value) -> str:
    if value is _ABSENT:
        return "absent"
    return value if isinstance(value, str) else json.dumps(value)


def check_resume(out: pathlib.Path, config: cfg.Config, choice: Choice) -> None:
    """Refuse a resume that would not continue the run in `out`. Writes nothing.

    Raises:
        RunError: another configuration, the other engine, or an input file (the gait CSV, the
            MJCF, the cohort's patients) whose content changed since the run started.
    """
    differs = difference(_stored(out, "config.json"), config)
    if differs is not None:
        raise RunError(
            f"{out} was started with another configuration ({differs}); resume it with the "
            "same config and options, or --force to start over"
        )
    # config.json names the input files by path only: their content must be the same too. A run
    # recorded before a file was digested has no entry for it, and is not refused for it.
    stored = _stored(out, "run.json").get("inputs", {}) if (out / "run.json").exists() else {}
    for path, digest in input_digests(config).items():
        if stored.get(path, digest) != digest:
            raise RunError(
                f"{path} has changed since the run in {out} started: restore it, or --force "
                "to start over"
            )
    # float32 MJX and the float64 C engine take different paths: a resume on the other
    # engine would not end where the run would have.
    started_on = started_backend(out)
    if started_on not in (None, choice.backend):
        raise RunError(f"{out} was tuned on {started_on}; resume it there (--backend {started_on})")


def record(out: pathlib.Path, config: cfg.Config, choice: Choice) -> None:
    """A new run's record in `out` (which exists): config.json, and run.json (the engine, why,
    the predicted seconds and the digests of the input files)."""
    (out / "config.json").write_text(json.dumps(cfg.to_dict(config), indent=2) + "\n")
    run_info = {"backend": choice.backend, "why": choice.reason}
    if choice.predicted_s:
        run_info["predicted_s"] = choice.predicted_s
    if inputs := input_digests(config):
        run_info["inputs"] = inputs
    (out / "run.json").write_text(json.dumps(run_info, indent=2) + "\n")


def input_digests(config: cfg.Config) -> dict:
    """{path: sha256} of the files a configuration reads: its gait CSV, its MJCF and a cohort's
    patients (`[cohort] file` and `holdout_file`)."""
    named = (config.gait.file, config.model.file, config.cohort.file, config.cohort.holdout_file)
    paths = [p for p in named if p]
    return {p: hashlib.sha256(pathlib.Path(p).read_bytes()).hexdigest() for p in paths}


def write(out: pathlib.Path, result: dict, history: dict) -> None:
    """A finished run's outputs in `out`: history.json, result.json, gains.yaml, convergence.png."""
    jsonio.write_json(out / "history.json", history)
    jsonio.write_json(out / "result.json", result)
    export.warn(out / "gains.yaml", export.write_robot_file(out / "gains.yaml", result))
    from exojax.runs import plots  # noqa: PLC0415  (matplotlib only once a run has finished)

    plots.convergence(history, out / "convergence.png")
