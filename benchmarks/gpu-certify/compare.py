"""A certificate against a reference of the first worlds of the same draw (MJX's against the
C engine's, or the C engine's against its converged solve, `c_solved.py`).

The first n worlds of a larger draw are the same n worlds (`exojax.body.uncertainty`), so the
reference's n worlds are compared world by world with the first n of the certificate's: ITAE
relative difference (the issue's test: at most 1e-3), max error (deg), saturation and
divergence. Standard library only: it runs beside the stages, whatever they left.

    python3 compare.py --certificate MJX/certificate.json --reference C/certificate.json \
        --out compare.json
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib

TOLERANCE = 1e-3  # ITAE, relative


def _number(value) -> float:
    return math.inf if value is None else float(value)


def compare(mjx: dict, c: dict, tolerance: float = TOLERANCE) -> dict:
    """`mjx`: the certificate (any engine); `c`: the reference, of its first worlds."""
    n = c["draws"]
    if mjx["seed"] != c["seed"] or mjx["draws"] < n:
        raise SystemExit("the certificates are not of one draw: another seed, or fewer worlds")
    per_mjx, per_c = mjx["per_world"], c["per_world"]
    rows = []
    for i in range(n):
        a, b = _number(per_mjx["itae"][i]), _number(per_c["itae"][i])
        both = math.isfinite(a) and math.isfinite(b)
        rows.append(
            {
                "world": i,
                "itae_mjx": a if math.isfinite(a) else None,
                "itae_c": b if math.isfinite(b) else None,
                "itae_relative": abs(a - b) / abs(b) if both and b else None,
                "max_error_deg_difference": abs(
                    _number(per_mjx["max_error_deg"][i]) - _number(per_c["max_error_deg"][i])
                ),
                "saturation_difference": abs(
                    _number(per_mjx["saturation"][i]) - _number(per_c["saturation"][i])
                ),
                "diverged_agree": per_mjx["diverged"][i] == per_c["diverged"][i],
                "passed_agree": mjx["per_world_passed"][i] == c["per_world_passed"][i],
                "passed_both": mjx["per_world_passed"][i] and c["per_world_passed"][i],
            }
        )
    relative = [r["itae_relative"] for r in rows if r["itae_relative"] is not None]
    worst = max(relative, default=None)
    # Worlds that pass on both hold their commands off the torque limits (at most [certify]
    # max_saturation of the samples); one that sits at a limit for most of its samples turns
    # a rounding difference into another sequence of saturated steps.
    passing = [
        r["itae_relative"] for r in rows if r["passed_both"] and r["itae_relative"] is not None
    ]
    return {
        "worlds": n,
        "seed": c["seed"],
        "steps": c["steps"],
        "dt": c["dt"],
        "engines": [mjx.get("engine"), c.get("engine")],
        "devices": [mjx.get("device"), c.get("device")],
        "finite_both": len(relative),
        "itae_max_relative": worst,
        "itae_tolerance": tolerance,
        "itae_within_tolerance": worst is not None and worst <= tolerance,
        "passing_both": sum(r["passed_both"] for r in rows),
        "itae_max_relative_passing": max(passing, default=None),
        "max_error_deg_max_difference": max(r["max_error_deg_difference"] for r in rows),
        "saturation_max_difference": max(r["saturation_difference"] for r in rows),
        "diverged_disagree": sum(not r["diverged_agree"] for r in rows),
        "passed_disagree": sum(not r["passed_agree"] for r in rows),
        "per_world": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--certificate", type=pathlib.Path, required=True, help="certificate.json")
    ap.add_argument(
        "--reference", type=pathlib.Path, required=True, help="of the same draw, its first worlds"
    )
    ap.add_argument("--out", type=pathlib.Path, required=True)
    args = ap.parse_args()
    found = compare(
        json.loads(args.certificate.read_text()), json.loads(args.reference.read_text())
    )
    args.out.write_text(json.dumps(found, indent=2) + "\n")
    shown = {k: v for k, v in found.items() if k != "per_world"}
    print("compare:", json.dumps(shown))


if __name__ == "__main__":
    main()
