"""The methods study's numbers and report.md (`exojax.experiments.methods`); no I/O.

A problem's entry (what `exojax.experiments.methods` collects) holds, per method, one run per
seed: its final total ITAE (the tune's own re-scoring of the chosen set), its history (the best
total of the sets rolled out together, per iteration), the C engine's metrics of the set, the
gains at a bound and the rollouts it ran per iteration. Z-N is one gain set, the same for every
seed. From those, per method:

- the final total ITAE, mean +- sd over seeds (sd with ddof = 1);
- the Wilcoxon signed-rank p-value (two-sided, `scipy.stats.wilcoxon`) of the method's final
  totals against APSO's, paired by seed (Z-N's one value paired with every seed's);
- the evaluations to come within 1 % of the best found: per run, the first iteration whose best
  set rolled out together is within 1 % of the best that run found (`best_so_far`), counted in
  rollouts (particles and the set rolled out together, every iteration), median over seeds;
  and how many runs came within 1 % of the problem's best final total (any method's), with
  their median evaluations;
- the stability margins (`exojax.control.margins`): the worst gain margin (dB) and phase margin
  (deg) of each final set, their minimum and median over seeds, and how many sets were flagged;
- the gains that ended at a bound of the search box (`exojax.optim.search_space.at_bound`);
- the mean absolute hip error (deg) of the final sets on the C engine, for the paper's claim
  that APSO's is 24 % below PSO's.
"""

from __future__ import annotations

import math

import numpy as np

from exojax.runs import markdown

METHODS = ("zn", "pso", "apso", "spso", "cmaes")
RUN_METHODS = METHODS[1:]
LABELS = {"zn": "Z-N", "pso": "PSO", "apso": "APSO", "spso": "SPSO", "cmaes": "CMA-ES"}
REFERENCE = "apso"
WITHIN = 0.01  # "within 1 % of the best found"
PAPER_HIP_IMPROVEMENT_PCT = 24.0  # the paper: APSO's mean hip error 24 % below PSO's
# report.md's table of a problem: a row per method.
PROBLEM_COLUMNS = (
    "method",
    "total ITAE (mean ± sd)",
    "p vs APSO",
    "evals to 1 % (own best)",
    "within 1 % of best",
    "worst GM dB (min / median)",
    "worst PM ° (min / median)",
    "flagged",
    "gains at bound (runs)",
    "mean hip error °",
)


def mean_sd(values) -> dict:
    """{"mean", "sd", "n"} of finite values (sd with ddof = 1; None for fewer than two)."""
    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if not len(x):
        return {"mean": None, "sd": None, "n": 0}
    sd = float(x.std(ddof=1)) if len(x) > 1 else None
    return {"mean": float(x.mean()), "sd": sd, "n": int(len(x))}


def wilcoxon_p(values, reference) -> float | None:
    """Two-sided Wilcoxon signed-rank p-value of paired values against the reference's; 1.0
    where every pair is equal (no difference to rank), None where a pair is not finite."""
    from scipy import stats  # noqa: PLC0415

    a, b = np.asarray(values, float), np.asarray(reference, float)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return None
    if np.array_equal(a, b):
        return 1.0
    return float(stats.wilcoxon(a, b).pvalue)


def evaluations_to_within(curve, rollouts: int, target: float) -> int | None:
    """Rollouts run until the best-so-far `curve` (one value per iteration) first comes within
    `WITHIN` of `target`; None where it never does."""
    curve = np.asarray(curve, float)
    reached = np.flatnonzero(curve <= target * (1 + WITHIN))
    return None if not len(reached) else int((reached[0] + 1) * rollouts)


def best_so_far(run: dict) -> list[float]:
    """A run's best total per iteration: its best set rolled out together, the last iteration's
    taken down to the final set's total (the final choice may be the swarms' bests, which no
    iteration rolled out together)."""
    curve = list(run["curve"])
    curve[-1] = min(curve[-1], run["total"])
    return curve


def _median(values) -> float | None:
    x = [v for v in values if v is not None]
    return float(np.median(x)) if x else None


def method_summary(runs: list[dict], reference: list[dict], problem_best: float) -> dict:
    """One method's numbers over its runs (one per seed, in seed order; Z-N: one run)."""
    totals = [r["total"] for r in runs]
    paired = totals * len(reference) if len(runs) == 1 else totals
    curves = [best_so_far(r) for r in runs]
    own = [
        evaluations_to_within(c, r["rollouts"], c[-1]) for c, r in zip(curves, runs, strict=True)
    ]
    best = [
        evaluations_to_within(c, r["rollouts"], problem_best)
        for c, r in zip(curves, runs, strict=True)
    ]
    margins = [r["worst_margins"] for r in runs]
    gms = [gm for gm, _ in margins if gm is not None]
    pms = [pm for _, pm in margins if pm is not None]
    return {
        "runs": len(runs),
        "total_itae": mean_sd(totals),
        "p_vs_apso": wilcoxon_p(paired, [r["total"] for r in reference]),
        "evaluations_to_1pct_own_best": _median(own),
        "within_1pct_of_problem_best": sum(b is not None for b in best),
        "evaluations_to_1pct_problem_best": _median(best),
        "worst_gain_margin_db": {"min": min(gms, default=None), "median": _median(gms)},
        "worst_phase_margin_deg": {"min": min(pms, default=None), "median": _median(pms)},
        "margin_flagged": sum(bool(r["margin_flags"]) for r in runs),
        "at_bound": sum(len(r["at_bound"]) for r in runs),
        "runs_at_bound": sum(bool(r["at_bound"]) for r in runs),
        "mean_hip_error_deg": mean_sd([r["mean_error_deg"]["hip"] for r in runs]),
    }


def problem_summary(runs_of: dict) -> dict:
    """Every method's summary on one problem and the paper's claim check."""
    finals = [r["total"] for m in METHODS for r in runs_of[m] if math.isfinite(r["total"])]
    problem_best = min(finals, default=math.inf)
    methods = {m: method_summary(runs_of[m], runs_of[REFERENCE], problem_best) for m in METHODS}
    return {"best_total_itae": problem_best, "methods": methods, "claim": claim(methods)}


def claim(methods: dict) -> dict:
    """The paper's claim (APSO's mean hip error 24 % below PSO's) on this problem's final sets,
    and whether the search box bound any gain of those sets (the claim is checked where it
    does not)."""
    pso = methods["pso"]["mean_hip_error_deg"]["mean"]
    apso = methods["apso"]["mean_hip_error_deg"]["mean"]
    improvement = None if not pso or apso is None else 100.0 * (1.0 - apso / pso)
    binding = methods["pso"]["at_bound"] + methods["apso"]["at_bound"]
    return {
        "apso_below_pso_pct": improvement,
        "paper_pct": PAPER_HIP_IMPROVEMENT_PCT,
        "gains_at_bound": binding,
        "box_binds": binding > 0,
        "holds": None if improvement is None else improvement >= PAPER_HIP_IMPROVEMENT_PCT,
    }


def _num(value, digits: int = 4) -> str:
    return markdown.number(value, f"{{:.{digits}g}}")


def _mean_sd(s: dict) -> str:
    if s["mean"] is None:
        return markdown.MISSING
    return f"{s['mean']:.4g}" + ("" if s["sd"] is None else f" ± {s['sd']:.2g}")


def problem_table(summary: dict, seeds: int) -> list[str]:
    """report.md's table of one problem, a row per method."""
    rows = []
    for m in METHODS:
        s = summary["methods"][m]
        p = "(reference)" if m == REFERENCE else markdown.number(s["p_vs_apso"], "{:.3g}")
        zn = m == "zn"
        gm, pm = s["worst_gain_margin_db"], s["worst_phase_margin_deg"]
        rows.append(
            [
                LABELS[m],
                _mean_sd(s["total_itae"]),
                p,
                markdown.MISSING if zn else _num(s["evaluations_to_1pct_own_best"]),
                markdown.MISSING if zn else f"{s['within_1pct_of_problem_best']}/{s['runs']}",
                f"{_num(gm['min'], 3)} / {_num(gm['median'], 3)}",
                f"{_num(pm['min'], 3)} / {_num(pm['median'], 3)}",
                f"{s['margin_flagged']}/{s['runs']}",
                f"{s['at_bound']} ({s['runs_at_bound']})",
                _mean_sd(s["mean_hip_error_deg"]),
            ]
        )
    return markdown.table(PROBLEM_COLUMNS, rows)


def claim_line(c: dict) -> str:
    """The paper's claim check in one sentence."""
    if c["apso_below_pso_pct"] is None:
        return "Paper's claim: not computable (no PSO or APSO hip error)."
    box = (
        f"the box still binds ({c['gains_at_bound']} PSO/APSO gains at a bound), so this is not "
        "yet the unbounded check"
        if c["box_binds"]
        else "no PSO or APSO gain ended at a bound"
    )
    verdict = "holds" if c["holds"] else "does not hold"
    return (
        f"Paper's claim (APSO's mean hip error {c['paper_pct']:g} % below PSO's): measured "
        f"{c['apso_below_pso_pct']:.1f} %, so it {verdict} here; {box}."
    )


def report_markdown(results: dict) -> str:
    """report.md: how the study ran, then a table and the claim check per problem."""
    sizes = results["sizes"]
    lines = [
        "# Methods study: Z-N, PSO, APSO, SPSO and CMA-ES",
        "",
        f"Command: `{results['command']}`  ",
        f"Machine: {results['machine']}; engine {results['backend']} ({results['device']}); "
        f"date {results['date']}.",
        "",
        f"{sizes['seeds']} paired seeds (seed s starts every method), {sizes['particles']} "
        f"particles x {sizes['iterations']} iterations per run: the same budget for every "
        f"method, {sizes['particles'] * sizes['iterations']} candidate rollouts per run plus the "
        "swarms' bests rolled out together once an iteration. CMA-ES's population is the "
        "particle count, one generation an iteration. All runs of a problem were iterated "
        "together (`exojax.tuning.loop`), one engine call per iteration.",
        "",
        "Total ITAE: the final set's, re-scored on the evaluation noise stream. p: two-sided "
        "Wilcoxon signed-rank over the paired seeds against APSO (Z-N's one set paired with "
        "every seed). Evaluations to 1 %: rollouts until a run's best set rolled out together "
        "came within 1 % of its own last (median over seeds); within 1 % of best: runs whose "
        "final total came within 1 % of the problem's best. Margins: each final set's worst "
        "gain and phase margin over its joints (`exojax.control.margins`), flagged below 6 dB or "
        "30°. Hip error: mean |error| on the C engine over the run's horizon.",
        "",
    ]
    if results.get("caveat"):
        lines += [f"**{results['caveat']}**", ""]
    for name, problem in results["problems"].items():
        lines += [
            f"## {name} ({problem['config']}, {problem['steps']} steps of {problem['dt']:g} s)",
            "",
            *problem_table(problem["summary"], sizes["seeds"]),
            "",
            f"Best total ITAE found: {_num(problem['summary']['best_total_itae'])}.",
            "",
            claim_line(problem["summary"]["claim"]),
            "",
        ]
    return "\n".join(lines)
