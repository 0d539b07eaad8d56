"""The Python API for notebooks: tune a configuration, evaluate a gain set.

    import exojax
    result = exojax.tune("experiments/quick.toml")  # in a temporary directory; out=DIR keeps it
    print(result.gains.to_dict(), result.itae["total"])
    metrics = exojax.evaluate(result, "experiments/quick.toml")
    print(metrics.itae, metrics.diverged)

`exojax.tune` and `exojax.evaluate` are these functions; `python -m exojax tune` and `evaluate`
call them too.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import pathlib
import tempfile
from collections.abc import Callable

from exojax import config as cfg
from exojax.core import gainset
from exojax.runs import gains_files, jsonio


@dataclasses.dataclass(frozen=True)
class Result:
    """A finished tune: result.json's content, and where its run directory is (None where the
    tune ran in a temporary one, since removed)."""

    data: dict
    out: pathlib.Path | None = None

    @property
    def gains(self) -> gainset.GainSet:
        """The tuned gain set (3 joint kinds, or 6 joints when the sides were tuned apart), with
        each group's filter Tf where it was tuned (`[control] tune_derivative_tau`)."""
        return gainset.from_json(self.data)

    @property
    def zn_gains(self) -> gainset.GainSet:
        """The Z-N gains the swarms started from (per joint kind)."""
        return gainset.from_table(self.data["zn"], where="zn")

    @property
    def itae(self) -> dict:
        """ITAE per joint kind (or joint) and its "total", of the tuned set."""
        return dict(self.data["itae"])

    @property
    def sides(self) -> str:
        """The sides: "shared" (one gain set per joint kind) or "separate" (per joint)."""
        return self.data.get("sides", "shared")

    def to_dict(self) -> dict:
        """result.json's content (a copy; a diverged score, +inf, as None as in the file)."""

        return jsonio.json_safe(copy.deepcopy(self.data))

    @classmethod
    def load(cls, path: str | pathlib.Path) -> Result:
        """The Result of a run directory (or of its result.json)."""
        path = pathlib.Path(path)
        file = path / "result.json" if path.is_dir() else path
        return cls(json.loads(file.read_text()), file.parent)


@dataclasses.dataclass(frozen=True)
class Metrics:
    """One gain set re-simulated: metrics.json's content, the gains, and the traces."""

    data: dict
    gains: gainset.GainSet
    traces: dict = dataclasses.field(repr=False, default_factory=dict)

    @property
    def itae(self) -> dict:
        """ITAE per joint kind (or joint) and its "total"."""
        return dict(self.data["itae"])

    @property
    def diverged(self) -> bool:
        """Whether the re-simulated rollout diverged (metrics.json's "diverged")."""
        return bool(self.data.get("diverged", False))

    def to_dict(self) -> dict:
        """metrics.json's content: the metrics and the gains."""
        return dict(copy.deepcopy(self.data), gains=self.gains.to_dict())


def load_config(config: cfg.Config | str | pathlib.Path) -> cfg.Config:
    """A Config as given, or read from an experiment TOML or a run's config.json (checked)."""
    if isinstance(config, cfg.Config):
        return cfg.validate(config)
    if isinstance(config, str | pathlib.Path):
        return cfg.load(config)
    raise cfg.ConfigError(f"config must be a Config or a path, got {type(config).__name__}")


def tune(
    config: cfg.Config | str | pathlib.Path,
    out: str | pathlib.Path | None = None,
    *,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int, int, dict, float], None] | None = None,
    zn_progress: Callable[[int, int, dict], None] | None = None,
) -> Result:
    """Tune a configuration: Z-N, then the swarms; `exojax.tuning.run` with a notebook's defaults.

    Args:
        config: a Config, or the path of an experiment TOML or a run's config.json.
        out: the run directory; None tunes in a temporary one and keeps only the Result.
        resume, force: continue the run in `out`, or discard it and start over.
        progress: called after every iteration with (k, K, best ITAE per swarm, seconds).
        zn_progress: called after each joint kind's Z-N test with (done, 3, {kind: Ku}).

    Returns:
        The Result (result.json's content).
    """
    from exojax import tuning  # noqa: PLC0415  (jax, MuJoCo: only once a tune runs)

    config = load_config(config)
    report = {"progress": progress, "zn_progress": zn_progress}
    if out is None:
        with tempfile.TemporaryDirectory(prefix="exojax-tune-") as tmp:
            return Result(tuning.run(config, pathlib.Path(tmp) / "run", **report))
    out = pathlib.Path(out)
    return Result(tuning.run(config, out, resume=resume, force=force, **report), out)


def evaluate(
    gains,
    config: cfg.Config | str | pathlib.Path,
    backend: str = "mujoco",
    *,
    subject_from: str | None = None,
    height: float | None = None,
    mass: float | None = None,
    period: float | None = None,
) -> Metrics:
    """Re-simulate one gain set over the configuration's horizon (the C engine by default).

    Gains that record the subject they were tuned for (a result.json, gains.yaml or Result of
    this version, a cohort patient's) are simulated for it, whatever the config's subject; a
    config, height, mass or period that contradicts it is refused, unless `subject_from` is
    "config" (`exojax.runs.gains_files.subject_for`, as `exojax evaluate` decides).

    Args:
        gains: a GainSet, a Result, the path of a gains file (result.json, `{"gains": ...}`,
            gains.yaml), a table `{"hip": {"kp", "ki", "kd"}, ...}` (or per joint), or an array
            (3, 3) or (6, 3).
        config: a Config, or the path of an experiment TOML or a run's config.json.
        backend: "mujoco" or "mjx".
        subject_from: "gains" (the default where the gains record a subject) or "config".
        height, mass, period: the config's subject and gait period, replaced (m, kg, s).

    Returns:
        The Metrics (metrics.json's content, the gain set and the traces); metrics.json names
        what the gains record ("gains_subject") and whose subject was simulated
        ("subject_from").

    Raises:
        GainsError: a subject that contradicts the gains' (one line, naming both).
    """
    from exojax import evaluation  # noqa: PLC0415

    gain_set = gains_files.coerce(gains)
    chosen = subject_of(
        gains,
        load_config(config),
        subject_from=subject_from,
        height=height,
        mass=mass,
        period=period,
    )
    report, traces = evaluation.simulate(chosen.config, gain_set, backend)
    report.update(chosen.record())
    return Metrics(report, gain_set, traces)


def subject_of(gains, config: cfg.Config, **choice) -> gains_files.Subjected:
    """`gains_files.subject_for` of gains as `evaluate` takes them (a path, a Result, file
    content as a dict; a GainSet or an array records no subject)."""
    if isinstance(gains, str | pathlib.Path):
        recorded, name = gains_files.load_made_for(gains), str(gains)
    else:
        raw = gains.data if isinstance(gains, Result) else gains
        recorded, name = gains_files.made_for(raw), "the gains"
    return gains_files.subject_for(config, recorded, gains_name=name, **choice)
