#!/usr/bin/env bash
# The C engine on a GPU host's CPU threads, native loop against the NumPy loop, one machine:
# the throughput rows at 31, 256 and 2048 simulations with the open-loop floor timed in turn,
# and the paper-sized tune (Z-N included) on the C engine; then the same rows and tune with the
# native loop turned off (EXOJAX_NATIVE=0), the NumPy loop as before the change.
# Usage, from the repository root with mujoco and numba importable:
#   bash benchmarks/gpu_native.sh OUT [quick]
# OUT receives results.json and a log per part (the tunes' run folders stay in a temporary one).
# quick: the native part alone, one timing a row (for a short lease).
set -euo pipefail
out=${1:?usage: bash benchmarks/gpu_native.sh OUT [quick]}
repeats=3
[ "${2:-}" = quick ] && repeats=1
work=$(mktemp -d)
mkdir -p "$out"
python3 -c "from exojax import native; assert native.available(), 'native loop unavailable'"
rows=(--batches --cpu-batches 31 256 2048)
python3 -m exojax.experiments.bench --out "$work/native" "${rows[@]}" --repeats "$repeats" \
  --tune-backends mujoco 2>&1 | tee "$out/log_native.txt"
cp "$work/native/results.json" "$out/native.json"
[ "${2:-}" = quick ] && exit 0
EXOJAX_NATIVE=0 python3 -m exojax.experiments.bench --out "$work/numpy" "${rows[@]}" \
  --repeats 1 --no-floor --tune-backends mujoco 2>&1 | tee "$out/log_numpy.txt"
cp "$work/numpy/results.json" "$out/numpy.json"
