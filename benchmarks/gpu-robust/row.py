"""One row of benchmarks/gpu_robust.sh's rows.jsonl, from a stage's run directory.

A tune's row reads result.json where the run finished, else the last checkpoint it committed
(a tune stopped by its limit still gives every iteration's time); a certify's row reads
certificate.json. Standard library only: it runs beside the stage, whatever the stage left.

    python3 row.py --rows OUT/rows.jsonl --stage mjx_tune --kind tune --dir RUN \
        --card "NVIDIA H100" --command "..." --wall 123.4 --rc 0 --limit 400 [--note TEXT]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import statistics


def _json(path: pathlib.Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _history(run: pathlib.Path) -> dict | None:
    """The run's history: history.json once finished, else the newest committed checkpoint's
    (orbax keeps the last two; a run's history there is under "runs")."""
    finished = _json(run / "history.json")
    if finished is not None:
        return finished
    steps = sorted(
        (int(p.name) for p in (run / "checkpoints").glob("*") if p.name.isdigit()), reverse=True
    )
    for step in steps:
        saved = _json(run / "checkpoints" / str(step) / "history" / "metadata")
        if saved is not None:
            return saved["runs"][0] if "runs" in saved else saved
    return None


def tune_row(run: pathlib.Path) -> dict:
    result = _json(run / "result.json")
    history = _history(run) or {}
    seconds = [float(s) for s in history.get("iteration_s", [])]
    elapsed = [float(s) for s in history.get("elapsed_s", [])]
    later = seconds[1:]  # the first iteration carries the compile (MJX) and the first build
    row = {
        "finished": result is not None,
        "iterations_done": len(seconds),
        "first_iteration_s": seconds[0] if seconds else None,
        "median_iteration_s": statistics.median(later) if later else None,
        "mean_iteration_s": statistics.fmean(later) if later else None,
        # elapsed_s counts from the run's start: Z-N and the setup come before iteration 1
        "before_first_iteration_s": elapsed[0] - seconds[0] if seconds and elapsed else None,
        "iteration_s": seconds,
        "run": _json(run / "run.json"),
    }
    if result is not None:
        row.update(
            wall_s_result=result.get("wall_s"),
            itae=result.get("itae"),
            backend=result.get("backend"),
            device=result.get("device"),
            particles=result.get("particles"),
            iterations=result.get("iterations"),
            worlds=(result.get("uncertainty") or {}).get("draws"),
            combined=(history.get("combined") or [None])[-1],
        )
    return row


def certify_row(run: pathlib.Path) -> dict:
    cert = _json(run / "certificate.json")
    if cert is None:
        return {"finished": False}
    keys = ("draws", "steps", "dt", "engine", "device", "passed", "pass_rate", "lower_bound_95")
    row = {"finished": True, **{k: cert.get(k) for k in keys}}
    # The certificate's own split (worlds drawn, put, compile, run), where it has one.
    row["seconds"] = cert.get("seconds")
    row["failures_by_criterion"] = cert.get("failures_by_criterion")
    row["itae_median"] = cert.get("summary", {}).get("itae", {}).get("median")
    row["max_error_deg_median"] = cert.get("summary", {}).get("max_error_deg", {}).get("median")
    return row


def main() -> None:
    ap = argparse.ArgumentParser()
    for name in ("rows", "stage", "dir", "card", "command"):
        ap.add_argument(f"--{name}", required=True)
    ap.add_argument("--kind", choices=("tune", "certify"), required=True)
    ap.add_argument("--wall", type=float, required=True, help="the stage's wall time, s")
    ap.add_argument("--rc", type=int, required=True)
    ap.add_argument("--limit", type=int, required=True, help="the stage's time limit, s")
    ap.add_argument("--note", default="")
    args = ap.parse_args()
    run = pathlib.Path(args.dir)
    row = {
        "stage": args.stage,
        "card": args.card,
        "host_threads": os.cpu_count(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": args.command,
        "wall_s": args.wall,
        "rc": args.rc,
        "limit_s": args.limit,
        "stopped_by_limit": args.rc in (124, 137),
        **(tune_row(run) if args.kind == "tune" else certify_row(run)),
    }
    if args.note:
        row["note"] = args.note
    with open(args.rows, "a") as f:
        f.write(json.dumps(row) + "\n")
    shown = {k: v for k, v in row.items() if k not in ("iteration_s", "run", "command")}
    print("row:", json.dumps(shown))


if __name__ == "__main__":
    main()
