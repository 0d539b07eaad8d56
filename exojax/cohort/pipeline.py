"""`python -m exojax cohort`: a clinic's patients tuned in one batch, one gain set robust across
them, a gain schedule for patients not yet seen, and all three judged on held-out patients.

Stages:
1. plan: the patients (`[cohort]`: a CSV or sampled) and their split, each patient's config and
   the one horizon, all checked before a file is written (`plan`);
2. Z-N for every scenario (the default subject, the training and the held-out patients), all
   searches in lockstep (`zn.run_zn_many`), each kept in patients/<id>/zn.json;
3. one `exojax.tuning.loop` batch: every scenario's own tune (`per_patient`; the held-out
   patients' only as the reference) and the robust set over the training patients, all scored
   in one engine call per iteration and checkpointed every iteration;
4. the schedule, fitted to the training patients' own gains, each gain's model chosen by
   leave-one-out cross-validation (`exojax.cohort.schedule`);
5. on every held-out patient, on the C engine, each method's ITAE and Table 5's metrics
   (`exojax.cohort.heldout`), and the outputs (`exojax.cohort.report`).

Every patient runs for the same duration, so that ITAE (an integral over time) compares across
patients and one batch holds them all: `[run] steps` where set, else `[cohort] duration_s`, else
the gait's cycles times the longest period in the cohort. A shorter-period patient then walks a
few more cycles than `[gait] cycles`.

Held-out patients are never scored for the robust set or the schedule: the robust run's
scenarios are the training patients', its Z-N centre theirs, and its key its own; a run's result
never depends on the others of its batch (`exojax.tuning.loop`), so changing who is held out changes
neither (a test holds it).
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from collections.abc import Callable

import numpy as np

from exojax import config as cfg
from exojax import zn
from exojax.cohort import heldout as cohort_heldout
from exojax.cohort import patients as cohort_patients
from exojax.cohort import schedule as cohort_schedule
from exojax.cohort.patients import DEFAULT_ID, CohortError, Patient, patient_seed
from exojax.control import margin_floor
from exojax.core import gainset
from exojax.engines import choice as engine_choice
from exojax.runs import lifecycle, lock, run_dir
from exojax.tuning import loop as tuning_loop
from exojax.tuning import zn_stage as zn_record

# What a cohort run writes: a tune's record of the run (config.json, run.json, the checkpoints)
# and its own outputs. One of them present means the directory holds a cohort; --force removes
# exactly these.
FILES = (
    "config.json",
    "run.json",
    "checkpoints",
    "cohort.json",
    "schedule.json",
    "report.md",
    "patients",
    "robust",  # the robust set's gains.yaml
    "gains_vs_subject.png",
    "heldout_ratio.png",
)


def directory(out: pathlib.Path) -> lifecycle.RunDir:
    """A cohort's run directory: its files, resumable once it holds config.json."""
    return lifecycle.RunDir(out, FILES, kind="cohort", resume_from="config.json")


@dataclasses.dataclass(frozen=True)
class Plan:
    """A cohort run, checked: the base config, the scenarios (default subject first, then the
    training and the held-out patients, each in id order) and each one's config."""

    config: cfg.Config
    train: tuple[Patient, ...]
    held_out: tuple[Patient, ...]
    default: Patient
    configs: dict  # id -> the patient's Config (its subject, period, the cohort's horizon)
    steps: int
    duration_s: float

    @property
    def scenarios(self) -> tuple[Patient, ...]:
        return (self.default, *self.train, *self.held_out)

    def index(self, patient_id: str) -> int:
        return [p.id for p in self.scenarios].index(patient_id)


def _read(path: str) -> list[Patient]:
    try:
        # utf-8-sig, as gait files are read: a spreadsheet's "CSV UTF-8" export starts with a
        # byte-order mark, which would otherwise become part of the first column's name.
        text = pathlib.Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as err:
        raise CohortError(f"cannot read {path}: {err}") from None
    return cohort_patients.read_csv(text, path)


def patient_config(config: cfg.Config, patient: Patient, steps: int, sides: str) -> cfg.Config:
    """The config of one patient: its subject and gait period, the cohort's horizon and sides."""
    period = config.gait.period if patient.period is None else patient.period
    config = dataclasses.replace(config, gait=dataclasses.replace(config.gait, period=period))
    return cfg.override(config, height=patient.height, mass=patient.mass, steps=steps, sides=sides)


def plan(config: cfg.Config) -> Plan:
    """Everything a cohort run needs, checked before any write.

    Raises:
        CohortError: bad patients (see `cohort_patients`), too few for the schedule, or a
            patient the rest of the config cannot take (a user's MJCF is used as written).
    """
    cohort = config.cohort
    patients = _read(cohort.file) if cohort.file else cohort_patients.sample(cohort)
    held = _read(cohort.holdout_file) if cohort.holdout_file else None
    train, held_out = cohort_patients.split(patients, cohort, held)
    sides = cohort_patients.sides_of([*train, *held_out], config.run.sides)
    default = Patient(DEFAULT_ID, config.subject.height, config.subject.mass, config.gait.period)
    periods = [p.period or config.gait.period for p in (default, *train, *held_out)]
    duration = cohort.duration_s or config.gait.cycles * max(periods)
    dt = cfg.build_model(config).opt.timestep
    if not config.run.steps:
        # The cohort's own horizon (its longest period x the gait's cycles, or duration_s):
        # refused here in its own words, before a patient's config would refuse run.steps.
        what = "cohort.duration_s" if cohort.duration_s else "gait.cycles x the longest period"
        if (why := cfg.horizon_message(what, duration / dt, dt)) is not None:
            raise CohortError(why)
    steps = config.run.steps or round(duration / dt)
    if "schedule" in cohort.modes and len(train) < 1 + len(cohort.schedule_features):
        raise CohortError(
            f"the schedule's {1 + len(cohort.schedule_features)} coefficients need as many "
            f"training patients, got {len(train)}: add patients or drop cohort.schedule_features"
        )
    configs = {}
    for p in (default, *train, *held_out):
        try:
            configs[p.id] = patient_config(config, p, steps, sides)
        except cfg.ConfigError as err:
            raise CohortError(f"patient {p.id}: {err}") from None
    return Plan(config, tuple(train), tuple(held_out), default, configs, steps, steps * dt)


def choose_backend(plan_: Plan, simulations: int, started_on: str | None) -> engine_choice.Choice:
    """The engine of the batch: asked for, the one a resumed run started on, or for `auto` the
    one predicted to finish first for every simulation of the call (scenarios x rollouts)."""
    config = plan_.config
    return engine_choice.pick(
        config.run.backend,
        config.run.mjx_impl,
        simulations,
        plan_.steps,
        config.swarm.iterations,
        started_on,
    )


def robust_seed(seed: int) -> int:
    """The robust run's own seed: the default subject's tune keeps the run's seed, and the two
    start from nearly the same Z-N gains, so one seed would start both swarms alike."""
    return patient_seed(seed, "\0robust set")  # no CSV id holds a NUL


def zn_stage(plan_: Plan, out: pathlib.Path, progress=None) -> dict:
    """{id: Z-N result} for every scenario, each computed where not yet kept.

    The patients not yet kept run in lockstep (`zn.run_zn_many`, one call for those that share
    their Z-N settings), and each one's zn.json is written as its last search ends, so that an
    interrupted stage resumes from the patients it finished.
    """
    todo = [p for p in plan_.scenarios if not zn_record.kept(out / "patients" / p.id)]
    by_config: dict[zn.ZNConfig, list[Patient]] = {}
    for p in todo:
        by_config.setdefault(plan_.configs[p.id].zn, []).append(p)
    written = 0
    for config, patients in by_config.items():

        def write(_done, _total, info, patients=patients):
            nonlocal written
            zn_record.write(out / "patients" / patients[info["model"]].id, info["result"])
            written += 1
            if progress is not None:
                progress(written, len(todo), {"patient": patients[info["model"]].id})

        models = [cfg.build_model(plan_.configs[p.id]) for p in patients]
        zn.run_zn_many(models, config, progress=write)
    return {p.id: zn_record.read(out / "patients" / p.id) for p in plan_.scenarios}


def make_runs(plan_: Plan, zn_results: dict) -> tuple[list[tuning_loop.Run], dict]:
    """The batch's runs and what each is: {"per_patient": {id: run index}, "robust": index}."""
    config, cohort = plan_.config, plan_.config.cohort
    groups = gainset.groups_of(plan_.configs[DEFAULT_ID].run.sides)
    runs, which = [], {"per_patient": {}}
    if "per_patient" in cohort.modes:
        for s, p in enumerate(plan_.scenarios):
            which["per_patient"][p.id] = len(runs)
            runs.append(
                tuning_loop.Run(
                    (s,),
                    config.swarm,
                    patient_seed(config.run.seed, p.id),
                    zn_record.zn_centre(zn_results[p.id], groups),
                    config.run.mode,
                )
            )
    if "robust" in cohort.modes:
        train = [plan_.index(p.id) for p in plan_.train]
        # Centred on the training patients' Z-N (their geometric mean): theirs alone.
        centre = np.exp(
            np.mean(
                [np.log(zn_record.zn_centre(zn_results[p.id], groups)) for p in plan_.train], axis=0
            )
        )
        which["robust"] = len(runs)
        runs.append(
            tuning_loop.Run(
                tuple(train),
                config.swarm,
                robust_seed(config.run.seed),
                centre,
                config.run.mode,
                cohort.robust,
                cohort.alpha,
            )
        )
    return runs, which


@lock.owning
def run(
    config: cfg.Config,
    out: pathlib.Path,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int, int, float], None] | None = None,
    zn_progress: Callable[[int, int, dict], None] | None = None,
    stop_after: int | None = None,
) -> dict:
    """Run the cohort into `out`; cohort.json's content ({} where `stop_after` ended it).

    Args:
        stop_after: end (as if killed) after this many iterations of this invocation: for tests.
    """
    started = time.perf_counter()
    run_directory = directory(out)
    plan_, choice, tasks = _prepare(config, run_directory, resume, force)
    out = run_directory.path
    # Z-N can still refuse the cohort once its record is written (no sustained oscillation): a
    # run it replaces is put back then, and deleted once the stage is done.
    with run_directory.starting(resume, errors=(CohortError,)):
        if not resume:
            run_dir.record(out, config, choice)
        zn_results = zn_stage(plan_, out, zn_progress)
    runs, which = make_runs(plan_, zn_results)
    # With a margin floor each patient's loops are linearised: a patient's own tune is held to
    # its own, the robust set to the worst of its patients' (`exojax.tuning.loop`).
    floors = [
        margin_floor.MarginFloor.of_task(task, plan_.configs[p.id].gait.period, config.zn)
        for p, task in zip(plan_.scenarios, tasks, strict=True)
    ]
    with run_directory.checkpoints() as checkpoints:
        outcomes = tuning_loop.run(
            tasks,
            runs,
            checkpoints,
            choice.backend,
            config.run.mjx_impl,
            progress,
            stop_after,
            floors=floors,
        )
    if outcomes is None:
        return {}
    from exojax.cohort import report as cohort_report  # noqa: PLC0415  (matplotlib only once the batch is done)

    answers = answer(plan_, zn_results, outcomes, which)
    result = cohort_report.result(plan_, choice, zn_results, outcomes, which, answers)
    result["wall_s"] = time.perf_counter() - started + _earlier_s(outcomes)
    cohort_report.write(out, plan_, result, outcomes, which, answers)
    return result


def _prepare(config: cfg.Config, run_directory: lifecycle.RunDir, resume: bool, force: bool):
    """Refuse what cannot run before a file is written; the plan, the engine (a resume
    checked against its run's record; a new run's record is written by `run`) and every
    scenario's task."""
    out = run_directory.path
    cfg.require_gains_alone(config, "the cohort")
    run_directory.check(resume, force)
    plan_ = plan(config)
    # Z-N's settings and each task (a gait file within the model's joint ranges, a foot clear
    # of the floor) checked on every scenario's model before any write.
    tasks = [cfg.build_task(plan_.configs[p.id]) for p in plan_.scenarios]
    for task in tasks:
        zn.plans(task.mj_model, config.zn)
    width = engine_choice.rollouts_per_iteration(
        config.run.mode,
        config.swarm.particles,
        gainset.groups_of(plan_.configs[DEFAULT_ID].run.sides),
    )
    rows = len(plan_.scenarios) + len(plan_.train)
    choice = choose_backend(plan_, rows * width, run_dir.started_backend(out) if resume else None)
    if choice.backend == "mjx":
        cfg.require_mjx_impl(config.run.mjx_impl)
    if resume:  # a new cohort's record is written by `run`, once its old run is set aside
        run_dir.check_resume(out, config, choice)
    return plan_, choice, tasks


def _earlier_s(outcomes) -> float:
    """The batch's time in invocations before this one, as its history counted it."""
    first = outcomes[0].first_iteration
    return outcomes[0].history["elapsed_s"][first - 1] if first > 0 else 0.0


def answer(plan_: Plan, zn_results: dict, outcomes, which: dict) -> dict:
    """The schedule (fitted to the training patients' own gains) and every method's gains and
    score on every held-out patient: {"schedule": dict | None, "gains": {method: {id: (K, 3)}},
    "held_out": {method: {id: score}}, "headline": ...}."""
    cohort = plan_.config.cohort
    per_patient = {pid: outcomes[i].gains for pid, i in which["per_patient"].items()}
    groups = gainset.groups_of(plan_.configs[DEFAULT_ID].run.sides)
    schedule = None
    if "schedule" in cohort.modes:
        train = plan_.train
        schedule = cohort_schedule.fit(
            cohort.schedule_features,
            [p.height for p in train],
            [p.mass for p in train],
            [plan_.configs[p.id].gait.period for p in train],
            [per_patient[p.id] for p in train],
            plan_.config.gait.period,
        )
    gains: dict = {m: {} for m in cohort_heldout.METHODS}
    for p in plan_.held_out:
        period = plan_.configs[p.id].gait.period
        gains["zn"][p.id] = zn_record.zn_centre(zn_results[p.id], groups)
        if per_patient:
            gains["default"][p.id] = per_patient[DEFAULT_ID]
            gains["per_patient"][p.id] = per_patient[p.id]
        if "robust" in which:
            gains["robust"][p.id] = outcomes[which["robust"]].gains
        if schedule is not None:
            gains["schedule"][p.id] = cohort_schedule.predict(schedule, p.height, p.mass, period)
    held_out = {
        m: {pid: cohort_heldout.score(plan_.configs[pid], g) for pid, g in by_id.items()}
        for m, by_id in gains.items()
    }
    for p in plan_.held_out if schedule is not None else ():
        # A held-out patient outside the training patients' range: the schedule predicts at the
        # range's edge, and the report says so.
        period = plan_.configs[p.id].gait.period
        note = cohort_schedule.outside(schedule, p.height, p.mass, period)
        held_out["schedule"][p.id]["outside_fit_range"] = note
    return {
        "schedule": schedule,
        "gains": gains,
        "held_out": held_out,
        "headline": cohort_heldout.headline(held_out, cohort.max_error_deg),
    }
