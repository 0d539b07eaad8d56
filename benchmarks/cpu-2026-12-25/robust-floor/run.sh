#!/bin/bash
# The exact set and three robust sets (floor_over max / mean / cvar), each certified on the same
# 1 000 fresh worlds of benchmarks/cpu-2026-12-22/robust/robust.toml.
# Run from the repository root: bash benchmarks/cpu-2026-12-25/robust-floor/run.sh [worlds] [runs-dir]
set -euo pipefail
HERE=benchmarks/cpu-2026-12-25/robust-floor
N=${1:-1000}
RUNS=${2:-/tmp/robust-floor-runs}
PY=.venv/bin/python
mkdir -p "$RUNS"
{ date -u; nproc; grep -m1 "model name" /proc/cpuinfo; uptime; git rev-parse HEAD; } > $HERE/machine.txt
for name in exact max mean cvar; do
  /usr/bin/time -f "%e s wall" $PY -m exojax tune --config $HERE/$name.toml --out "$RUNS/$name" --force \
    > $HERE/$name-tune.log 2>&1
  cp "$RUNS/$name/result.json" $HERE/$name-result.json
  /usr/bin/time -f "%e s wall" $PY -m exojax certify --gains "$RUNS/$name/result.json" \
    --config benchmarks/cpu-2026-12-22/robust/robust.toml --draws "$N" --out "$RUNS/$name-certify" \
    > $HERE/$name-certify.log 2>&1
  cp "$RUNS/$name-certify/certificate.json" $HERE/$name-certificate.json
done
date -u >> $HERE/machine.txt
