"""A cohort run's outputs: cohort.json, schedule.json, report.md, patients/<id>/gains.yaml,
robust/gains.yaml (the robust set's robot file) and the figures (gains against height and mass
with the schedule drawn through them; the held-out ITAE ratio per method)."""

from __future__ import annotations

import json
import pathlib

import numpy as np

from exojax import config as cfg
from exojax.body import anthropometry
from exojax.cohort import heldout as cohort_heldout
from exojax.cohort.patients import DEFAULT_ID, patient_seed
from exojax.core import gainset
from exojax.engines import choice as engine_choice
from exojax.runs import export, gains_files, jsonio, markdown
from exojax.tuning import result as tuning_result


def _split_of(plan_, patient_id: str) -> str:
    if patient_id == DEFAULT_ID:
        return "default"
    return "train" if any(p.id == patient_id for p in plan_.train) else "held_out"


def result(plan_, choice, zn_results, outcomes, which, answers) -> dict:
    """cohort.json's content (less wall_s, which the driver adds)."""
    config, cohort = plan_.config, plan_.config.cohort
    patients = [
        {
            "id": p.id,
            "split": _split_of(plan_, p.id),
            "height": p.height,
            "mass": p.mass,
            "bmi": round(anthropometry.bmi(p.subject()), 2),
            "period": plan_.configs[p.id].gait.period,
        }
        for p in plan_.scenarios
    ]
    per_patient = {
        pid: {
            "gains": gainset.from_array(outcomes[i].gains).to_dict(),
            "itae": gainset.named(outcomes[i].itae, total=True),
            "zn_itae": gainset.named(outcomes[i].zn_itae, total=True),
            "zn": {k: zn_results[pid][k] for k in ("hip", "knee", "ankle")},
            "final_set": outcomes[i].final_set,
            "seed": patient_seed(config.run.seed, pid),
        }
        for pid, i in which["per_patient"].items()
    }
    out = {
        "patients": patients,
        "parameters": {
            "modes": list(cohort.modes),
            "duration_s": plan_.duration_s,
            "steps": plan_.steps,
            "method": config.swarm.method,
            "mode": config.run.mode,
            "sides": plan_.configs[DEFAULT_ID].run.sides,
            "particles": config.swarm.particles,
            "iterations": config.swarm.iterations,
            "seed": config.run.seed,
            "robust": cohort.robust,
            "alpha": cohort.alpha,
            "max_error_deg": cohort.max_error_deg,
            "schedule_features": list(cohort.schedule_features),
            "source": cohort.file or "sampled",
        },
        "per_patient": per_patient,
        "backend": choice.backend,
        "backend_why": choice.reason,
        "device": engine_choice.device_name(choice.backend),
        "held_out": {
            method: {
                pid: {"gains": gainset.from_array(answers["gains"][method][pid]).to_dict(), **s}
                for pid, s in scores.items()
            }
            for method, scores in answers["held_out"].items()
            if scores
        },
        "headline": answers["headline"],
    }
    if "robust" in which:
        robust = outcomes[which["robust"]]
        train_ids = [p.id for p in plan_.train]
        robust_sides = gainset.from_array(robust.gains).sides
        out["robust"] = {
            "gains": gainset.from_array(robust.gains).to_dict(),
            "aggregate": cohort.robust,
            "alpha": cohort.alpha,
            "itae": gainset.named(robust.itae, total=True),
            "per_patient_itae": {
                pid: gainset.named(row, total=True)
                for pid, row in zip(train_ids, robust.per_scenario_itae, strict=True)
            },
            "final_set": robust.final_set,
            # One set for the training patients (each one's subject is in "patients"): no one
            # subject's height, mass or period, so an evaluation takes the config's.
            "subject": {
                **gains_files.subject_block(plan_.configs[DEFAULT_ID], robust_sides),
                "height": None,
                "mass": None,
                "period": None,
                "patients": train_ids,
            },
        }
    if answers["schedule"] is not None:
        out["schedule"] = "schedule.json"
    return out


def write(out: pathlib.Path, plan_, result_: dict, outcomes, which, answers) -> None:
    """Every output into `out`; a warning a robot file carries on stderr, once."""
    warnings = []
    for pid, i in which["per_patient"].items():
        warnings += _patient_files(
            out / "patients" / pid, plan_.configs[pid], result_, outcomes[i], pid
        )
    if "robust" in result_:
        warnings += _robust_files(out / "robust", plan_.configs[DEFAULT_ID], result_)
    for line in dict.fromkeys(warnings):
        export.warn(f"{out}'s gains.yaml files", [line])
    if answers["schedule"] is not None:
        (out / "schedule.json").write_text(json.dumps(answers["schedule"], indent=2) + "\n")
    jsonio.write_json(out / "cohort.json", result_)
    (out / "report.md").write_text(report_md(result_, answers["schedule"]))
    from exojax.cohort import figures  # noqa: PLC0415

    if answers["schedule"] is not None:
        figures.gains_vs_subject(result_, answers["schedule"], out / "gains_vs_subject.png")
    if any("itae_ratio" in h for h in result_["headline"].values()):
        figures.heldout_ratios(result_["headline"], out / "heldout_ratio.png")


def _patient_files(folder: pathlib.Path, config: cfg.Config, result_, outcome, pid) -> list:
    """patients/<id>/result.json and gains.yaml, shaped as a tune's; gains.yaml's warnings."""
    folder.mkdir(parents=True, exist_ok=True)
    zn_result = json.loads((folder / "zn.json").read_text())
    one = tuning_result.make_result(
        config,
        result_["backend"],
        outcome.gains,
        outcome.itae,
        outcome.zn_itae,
        zn_result,
        outcome.history["elapsed_s"][-1],
    )
    one["seed"] = result_["per_patient"][pid]["seed"]
    one["final_set"] = outcome.final_set
    one["controller"] = tuning_result.controller(cfg.build_task(config))
    jsonio.write_json(folder / "result.json", one)
    jsonio.write_json(folder / "history.json", outcome.history)
    return export.write_robot_file(folder / "gains.yaml", one)


def _robust_files(folder: pathlib.Path, config: cfg.Config, result_: dict) -> list:
    """robust/gains.yaml: the robust set's robot file, in the default subject's controller (the
    patients share the model's joints and the loop); its subject names the training patients
    and no one height, mass or period. The warnings it carries."""
    folder.mkdir(parents=True, exist_ok=True)
    robust, p = result_["robust"], result_["parameters"]
    one = {
        "gains": robust["gains"],
        "subject": {k: v for k, v in robust["subject"].items() if v not in (None, [])},
        "controller": tuning_result.controller(cfg.build_task(config)),
    }
    how = robust["aggregate"] + (f" {robust['alpha']:g}" if robust["aggregate"] == "cvar" else "")
    origin = (
        f"tuned by exojax for a cohort, robust over {len(robust['subject']['patients'])} "
        f"training patients ({how}; {p['method']}, {p['iterations']} iterations x "
        f"{p['particles']} particles, seed {p['seed']}, sides {p['sides']})"
    )
    return export.write_robot_file(folder / "gains.yaml", one, origin)


def _g(value: float) -> str:
    return "diverged" if value is None or not np.isfinite(value) else f"{value:.4g}"


def _table(header: list[str], rows: list[list]) -> list[str]:
    """A table and the blank line after it."""
    return [*markdown.table(header, rows), ""]


def report_md(r: dict, schedule: dict | None) -> str:
    """report.md: the cohort, each patient's tune, the robust set, the schedule, the held-out
    comparison and the headline."""
    p = r["parameters"]
    lines = [
        "# Cohort report",
        "",
        f"{len(r['patients']) - 1} patients and the default subject; {p['method']} "
        f"({p['mode']}, sides {p['sides']}), {p['particles']} particles x {p['iterations']} "
        f"iterations; every patient {p['duration_s']:.3g} s ({p['steps']} steps); "
        f"{r['backend']} on {r['device']}; {r['wall_s']:.0f} s in all.",
        "",
        "## Patients",
        "",
    ]
    lines += _table(
        ["id", "split", "height (m)", "mass (kg)", "BMI", "period (s)"],
        [
            [x["id"], x["split"], x["height"], x["mass"], x["bmi"], x["period"]]
            for x in r["patients"]
        ],
    )
    if r["per_patient"]:
        lines += ["## Per-patient tunes (own Z-N, own swarms)", ""]
        names = list(next(iter(r["per_patient"].values()))["gains"])
        lines += _table(
            ["id", "Z-N ITAE", "tuned ITAE", *(f"{n} kp/ki/kd" for n in names)],
            [
                [
                    pid,
                    _g(e["zn_itae"]["total"]),
                    _g(e["itae"]["total"]),
                    *(
                        "/".join(f"{e['gains'][n][g]:.3g}" for g in ("kp", "ki", "kd"))
                        for n in names
                    ),
                ]
                for pid, e in r["per_patient"].items()
            ],
        )
    if "robust" in r:
        rb = r["robust"]
        how = rb["aggregate"] + (f" (alpha {rb['alpha']})" if rb["aggregate"] == "cvar" else "")
        lines += [
            "## Robust set",
            "",
            f"One gain set over the training patients, each swarm scored by the {how} of its "
            f"group's ITAE over them; {how} of the total ITAE: {_g(rb['itae']['total'])}.",
            "",
        ]
        lines += _table(
            ["group", "kp", "ki", "kd"],
            [[n, *(f"{v:.4g}" for v in g.values())] for n, g in rb["gains"].items()],
        )
    if schedule is not None:
        lines += _schedule_md(schedule)
    lines += _held_out_md(r)
    return "\n".join(lines)


def _schedule_md(schedule: dict) -> list[str]:
    """The schedule's section: its model, and per gain the chosen features (where recorded), the
    coefficients, the LOO RMS and the fit's residual."""
    features = schedule["features"]
    fit_range = ", ".join(f"{k} {lo:g}-{hi:g}" for k, (lo, hi) in schedule["fit_range"].items())
    selected = schedule.get("selected")
    terms = " + ".join(f"c{i + 1} {f}" for i, f in enumerate(features))
    if selected is None:
        how = f"least squares over {schedule['patients']} training patients"
    else:
        how = (
            f"each gain's terms chosen by leave-one-out cross-validation over "
            f"{schedule['patients']} training patients among the intercept alone (the geometric "
            "mean), one feature, or all (the simplest within one standard error of the lowest "
            "LOO error; a term kept only where choosing and fitting, each patient left out of "
            "both, beats the geometric mean's LOO error), then least squares"
        )
    beyond = (
        "outside it each feature is taken at the range's edge"
        if selected is not None and schedule.get("beyond_fit_range") == "clamp"
        else "outside it the power law is extrapolated"
    )
    lines = [
        "## Schedule",
        "",
        f"log gain = c0 + {terms}, {how}; fit range {fit_range} ({beyond}).",
        "",
    ]
    header = ["group", "gain", "c0", *(f"c({f})" for f in features)]
    honest = schedule.get("selection_loo_rms_log")
    header += ["RMS residual (log)"] if selected is None else ["uses", "LOO RMS (log)"]
    header += [] if honest is None else ["LOO RMS of choosing and fitting (log)"]
    beta = np.asarray(schedule["coefficients"])
    rows = []
    for k, group in enumerate(schedule["groups"]):
        for g, gain in enumerate(schedule["gains"]):
            row = [group, gain, *(f"{b:.3g}" for b in beta[:, k, g])]
            if selected is None:
                row.append(f"{schedule['residual_rms_log'][k][g]:.3g}")
            else:
                loo = schedule["loo_rms_log"][k][g]
                row.append(", ".join(selected[k][g]) or "geometric mean")
                row.append(markdown.number(loo, "{:.3g}", "-"))
            if honest is not None:
                row.append(markdown.number(honest[k][g], "{:.3g}", "-"))
            rows.append(row)
    return lines + _table(header, rows)


def _itae_and_error(score: dict) -> str:
    return f"{score['itae']['total']:.4g} / {score['max_error_deg']:.2g}°"


def _held_out_md(r: dict) -> list[str]:
    held = r["held_out"]
    if not held:
        return ["## Held-out patients", "", "None held out.", ""]
    methods = [m for m in cohort_heldout.METHODS if m in held]
    ids = sorted(next(iter(held.values())))
    lines = [
        "## Held-out patients (C engine)",
        "",
        "Total ITAE (rad s²) and max error (deg) of each method on each patient never scored in "
        "tuning the robust set or the schedule.",
        "",
    ]
    lines += _table(
        ["id", *(cohort_heldout.METHOD_LABELS[m] for m in methods)],
        [
            [
                pid,
                *(
                    "diverged" if held[m][pid]["diverged"] else _itae_and_error(held[m][pid])
                    for m in methods
                ),
            ]
            for pid in ids
        ],
    )
    notes = [
        f"- {pid}, schedule: {held['schedule'][pid]['outside_fit_range']}"
        for pid in ids
        if held.get("schedule", {}).get(pid, {}).get("outside_fit_range")
    ]
    lines += [*notes, ""] if notes else []
    limit = r["parameters"]["max_error_deg"]
    lines += ["## Headline", ""]
    rows = []
    for m in methods:
        h = r["headline"][m]
        ratio = (
            f"{h['itae_ratio_median']:.3g} / {h['itae_ratio_worst']:.3g}"
            if "itae_ratio" in h
            else "-"
        )
        rows.append(
            [
                cohort_heldout.METHOD_LABELS[m],
                ratio,
                f"{h['under_limit']} of {h['patients']}",
                f"{h['lower_bound_95']:.2f}",
            ]
        )
    lines += _table(
        [
            "method",
            "ITAE / own tune (median / worst)",
            f"max error < {limit:g}°",
            "pass rate >= (95 %, one-sided)",
        ],
        rows,
    )
    lines += [
        "The bound is Clopper-Pearson's exact one-sided interval: with so few held-out patients "
        "it stays low even when every one passes.",
        "",
    ]
    return lines
