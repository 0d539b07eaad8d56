"""A certificate's files: certificate.json (everything `exojax.certify.score.certify` returns),
report.md (the pass rate, its bound, the criteria, the worst worlds with their parameters),
certify.png (ITAE and max error over the draws, the criteria marked) and worst-traces.npz (the
worst worlds re-simulated: world, t, qref, q, ctrl, tau)."""

from __future__ import annotations

import pathlib

import numpy as np

from exojax.runs import jsonio
from exojax.runs.markdown import number, table

FILES = ("certificate.json", "report.md", "certify.png", "worst-traces.npz")

# What a world's parameters are called in the report (exojax.body.uncertainty.World).
PARAMETERS = (
    "trunk_mass",
    "thigh_mass",
    "shank_mass",
    "foot_mass",
    "exo_mass",
    "motor_lag",
    "damping",
    "frictionloss",
    "delay_periods",
    "noise_std",
    "contact_friction",
    "contact_timeconst",
    "support_stiffness",
    "support_fraction",
    "weak_leg",
    "weak_scale",
)


def write(out: pathlib.Path, certificate: dict, command: str = "", traces=None) -> None:
    """The files into `out` (made where missing); worst-traces.npz where `traces` (the worst
    worlds re-simulated, `exojax.certify.score.worst_traces`) are given."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    jsonio.write_json(out / "certificate.json", certificate)
    (out / "report.md").write_text(markdown(certificate, command))
    figure(certificate, out / "certify.png")
    if traces is not None:
        np.savez(out / "worst-traces.npz", **traces)


def markdown(c: dict, command: str = "") -> str:
    crit = c["criteria"]
    lines = [
        "# Certificate",
        "",
        f"{c['passed']} of {c['draws']} fresh worlds pass ({c['pass_rate']:.1%}); the pass rate "
        f"is at least **{c['lower_bound_95']:.3f}** with 95 % confidence (one-sided "
        "Clopper-Pearson bound; Clopper & Pearson 1934, Biometrika 26:404).",
        "",
        f"Worlds: {c['draws']} drawn from `[uncertainty]`'s ranges with seed {c['seed']} "
        f"as certify's own (never a tune's worlds); {_engine(c)}, "
        f"{c['steps']} steps of {c['dt'] * 1e3:g} ms, the evaluation noise stream.",
    ]
    if c.get("subjects"):
        s = c["subjects"]
        span = {k: (min(x[k] for x in s), max(x[k] for x in s)) for k in ("height_m", "mass_kg")}
        lines += [
            "",
            f"Subjects: {len(s)} drawn by the cohort's sampler (`[cohort]`'s ranges, the worlds' "
            f"seed), world i on subject i mod {len(s)}: {span['height_m'][0]:g}-"
            f"{span['height_m'][1]:g} m, {span['mass_kg'][0]:g}-{span['mass_kg'][1]:g} kg.",
        ]
    if c["nominal_ranges"]:
        nominal = "**Every range of `[uncertainty]` is nominal: each world is the exact model.**"
        lines += ["", nominal]
    if command:
        lines += ["", f"Command: `{command}`"]
    margins = "checked" if crit["margins_checked"] else "not checked (pass --margins)"
    lines += [
        "",
        "## Criteria",
        "",
        f"- max error at most {crit['max_error_deg']:g} deg on every joint",
        f"- {'no divergence' if crit['no_divergence'] else 'divergence allowed'}",
        f"- at a torque limit at most {crit['max_saturation']:.0%} of the samples",
        f"- margin floors {crit['min_gain_margin_db']:g} dB / {crit['min_phase_margin_deg']:g} "
        f"deg (0: none): {margins}",
        "",
        "Failures by criterion: "
        + (", ".join(f"{k} {v}" for k, v in c["failures_by_criterion"].items()) or "none"),
        "",
        "## Over the worlds",
        "",
    ]
    rows = [
        [key, s.get("finite", 0), *(number(s.get(q), "{:.4g}") for q in ("median", "p95", "max"))]
        for key, s in c["summary"].items()
    ]
    lines += table(["metric", "finite", "median", "95th pct", "max"], rows)
    lines += ["", f"## The {len(c['worst'])} worst worlds (traces: worst-traces.npz)", ""]
    by_subject = bool(c.get("subjects"))
    header = ["world", *(["subject"] if by_subject else []), "failed", "ITAE", "max err deg"]
    header += ["sat", *PARAMETERS]
    rows = []
    for w in c["worst"]:
        world = w["world"]
        rows.append(
            [
                world["index"],
                *([w["subject"]["id"]] if by_subject else []),
                ", ".join(w["failed"]) or "-",
                number(w["itae"], "{:.4g}"),
                number(w["max_error_deg"], "{:.3g}"),
                number(w["saturation"], "{:.3f}"),
                *(_param(world[p]) for p in PARAMETERS),
            ]
        )
    lines += table(header, rows)
    return "\n".join(lines) + "\n"


def _engine(c: dict) -> str:
    """Which engine scored the worlds, in words (a certificate written before MJX could has
    the C engine's)."""
    if c.get("engine", "mujoco") == "mujoco":
        return "the C engine"
    where = f"{c.get('mjx_impl', 'jax')}, {c.get('device', 'its device')}"
    return f"MJX ({where}; the worst worlds' traces on the C engine)"


def _param(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def figure(c: dict, path: pathlib.Path) -> None:
    """ITAE and max error of every world, failing worlds in red, the max-error limit marked."""
    from exojax.runs import plots  # noqa: PLC0415  (matplotlib only where a figure is made)

    plt = plots.plt
    per = c["per_world"]
    itae = np.array([np.inf if v is None else v for v in per["itae"]], float)
    err = np.array([np.nan if v is None else v for v in per["max_error_deg"]], float)
    failed = ~np.array(c["per_world_passed"], bool)
    index = np.arange(len(itae))
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.2), sharex=True, layout="constrained")
    finite = np.isfinite(itae)
    ax1.scatter(index[finite], itae[finite], s=6, c="tab:blue", label="world")
    ax1.scatter(index[failed & finite], itae[failed & finite], s=10, c="tab:red", label="failed")
    ax1.set_ylabel("ITAE (rad s²)")
    ax1.set_yscale("log")
    ax1.legend(loc="upper right", fontsize=8)
    ax2.scatter(index, err, s=6, c="tab:blue")
    ax2.scatter(index[failed], err[failed], s=10, c="tab:red")
    ax2.axhline(c["criteria"]["max_error_deg"], color="black", linestyle=":", label="limit")
    ax2.set_ylabel("max error (deg)")
    ax2.set_xlabel("world")
    ax2.legend(loc="upper right", fontsize=8)
    ax1.set_title(
        f"{c['passed']}/{c['draws']} pass, 95 % lower bound {c['lower_bound_95']:.3f}",
        fontsize=10,
    )
    fig.savefig(path, dpi=120)
    plt.close(fig)
