"""Re-simulate one gain set and report its metrics and traces (`python -m exojax evaluate`).

A shared gain set (3 joint kinds) is reported per kind, left and right pooled as the objective
pools them; a separate one (6 joints) per joint. Gains are read and checked by
`exojax.runs.gains_files` and `exojax.core.gainset`.
"""

from __future__ import annotations

import pathlib

import numpy as np

from exojax.config import Config, ConfigError, build_task
from exojax.control import margins
from exojax.core import gainset, metrics
from exojax.core.joints import JOINT_NAMES
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.runs import gains_files, jsonio

# The engines one gain set is re-simulated on ("auto" chooses for a tune's many rollouts, not here).
EVALUATION_BACKENDS = ("mujoco", "mjx")


def simulate(config: Config, gains, backend: str = "mujoco") -> tuple[dict, dict]:
    """(metrics, traces) of one gain set over the configured horizon.

    Args:
        config: the run's configuration (model, gait, horizon, controller).
        gains: a `GainSet`, or an array (3, 3) or (6, 3).
        backend: "mujoco" (the C engine) or "mjx".

    Returns:
        metrics.json's content (per joint kind, or per joint for a separate set, ITAE with its
        "total", "diverged": true where the rollout diverged, the "subject" simulated
        (`gains_files.subject_block`) and the user's "model_file" where one, the stability
        "margins" per group and their "margin_flags", see `exojax.control.margins`) and the
        traces.

    Raises:
        ConfigError: a backend other than "mujoco" or "mjx" (before anything runs).
    """
    if not isinstance(backend, str) or backend not in EVALUATION_BACKENDS:
        raise ConfigError(
            f"backend must be one of {', '.join(map(repr, EVALUATION_BACKENDS))}, got {backend!r}"
        )
    gain_set = gains_files.coerce(gains)
    task = build_task(config)
    if backend == "mjx":
        from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

        tr = rollout_mjx.traces(task, gain_set.values)
    else:
        tr = rollout_mujoco.traces(task, gain_set.values)
    point = rollout_mujoco.ankle_point_error(task, tr["q"])
    separate = gain_set.sides == "separate"
    report = metrics.trace_metrics(tr["t"], tr["qref"], tr["q"], tr["tau"], point, separate)
    report["itae"]["total"] = float(sum(report["itae"][k] for k in gain_set.names))
    # The integral of (u / u_max)^2 dt, what objective "itae+effort" weighs (legs summed per kind).
    effort = tr["effort"] if separate else metrics.per_kind(tr["effort"])
    report["effort_s"] = gainset.named(effort, total=True)
    if not np.all(np.isfinite(tr["itae"])):
        report["diverged"] = True
    if separate:
        report["sides"] = "separate"
    # Which model was simulated: --height and --mass may replace the run's own subject. The
    # "subject" block (`gains_files.subject_block`) names it for the user's model file too.
    if config.model.file:
        report["model_file"] = config.model.file
    report["subject"] = gains_files.subject_block(config, gain_set.sides)
    # The set's stability margins: each joint's loop linearised at poses of the gait.
    report["margins"] = margins.of_task(task, gain_set, config.gait.period, config.zn)
    report["margin_flags"] = margins.flags(report["margins"])
    report["backend"] = backend
    report["steps"] = int(task.steps)
    report["dt"] = task.dt
    return report, tr


def write(out: pathlib.Path, report: dict, tr: dict, gains) -> None:
    """metrics.json (the report and the gains) and traces.npz into `out`."""
    gain_set = gains_files.coerce(gains)
    out.mkdir(parents=True, exist_ok=True)
    report = dict(report, gains=gain_set.to_dict())
    # Strict JSON: a non-finite metric of a diverged rollout is null, as in result.json.
    jsonio.write_json(out / "metrics.json", report)
    np.savez(
        out / "traces.npz",
        t=tr["t"],
        qref=tr["qref"],
        q=tr["q"],
        ctrl=tr["ctrl"],
        tau=tr["tau"],
        joint_names=np.array(JOINT_NAMES),
        qpos0=tr["qpos0"],
        qvel0=tr["qvel0"],
    )
