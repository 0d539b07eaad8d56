"""The comparison's numbers and its report.md: the paper's Table 3 (gains) and Table 5 (tracking).

Pure: results.json's content in, dicts and Markdown out; no files, no printing, no MuJoCo.
`exojax.experiments.compare` runs the tunes and re-simulations and writes what this returns.
Every value is mean +- sd over seeds, sd with ddof = 1 (Z-N is one gain set, so its sd is 0).
"""

from __future__ import annotations

import numpy as np

from exojax.core.joints import JOINT_KINDS  # the package alone: no MuJoCo before MUJOCO_GL is set
from exojax.runs import markdown
from exojax.runs.markdown import pm as _pm

METHODS = ("zn", "pso", "apso")
LABELS = {"zn": "Z-N", "pso": "PSO", "apso": "APSO"}
# The tables' rows: joint kinds (sides shared), or joints (sides tuned apart), as the metrics hold.
KINDS = JOINT_KINDS
# Table 5's rows: (metrics key, label, format).
TABLE5 = (
    ("max_error_deg", "max error (°)", "{:.3f}"),
    ("mean_error_deg", "mean error (°)", "{:.3f}"),
    ("rmse_deg", "RMSE (°)", "{:.3f}"),
    ("r2", "R²", "{:.5f}"),
    ("itae", "ITAE (rad·s²)", "{:.4g}"),
    ("peak_torque_nm", "peak torque (N·m)", "{:.2f}"),
)
GAIN_ROWS = (("kp", "Kp (N·m/rad)"), ("ki", "Ki (N·m/(rad·s))"), ("kd", "Kd (N·m·s/rad)"))


# ---------------------------------------------------------------------------------------------
# The numbers: aggregation, improvement, the median seed, the verdict.


def stats(values) -> dict:
    """mean, sd (ddof = 1; 0 for one value), min and max of a list of numbers."""
    a = np.asarray(values, dtype=float)
    sd = float(a.std(ddof=1)) if len(a) > 1 else 0.0
    return {
        "mean": float(a.mean()),
        "sd": sd,
        "min": float(a.min()),
        "max": float(a.max()),
        "n": len(a),
    }


def aggregate(tables: list[dict]) -> dict:
    """The stats of every number in a list of same-shaped nested dicts (strings are dropped)."""
    out = {}
    for key, value in tables[0].items():
        if isinstance(value, dict):
            out[key] = aggregate([t[key] for t in tables])
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[key] = stats([t[key] for t in tables])
    return out


def improvement(better: float, base: float) -> float:
    """How much lower `better` is than `base`, in % of `base` (negative where it is higher)."""
    return 100.0 * (base - better) / base if base else 0.0


def median_seed(runs: list[dict]) -> int:
    """The seed whose verified total ITAE is the median (the lower median for an even count)."""
    order = sorted(runs, key=lambda r: r["metrics"]["itae"]["total"])
    return order[(len(order) - 1) // 2]["seed"]


def largest_relative_gap(pairs: list[tuple[dict, dict]]) -> float:
    """The largest |a - b| / |b| over the joints of (tuning ITAE, re-simulated ITAE) pairs."""
    return max(
        (abs(a[k] - b[k]) / max(abs(b[k]), 1e-300) for a, b in pairs for k in b if k != "total"),
        default=0.0,
    )


def summarize(methods: dict) -> dict:
    """Aggregates per method, and APSO's improvement in mean error over PSO and Z-N per joint.

    Args:
        methods: {"zn" | "pso" | "apso": [{"seed", "gains", "metrics"}, ...]}; the metrics per
            joint kind (sides shared) or per joint (separate), the same for every run.

    Returns:
        {"names": the rows (kinds or joints), "aggregate", "improvement_mean_error_pct",
        "mean_error_deg", "margins" (`margins_summary`)}.
    """
    names = tuple(methods["zn"][0]["metrics"]["mean_error_deg"])
    agg = {
        m: {
            "gains": aggregate([r["gains"] for r in runs]),
            "metrics": aggregate([r["metrics"] for r in runs]),
        }
        for m, runs in methods.items()
    }
    mean_error = {
        m: {k: agg[m]["metrics"]["mean_error_deg"][k]["mean"] for k in names} for m in methods
    }
    impr = {
        f"apso_vs_{base}": {
            k: improvement(mean_error["apso"][k], mean_error[base][k]) for k in names
        }
        for base in ("pso", "zn")
    }
    # Paired by seed: seed s started PSO and APSO from the same particles.
    by_seed = {r["seed"]: r for r in methods["pso"]}
    paired = {
        k: [
            improvement(
                r["metrics"]["mean_error_deg"][k],
                by_seed[r["seed"]]["metrics"]["mean_error_deg"][k],
            )
            for r in methods["apso"]
            if r["seed"] in by_seed
        ]
        for k in names
    }
    impr["apso_vs_pso_paired"] = {k: stats(v) for k, v in paired.items() if v}
    impr["apso_below_pso_seeds"] = {k: int(sum(p > 0 for p in v)) for k, v in paired.items()}
    zn_mean = {k: methods["zn"][0]["metrics"]["mean_error_deg"][k] for k in names}
    impr["apso_below_zn_seeds"] = {
        k: int(sum(r["metrics"]["mean_error_deg"][k] < zn_mean[k] for r in methods["apso"]))
        for k in names
    }
    return {
        "names": list(names),
        "aggregate": agg,
        "improvement_mean_error_pct": impr,
        "mean_error_deg": mean_error,
        "margins": margins_summary(methods),
    }


def margin_stats(values) -> dict:
    """`stats` of the finite margins of a list (None: no crossing, an infinite margin), with
    how many were infinite; mean, sd, min and max None where none was finite."""
    finite = [v for v in values if v is not None]
    found = stats(finite) if finite else dict.fromkeys(("mean", "sd", "min", "max"))
    return {**found, "n": len(values), "infinite": len(values) - len(finite)}


def margins_summary(methods: dict) -> dict:
    """Per method, over its final sets (one a seed; Z-N's one): each group's worst gain and
    phase margin as `margin_stats`, how many sets were flagged (`exojax.control.margins.flags`:
    unstable, or a margin below its floor) and how many had gains at a bound of the search box.

    Args:
        methods: {method: [run entry]}, each with "margins" (`exojax.control.margins.margins`'
            dict), "margin_flags" (its lines) and, for the swarms, "at_bound" ([group, gain] pairs).

    Returns:
        {method: {"margins": {group: {"gain_margin_db", "phase_margin_deg"}}, "sets",
        "flagged", "at_bound_sets", "at_bound_gains"}} ("at_bound_*" None for Z-N, the box's
        centre); {} where the runs hold no margins (a comparison written before they were kept).
    """
    if not all("margins" in r for runs in methods.values() for r in runs):
        return {}
    out = {}
    for m, runs in methods.items():
        groups = runs[0]["margins"]
        bound = [r["at_bound"] for r in runs] if all("at_bound" in r for r in runs) else None
        out[m] = {
            "margins": {
                g: {
                    key: margin_stats([r["margins"][g][key] for r in runs])
                    for key in ("gain_margin_db", "phase_margin_deg")
                }
                for g in groups
            },
            "sets": len(runs),
            "flagged": sum(bool(r["margin_flags"]) for r in runs),
            "at_bound_sets": None if bound is None else sum(bool(b) for b in bound),
            "at_bound_gains": None if bound is None else sum(len(b) for b in bound),
        }
    return out


def names_of(summary: dict) -> tuple[str, ...]:
    """The summary's rows: joint kinds, or the six joints where the sides were tuned apart."""
    return tuple(summary.get("names", KINDS))


def verdict(summary: dict) -> list[str]:
    """One sentence per joint: is APSO's mean error at or below PSO's and Z-N's?"""
    mean_error = summary["mean_error_deg"]
    lines = []
    for k in names_of(summary):
        a, p, z = (mean_error[m][k] for m in ("apso", "pso", "zn"))
        worse = [f"{LABELS[m]} ({v:.4f}°)" for m, v in (("pso", p), ("zn", z)) if a > v]
        if worse:
            lines.append(f"- {k}: APSO's mean error {a:.4f}° is **above** {' and '.join(worse)}.")
        else:
            lines.append(f"- {k}: APSO {a:.4f}° ≤ PSO {p:.4f}° and Z-N {z:.4f}°.")
    return lines


# ---------------------------------------------------------------------------------------------
# report.md, one section per function, each a list of lines.


def _tunes_wall(wall: dict, runs: int) -> str:
    """The tunes' seconds: those of their one batch (every method and seed iterated together,
    one engine call per iteration), or, in a comparison whose tunes ran one by one, each's."""
    if "tune_batch" in wall:
        return (
            f"the {runs} tunes {wall['tune_batch']:.0f} s together, one engine call per iteration"
        )
    pso, apso = (_pm(wall["tune"][m], "{:.0f}") for m in ("pso", "apso"))
    return f"a tune {pso} s for PSO and {apso} s for APSO"


def _facts(results: dict) -> list[str]:
    seeds = results["seeds"]
    wall = results["wall_s"]
    return [
        "# Z-N vs PSO vs APSO",
        "",
        f"`{results['command']}`",
        "",
        f"- {results['iterations']} iterations × {results['particles']} particles, mode "
        f"{results['mode']}, sides {results.get('sides', 'shared')}, seeds "
        f"{', '.join(map(str, seeds))} (PSO and APSO; Z-N is one gain set, sd 0, per joint kind "
        "on both sides); one Z-N stage seeds every run.",
        f"- Tuned on backend `{results['backend']}` ({results['device']}); every gain set "
        f"re-simulated on the C engine over {results['steps']} steps of {results['dt']} s "
        f"({results['steps'] * results['dt']:.2f} s) by `exojax.evaluation.simulate`, the function "
        "`python -m exojax evaluate` runs: all numbers below are those re-simulations.",
        f"- Wall time: {wall['total']:.0f} s in all (Z-N stage {wall['zn']:.1f} s; "
        f"{_tunes_wall(wall, 2 * len(seeds))}; re-simulation and figures {wall['verify']:.0f} s). "
        f"Machine: {results['machine']}.",
        "- Values are mean ± sd over seeds (sd with ddof = 1).",
    ]


def _table_head(title: str, second: str, cols: str) -> list[str]:
    return [
        "",
        f"## {title}",
        "",
        markdown.row(["joint", second, cols]),
        markdown.rule(2 + len(METHODS)),
    ]


def _table3(agg: dict, cols: str, names) -> list[str]:
    out = _table_head("Table 3: PID gains", "gain", cols)
    for k in names:
        for g, name in GAIN_ROWS:
            out.append(
                markdown.row([k, name, *(_pm(agg[m]["gains"][k][g], "{:.4g}") for m in METHODS)])
            )
    return out


def _table5(agg: dict, cols: str, names) -> list[str]:
    out = _table_head("Table 5: tracking on the C engine", "metric", cols)
    for k in names:
        for key, name, fmt in TABLE5:
            out.append(
                markdown.row([k, name, *(_pm(agg[m]["metrics"][key][k], fmt) for m in METHODS)])
            )
    total = (_pm(agg[m]["metrics"]["itae"]["total"], "{:.4g}") for m in METHODS)
    out.append(markdown.row(["all", "ITAE total (rad·s²)", *total]))
    for stat in ("max", "mean"):
        cells = (_pm(agg[m]["metrics"]["ankle_point_error_m"][stat], "{:.4f}") for m in METHODS)
        out.append(markdown.row(["ankles", f"{stat} ankle point error (m)", *cells]))
    return out


def _improvement(results: dict) -> list[str]:
    impr = results["summary"]["improvement_mean_error_pct"]
    k_seeds = len(results["seeds"])
    out = [
        "",
        "## APSO's improvement in mean error",
        "",
        "From the means over seeds: 100 (base − APSO) / base. The paper reports 24 % over PSO and "
        "48 % over Z-N at the hip. Paired: per seed, APSO against PSO from the same start.",
        "",
        *markdown.table(
            [
                "joint",
                "over PSO",
                "over Z-N",
                "paired over PSO",
                "seeds APSO < PSO",
                "seeds APSO < Z-N",
            ],
            [],
        ),
    ]
    for k in names_of(results["summary"]):
        paired = impr["apso_vs_pso_paired"].get(k)
        paired_text = _pm(paired, "{:.1f}") + " %" if paired else markdown.MISSING
        out.append(
            markdown.row(
                [
                    k,
                    f"{impr['apso_vs_pso'][k]:.1f} %",
                    f"{impr['apso_vs_zn'][k]:.1f} %",
                    paired_text,
                    f"{impr['apso_below_pso_seeds'][k]}/{k_seeds}",
                    f"{impr['apso_below_zn_seeds'][k]}/{k_seeds}",
                ]
            )
        )
    out += ["", "Is APSO's mean error at or below PSO's and Z-N's?", ""]
    out += verdict(results["summary"])
    diverged = [
        f"{LABELS[m]} seed {r['seed']}"
        for m in METHODS
        for r in results["methods"][m]
        if r["metrics"].get("diverged")
    ]
    if diverged:
        out += ["", f"Diverged in the re-simulation: {', '.join(diverged)}."]
    return out


def _swarm_best(results: dict, agg: dict) -> list[str]:
    gap = results["tune_vs_verify_itae_rel"]
    out = [
        "",
        f"Tuning ITAE (result.json) against the re-simulation: largest relative gap {gap:.2e}.",
        "",
        "### Each swarm's best against the final gain set",
        "",
        "In per-joint mode particle p of every swarm shares rollout p, so a swarm's best ITAE was "
        "scored with other swarms' particles on the other joints (in cooperative mode, with the "
        "other joints' bests of that iteration). The final set is the better, in total ITAE, of "
        "the swarms' final bests together and the best set rolled out together during the run. "
        "A gap shows the joints' coupling.",
        "",
        *markdown.table(
            ["joint", "PSO swarm best", "PSO final set", "APSO swarm best", "APSO final set"], []
        ),
    ]
    for k in names_of(results["summary"]):
        cells = []
        for m in ("pso", "apso"):
            runs = results["methods"][m]
            if all(k in r.get("swarm_best_itae", {}) for r in runs):
                cells.append(_pm(stats([r["swarm_best_itae"][k] for r in runs]), "{:.4g}"))
            else:
                cells.append(markdown.MISSING)
            cells.append(_pm(agg[m]["metrics"]["itae"][k], "{:.4g}"))
        out.append(markdown.row([k, *cells]))
    return out


def _set_name(method: str, seed: int | None) -> str:
    return LABELS[method] if seed is None else f"{LABELS[method]} seed {seed}"


def _margin_cell(stat: dict, fmt: str) -> str:
    """mean ± sd of the finite margins, with the count of infinite ones (no crossing)."""
    if stat["mean"] is None:
        return "∞"
    cell = _pm(stat, fmt)
    return cell + f" (and {stat['infinite']} ∞)" if stat["infinite"] else cell


def _margins(results: dict) -> list[str]:
    """The final sets' stability margins, the sets flagged and the gains at the box's bounds;
    nothing for a comparison whose runs hold no margins."""
    found = results["summary"].get("margins")
    if not found:
        return []
    floors = results.get("margin_floors", {"gain_margin_db": 6.0, "phase_margin_deg": 30.0})
    gm_floor, pm_floor = floors["gain_margin_db"], floors["phase_margin_deg"]
    out = _table_head("Stability margins", "margin", " | ".join(LABELS[m] for m in METHODS))
    out[3:3] = [
        "Each final set's loops linearised at poses of the gait cycle in the tuned loop "
        "(`exojax.control.margins`): per row the worst over the poses and the row's joints, "
        "then mean ± sd over seeds (Z-N is one set). ∞: no crossing limits that margin; an "
        "unstable loop's gain margin is its crossing nearest 0 dB, signed. A set is flagged "
        f"where a loop is unstable, or a margin is below {gm_floor:g} dB or {pm_floor:g}°.",
        "",
    ]
    for k in found["zn"]["margins"]:
        for key, label, fmt in (
            ("gain_margin_db", "worst gain margin (dB)", "{:.1f}"),
            ("phase_margin_deg", "worst phase margin (°)", "{:.1f}"),
        ):
            cells = (_margin_cell(found[m]["margins"][k][key], fmt) for m in METHODS)
            out.append(markdown.row([k, label, *cells]))
    flags = (f"{found[m]['flagged']}/{found[m]['sets']}" for m in METHODS)
    out.append(markdown.row(["all", "sets flagged", *flags]))
    cells = [
        markdown.MISSING
        if found[m]["at_bound_sets"] is None
        else f"{found[m]['at_bound_gains']} gains in {found[m]['at_bound_sets']}/{found[m]['sets']}"
        for m in METHODS
    ]
    out.append(markdown.row(["all", "at a bound of the search box", *cells]))
    flagged = [
        f"- {_set_name(m, r['seed'])}: {line}"
        for m in METHODS
        for r in results["methods"][m]
        for line in r["margin_flags"]
    ]
    if flagged:
        out += ["", "Flagged:", "", *flagged]
    return out


def _figures(results: dict) -> list[str]:
    median = results["median_seed"]
    out = [
        "",
        "## Figures",
        "",
        f"Traces are of seed {median}, the seed whose APSO result is the median "
        "(by total ITAE); PSO is shown for the same seed. Left leg.",
        "",
        "- `tracking.png`: each joint against the reference (Fig. 11).",
        "- `errors.png`: tracking error q_ref − q (Fig. 12).",
        "- `torques.png`: joint torques (Fig. 13).",
        f"- `convergence.png`: best ITAE per iteration and joint, mean and min–max over "
        f"{len(results['seeds'])} seeds (Fig. 8).",
        "- `schedules.png`: w, c1, c2 of APSO and PSO (Fig. 9).",
    ]
    if results.get("render"):
        r = results["render"]
        out += [
            f"- `filmstrip.png`, `gait.gif`: the gait between the bars with APSO's gains of "
            f"seed {median}, replayed from the C-engine traces (Fig. 10); the "
            f"trunk travels {r['trunk_x_travel_m']:.3f} m along the bars; replay's largest "
            f"joint gap to the traces {r['replay_max_joint_gap_rad']:.1e} rad."
        ]
    return out


def _reproduce(results: dict) -> list[str]:
    return [
        "",
        "## Reproduce one row",
        "",
        "```sh",
        f"python -m exojax evaluate --gains {results['out']}/"
        f"{results['gains_files']['apso'][0]} --config {results['config']} --out /tmp/eval",
        "```",
        "",
    ]


def report_markdown(results: dict) -> str:
    """report.md: the run's facts, Table 3, Table 5, the improvement, the stability margins and
    the figures.

    Args:
        results: results.json's content, as `exojax.experiments.compare.compare` builds it.
    """
    agg = results["summary"]["aggregate"]
    cols = " | ".join(LABELS[m] for m in METHODS)
    names = names_of(results["summary"])
    sections = (
        _facts(results),
        _table3(agg, cols, names),
        _table5(agg, cols, names),
        _improvement(results),
        _swarm_best(results, agg),
        _margins(results),
        _figures(results),
        _reproduce(results),
    )
    return "\n".join(line for section in sections for line in section)
