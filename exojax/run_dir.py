"""A run directory: the refusals before anything is written, what a run records there, and
its outputs (result.json, history.json, gains.yaml for ros2_control, convergence.png).

Every refusal is a `RunError`, one line for the user, raised before a file is touched.
"""

from __future__ import annotations

import json
import math
import pathlib
import shutil

from exojax import JOINT_KINDS
from exojax import config as cfg
from exojax.engine_choice import Choice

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


class RunError(ValueError):
    """A run directory that cannot be used as asked; one line for the user."""


def check(out: pathlib.Path, resume: bool, force: bool) -> None:
    """Refuse to overwrite a run unless asked; checked before anything is written."""
    holds_run = out.exists() and any((out / f).exists() for f in RUN_FILES)
    if resume and force:
        raise RunError("--resume and --force contradict each other: choose one")
    if resume and not (out / "config.json").exists():
        raise RunError(f"nothing to resume in {out}: it holds no run")
    if holds_run and not (resume or force):
        raise RunError(
            f"{out} already holds a run: pass --resume to continue it or --force to start over"
        )
    if out.exists() and not out.is_dir():
        raise RunError(f"{out} exists and is not a directory")


def _stored(out: pathlib.Path, name: str) -> dict:
    try:
        value = json.loads((out / name).read_text())
    except (OSError, ValueError) as err:
        raise RunError(f"cannot resume {out}: its {name} is unreadable ({err})") from None
    if not isinstance(value, dict):
        raise RunError(f"cannot resume {out}: its {name} is not a JSON object")
    return value


def started_backend(out: pathlib.Path) -> str | None:
    """The engine a run directory's run was started on (None for a new run)."""
    return _stored(out, "run.json").get("backend") if (out / "run.json").exists() else None


def without_backend(config_dict: dict) -> dict:
    """A configuration's dict less its engine: what a resumed or reused run must match."""
    run = config_dict.get("run")
    if not isinstance(run, dict):
        return config_dict
    return {**config_dict, "run": {k: v for k, v in run.items() if k != "backend"}}


def prepare(
    out: pathlib.Path,
    config: cfg.Config,
    choice: Choice,
    resume: bool,
    force: bool,
) -> None:
    if resume:
        stored = without_backend(_stored(out, "config.json"))
        if stored != without_backend(json.loads(json.dumps(cfg.to_dict(config)))):
            raise RunError(
                f"{out} was started with another configuration; resume it with the "
                "same config and options, or --force to start over"
            )
        # float32 MJX and the float64 C engine take different paths: a resume on the other
        # engine would not end where the run would have.
        started_on = started_backend(out)
        if started_on not in (None, choice.backend):
            raise RunError(
                f"{out} was tuned on {started_on}; resume it there (--backend {started_on})"
            )
        return
    if force:
        for name in RUN_FILES:
            path = out / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(cfg.to_dict(config), indent=2) + "\n")
    run_info = {"backend": choice.backend, "why": choice.reason}
    if choice.predicted_s:
        run_info["predicted_s"] = choice.predicted_s
    (out / "run.json").write_text(json.dumps(run_info, indent=2) + "\n")


def json_safe(value):
    """Non-finite floats (a diverged score is +inf) as null: strict JSON has no Infinity."""
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def ros2_gains(result: dict) -> dict:
    """ros2_control's `gains: {joint: {p, i, d}}` block for the six joints."""
    gains = {}
    for side in ("l", "r"):
        for kind in JOINT_KINDS:
            g = result["gains"][kind]
            gains[f"{kind}_{side}"] = {"p": g["kp"], "i": g["ki"], "d": g["kd"]}
    return {"joint_trajectory_controller": {"ros__parameters": {"gains": gains}}}


def write(out: pathlib.Path, result: dict, history: dict) -> None:
    import yaml  # noqa: PLC0415

    (out / "history.json").write_text(json.dumps(json_safe(history), indent=2) + "\n")
    (out / "result.json").write_text(json.dumps(json_safe(result), indent=2) + "\n")
    header = (
        f"# PID gains tuned by exojax ({result['method']}, {result['iterations']} "
        f"iterations x {result['particles']} particles, seed {result['seed']}).\n"
    )
    (out / "gains.yaml").write_text(header + yaml.safe_dump(ros2_gains(result), sort_keys=False))
    from exojax import plots  # noqa: PLC0415  (matplotlib only once a run has finished)

    plots.convergence(history, out / "convergence.png")
