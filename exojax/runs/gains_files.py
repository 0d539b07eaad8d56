"""Gains files read from a path: JSON (result.json, `{"gains": ...}`, metrics.json, the file of
`exojax cohort predict`) or the robot's gains.yaml (`exojax.runs.export`).

The parsing of their content is pure (`exojax.core.gainset.from_json`, `export.from_yaml`,
`made_for`); this module reads the file and tells an error with the file it is in.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

from exojax.core import gainset
from exojax.core.gainset import GainsError
from exojax.runs import export

# The model a subject block names where it is exojax's own (scaled by height and mass).
BUILT_IN = "built-in"
# `exojax evaluate --subject-from`: whose subject a gains file is simulated for.
SUBJECT_FROM = ("gains", "config")
_UNITS = {"height": "m", "mass": "kg", "period": "s"}


def subject_block(config, sides: str) -> dict:
    """The "subject" block result.json, gains.yaml (its `exojax:` block) and metrics.json hold:
    whom the gains were tuned for, or simulated.

    Args:
        config: the run's configuration (`exojax.config.Config`).
        sides: "shared" or "separate".

    Returns:
        {"height" (m), "mass" (kg), "period" (the gait's, s), "sides", "model"}: "model" is
        "built-in", or the user's MJCF path (then height and mass are null: the file is used as
        written) with its "model_sha256" (`run_dir.input_digests`).
    """
    from exojax.runs import run_dir  # noqa: PLC0415  (hashlib, only for a model file)

    own = config.model.file
    block = {
        "height": None if own else float(config.subject.height),
        "mass": None if own else float(config.subject.mass),
        "period": float(config.gait.period),
        "sides": sides,
        "model": own or BUILT_IN,
    }
    if own:
        block["model_sha256"] = run_dir.input_digests(config)[own]
    return block


def made_for(raw) -> dict:
    """Whom a gains file's gains were tuned (or predicted) for, as far as it records it.

    Read from the "subject" block (`subject_block`) of a result.json, of a gains.yaml's
    `exojax:` block and of metrics.json's "gains_subject" (metrics.json's own "subject" is the
    one it simulated); and from the older form of `exojax cohort predict`'s file: its "subject"
    {"height", "mass"} and "period" beside the "schedule".

    Args:
        raw: the file's content.

    Returns:
        {"height", "mass", "period"} that the file holds (m, kg, s), with "sides", "model" and
        "model_sha256" where it holds a subject block (a tuned subject: `subject_for` holds an
        evaluation to it); {} for a file that records none (an older result.json, hand-written
        gains, an older metrics.json).

    Raises:
        GainsError: one of them that is not a positive finite number, or a malformed block.
    """
    if not isinstance(raw, dict):
        return {}
    if "gains_subject" in raw:  # metrics.json: what its gains were tuned for, or null
        recorded = raw["gains_subject"]
        if recorded is None:
            return {}
        if isinstance(recorded, dict) and "model" not in recorded:
            return _predicted(recorded, "gains_subject")
        return _block(recorded, "gains_subject")
    info, where = export.exojax_keys(raw)
    if info is not None and "subject" in info:  # gains.yaml
        return _block(info["subject"], f"{where}.subject")
    subject = raw.get("subject")
    if isinstance(subject, dict) and "model" in subject:  # result.json
        return _block(subject, "subject")
    if "schedule" not in raw:
        return {}
    # The older file of `exojax cohort predict`.
    subject = raw.get("subject", {})
    if not isinstance(subject, dict):
        raise GainsError(f'"subject" must be {{"height": m, "mass": kg}}, got {subject!r}')
    found = _predicted(subject, "subject")
    if "period" in raw:
        found["period"] = _positive("period", raw["period"])
    return found


def _predicted(subject: dict, where: str) -> dict:
    """{"height", "mass", "period"} of those `subject` holds, each a positive number."""
    if not isinstance(subject, dict):
        raise GainsError(f'"{where}" must be {{"height": m, "mass": kg}}, got {subject!r}')
    keys = ("height", "mass", "period")
    return {k: _positive(f"{where}.{k}", subject[k]) for k in keys if k in subject}


def _block(block, where: str) -> dict:
    """A subject block read back: its numbers checked (height and mass may be null, for a
    model file), "sides", "model" and "model_sha256" strings."""
    if not isinstance(block, dict) or not isinstance(block.get("model"), str):
        raise GainsError(
            f'{where} must be {{"height", "mass", "period", "sides", "model"}}, got {block!r}'
        )
    found = {
        k: _positive(f"{where}.{k}", block[k])
        for k in ("height", "mass", "period")
        if block.get(k) is not None
    }
    for key in ("sides", "model", "model_sha256"):
        if key in block:
            if not isinstance(block[key], str):
                raise GainsError(f"{where}.{key} must be a string, got {block[key]!r}")
            found[key] = block[key]
    return found


@dataclasses.dataclass(frozen=True)
class Subjected:
    """`subject_for`'s decision: the config to simulate and how it came to be."""

    config: object  # the `exojax.config.Config` to simulate
    taken: dict  # {"height", "mass", "period"} taken from the gains file (for the user's line)
    recorded: dict  # `made_for` of the gains ({} where they record no subject)
    subject_from: str | None  # "gains" or "config" where the gains record a subject, else None
    notice: str | None = None  # one line for stderr: the config's subject simulated deliberately

    def record(self) -> dict:
        """metrics.json's keys of the decision: "gains_subject" (what the gains record, null
        where nothing) and "subject_from" (where they record a subject)."""
        out = {"gains_subject": dict(self.recorded) or None}
        if self.subject_from is not None:
            out["subject_from"] = self.subject_from
        return out


def subject_for(
    config,
    recorded: dict,
    *,
    height: float | None = None,
    mass: float | None = None,
    period: float | None = None,
    subject_from: str | None = None,
    gains_name: str = "",
) -> Subjected:
    """The config a gain set is simulated in, given whom the gains were made for.

    Gains that record a tuned subject (`made_for` with "model": result.json, gains.yaml) are
    simulated for it, the config's subject replaced (`--subject-from gains`, the default); a
    contradiction is refused: a flag (`height`, `mass`, `period`) that differs from it, a
    config that names another subject than the default one (a cohort's config names the default
    subject, its patients aside), or another model. `subject_from="config"` simulates the
    config's subject and the flags' deliberately, and says so (`notice`). Gains of the older
    `cohort predict` form are simulated for their patient, the flags winning over it; gains that
    record nothing, in the config as the flags change it.

    Raises:
        GainsError: a contradiction, named with both values and the way out; or
            `subject_from="gains"` for gains that record no subject.
    """
    from exojax import config as cfg  # noqa: PLC0415

    if subject_from not in (None, *SUBJECT_FROM):
        raise GainsError(
            f"subject_from must be one of {', '.join(map(repr, SUBJECT_FROM))}, "
            f"got {subject_from!r}"
        )
    flags = {
        k: v for k, v in (("height", height), ("mass", mass), ("period", period)) if v is not None
    }
    recorded = {k: v for k, v in recorded.items() if v is not None}  # a block's null height
    tuned = "model" in recorded
    if not recorded:
        if subject_from == "gains":
            raise GainsError(
                f"{_at(gains_name)}the gains record no subject to simulate: drop "
                "--subject-from gains"
            )
        return Subjected(cfg.override(config, **flags), {}, {}, None)
    if subject_from == "config":
        simulated = cfg.override(config, **flags)
        ours = _values(simulated)
        differs = {k: v for k, v in recorded.items() if k in ours and not _same(v, ours[k])}
        theirs = _text({k: recorded[k] for k in ours if k in recorded}) or recorded.get("model", "")
        of = f"of {gains_name} " if gains_name else ""
        notice = (
            f"simulating the config's subject ({_text(ours)}), not the one the gains {of}were "
            f"made for ({theirs}), as --subject-from config asks"
            if differs or _model_differs(simulated, recorded)
            else None
        )
        return Subjected(simulated, {}, recorded, "config", notice)
    # A model.file is used as written: height and mass do not apply to it.
    applies = ("period",) if config.model.file else ("height", "mass", "period")
    if not tuned and subject_from is None:  # the older `cohort predict` file: the flags win
        taken = {k: v for k, v in recorded.items() if k in applies and k not in flags}
        return Subjected(cfg.override(config, **{**flags, **taken}), taken, recorded, None)
    clashes = []
    model_clash = _model_differs(config, recorded) if tuned else None
    if model_clash:
        clashes.append(model_clash)
    ours = _values(config)
    # An explicit --subject-from gains takes the gains' subject over the config's, not a flag's.
    stated = _stated(config) if subject_from is None else set()
    theirs = {}
    for key in applies:
        if key not in recorded:
            continue
        if key in flags and not _same(flags[key], recorded[key]):
            clashes.append(f"--{key} {flags[key]:g} {_UNITS[key]}")
        elif key not in flags and key in stated and not _same(ours[key], recorded[key]):
            theirs[key] = ours[key]
    if theirs:
        clashes.append(f"the config's {_text(theirs)}")
    if clashes:
        made = _text(recorded)
        given = [f"--{k}" for k in applies if k in recorded and k in flags]
        given = [g for g in given if any(c.startswith(g + " ") for c in clashes)]
        if model_clash:
            way = "pass --config with the model they were tuned on, or --subject-from config"
        elif given:
            way = (
                f"drop {' and '.join(given)} to simulate the gains' subject, or pass "
                "--subject-from config to simulate the one given deliberately"
            )
        else:
            way = (
                "pass --subject-from gains to simulate the gains' subject, or --subject-from "
                "config to simulate the config's deliberately"
            )
        raise GainsError(
            f"{_at(gains_name)}the gains were made for {made or recorded.get('model')}, but "
            f"{'; '.join(clashes)}: {way}"
        )
    taken = {k: recorded[k] for k in applies if k in recorded and not _same(ours[k], recorded[k])}
    return Subjected(cfg.override(config, **{**flags, **taken}), taken, recorded, "gains")


def _values(config) -> dict:
    """{"height", "mass", "period"} a config simulates (height and mass only for the built-in
    model)."""
    if config.model.file:
        return {"period": config.gait.period}
    return {
        "height": config.subject.height,
        "mass": config.subject.mass,
        "period": config.gait.period,
    }


def _stated(config) -> set:
    """What of the subject a config names otherwise than the defaults: only that can contradict
    the gains (every config, a cohort's too, holds the default subject unless told another)."""
    from exojax import config as cfg  # noqa: PLC0415

    default = cfg.Config()
    stated = set()
    if config.subject.height != default.subject.height:
        stated.add("height")
    if config.subject.mass != default.subject.mass:
        stated.add("mass")
    if config.gait.period != default.gait.period:
        stated.add("period")
    return stated


def _model_differs(config, recorded: dict) -> str | None:
    """How the config's model differs from the one the gains were tuned on; None where the
    same (a model file by its content, wherever it now lies) or where the gains name none."""
    model = recorded.get("model")
    if model is None:
        return None
    own = config.model.file
    if model == BUILT_IN:
        return f"the config drives model.file {own}, not the built-in model" if own else None
    if not own:
        return f"the config drives the built-in model, not model.file {model}"
    from exojax.runs import run_dir  # noqa: PLC0415

    digest = run_dir.input_digests(config)[own]
    if recorded.get("model_sha256") not in (None, digest):
        return f"model.file {own} is not the file {model} they were tuned on (its sha256 differs)"
    return None


def _at(name: str) -> str:
    return f"{name}: " if name else ""


def _same(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=0.0)


def _text(values: dict) -> str:
    """`height 1.62 m, mass 58 kg, period 1.8 s`."""
    return ", ".join(f"{k} {v:g} {_UNITS[k]}" for k, v in values.items() if k in _UNITS)


def _positive(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GainsError(f"{where} must be a number, got {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise GainsError(f"{where} must be a positive finite number, got {value!r}")
    return float(value)


def _content(path: pathlib.Path):
    """A gains file's parsed content (JSON, or YAML for .yaml and .yml)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise GainsError(f"gains file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as err:
        raise GainsError(f"cannot read gains file {path}: {err}") from None
    if _is_yaml(path):
        import yaml  # noqa: PLC0415  (only a YAML gains file pays for it)

        try:
            return yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise GainsError(f"malformed YAML in {path}: {' '.join(str(err).split())}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise GainsError(f"malformed JSON in {path}: {err}") from None


def _is_yaml(path: pathlib.Path) -> bool:
    return path.suffix in (".yaml", ".yml")


@dataclasses.dataclass(frozen=True, eq=False)
class RobotGainSet(gainset.GainSet):
    """A gain set read from a robot file (gains.yaml), with what the file says of the controller
    beyond the gains (`export.robot_settings`): `exojax.evaluation` simulates it or refuses."""

    robot: dict | None = None
    source: str = ""  # the file, for messages


def load(path: str | pathlib.Path) -> gainset.GainSet:
    """The gain set of a file: JSON (result.json, `{"gains": ...}`) or gains.yaml (.yaml, .yml);
    a gains.yaml's is a `RobotGainSet`, carrying the file's controller settings."""
    path = pathlib.Path(path)
    raw = _content(path)
    try:
        if not _is_yaml(path):
            return gainset.from_json(raw)
        gain_set = export.from_yaml(raw)
        return RobotGainSet(gain_set.values, export.robot_settings(raw), str(path))
    except GainsError as err:  # the content's error, told with the file it is in
        raise GainsError(f"{path}: {err}") from None


def load_made_for(path: str | pathlib.Path) -> dict:
    """`made_for` of a gains file (JSON, or a gains.yaml whose `exojax:` block names it).

    Raises:
        GainsError: the file cannot be read, or one of its values is bad (told with the file).
    """
    path = pathlib.Path(path)
    raw = _content(path)
    try:
        return made_for(raw)
    except GainsError as err:
        raise GainsError(f"{path}: {err}") from None


def coerce(gains) -> gainset.GainSet:
    """`exojax.core.gainset.coerce`, and the path of a gains file (`load`)."""
    if isinstance(gains, str | pathlib.Path):
        return load(gains)
    return gainset.coerce(gains)
