"""A cohort's figures: each patient's tuned gains against height and mass with the schedule
drawn through them, and the held-out patients' ITAE ratios per method."""

from __future__ import annotations

import pathlib

import numpy as np

from exojax.cohort import heldout as cohort_heldout
from exojax.cohort import schedule as cohort_schedule
from exojax.runs.plots import REFERENCE_STYLE, legend_below, plt


def gains_vs_subject(result: dict, schedule: dict, path: pathlib.Path) -> None:
    """Each patient's own tuned gains against height and mass (filled: training, hollow: held
    out), with the schedule drawn through them: its prediction along each axis, the other
    values at the training patients' means."""

    patients = {p["id"]: p for p in result["patients"]}
    tuned = {pid: e["gains"] for pid, e in result["per_patient"].items() if pid != "default"}
    groups, gains = schedule["groups"], schedule["gains"]
    train = [p for p in result["patients"] if p["split"] == "train"]
    means = {k: float(np.mean([p[k] for p in train])) for k in ("height", "mass", "period")}
    fig, axes = plt.subplots(len(gains), 2, figsize=(8.0, 7.5), layout="constrained", squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for col, axis in enumerate(("height", "mass")):
        lo, hi = schedule["fit_range"][axis]
        span = np.linspace(lo, hi, 50)
        values = {**means, axis: span}
        line = np.stack(
            [
                cohort_schedule.predict(schedule, h, m, t)
                for h, m, t in zip(
                    *np.broadcast_arrays(values["height"], values["mass"], values["period"]),
                    strict=True,
                )
            ]
        )
        for row, gain in enumerate(gains):
            ax = axes[row, col]
            for k, group in enumerate(groups):
                c = colours[k % len(colours)]
                ax.plot(span, line[:, k, row], color=c, label=f"{group} (schedule)")
                for pid, table in tuned.items():
                    held = patients[pid]["split"] == "held_out"
                    ax.plot(
                        patients[pid][axis],
                        table[group][gain],
                        "o",
                        color=c,
                        markerfacecolor="none" if held else c,
                    )
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            ax.set_xlabel("height (m)" if axis == "height" else "mass (kg)")
            ax.set_ylabel(gain)
    fig.suptitle("own tuned gains (filled: training, hollow: held out) and the schedule")
    legend_below(fig, axes[0, 0])
    fig.savefig(path, dpi=120)
    plt.close(fig)


def heldout_ratios(headline: dict, path: pathlib.Path) -> None:
    """Each held-out patient's ITAE over its own tune's, per method (1 = as good as its own)."""

    methods = [m for m in cohort_heldout.METHODS if "itae_ratio" in headline.get(m, {})]
    fig, ax = plt.subplots(figsize=(6.4, 3.6), layout="constrained")
    for x, method in enumerate(methods):
        ratios = list(headline[method]["itae_ratio"].values())
        finite = [r for r in ratios if r == r and r != float("inf")]
        ax.plot([x] * len(finite), finite, "o", alpha=0.7)
        ax.plot([x - 0.2, x + 0.2], [headline[method]["itae_ratio_median"]] * 2, color="black")
    ax.axhline(1.0, **REFERENCE_STYLE)
    ax.set_xticks(range(len(methods)), [cohort_heldout.METHOD_LABELS[m] for m in methods])
    ax.set_yscale("log")
    ax.set_ylabel("ITAE / own tune's")
    ax.set_title("held-out patients (bar: median)")
    ax.grid(True, which="both", axis="y", alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)
