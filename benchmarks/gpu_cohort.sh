#!/usr/bin/env bash
# The cohort measurements behind benchmarks/<card>-<date>/cohort*.json and the README's Cohort
# section, one stage per device call (each within a call's 10 minutes):
#
#   bash benchmarks/gpu_cohort.sh rows        # bench --cohort: 100 and 256 patients x 30
#                                             # particles x 4000 steps, MJX (JAX's kernels), own
#                                             # models and one shared; then the C engine's rows
#   WARP_PARTS="a b c" bash benchmarks/gpu_cohort.sh warp   # the same MJX rows on Warp's kernels
#   ITERATIONS=10 IMPL=jax bash benchmarks/gpu_cohort.sh tune   # the per_patient cohort run
#                                             # (experiments/cohort-gpu.toml) with fewer iterations
#   bash benchmarks/gpu_cohort.sh all         # rows, then tune in what is left of one call
#   bash benchmarks/gpu_cohort.sh devices     # several GPUs: 256 patients on 1, 2, 4 (8) of
#                                             # them, and 256 patients per GPU
#
# Wheels and warp's parts as benchmarks/gpu_setup.sh describes; figures land in $OUT as each ends.
set -u
stage=${1:?usage: bash benchmarks/gpu_cohort.sh rows|warp|tune|all|devices}
. benchmarks/gpu_setup.sh
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee -a "$log"
bench="python3 -m exojax.experiments.bench --batches --cpu-batches --no-tune --cohort --repeats ${REPEATS:-2}"
# PATIENTS="256" times the larger row alone (the default: both); REPEATS the timed calls a row.
sizes="--cohort-patients ${PATIENTS:-100 256}"
case $stage in
  rows)
    section cohort_mjx_jax "${MJX_LIMIT:-330}" $bench $sizes --out /tmp/cj --cohort-backends mjx --cohort-impl jax
    cp /tmp/cj/results.json "$out/cohort_mjx_jax.json"
    section cohort_c_engine "${C_LIMIT:-220}" $bench $sizes --out /tmp/cc --cohort-backends mujoco
    cp /tmp/cc/results.json "$out/cohort_c_engine.json"
    ;;
  warp)
    section cohort_mjx_warp 400 $bench $sizes --out /tmp/cw --cohort-backends mjx --cohort-impl warp
    cp /tmp/cw/results.json "$out/cohort_mjx_warp.json"
    ;;
  all)
    # When one call may be all there is: the rows, then the tune in what is left of the call
    # (cut by its limit, its log still has the Z-N stage's time and each iteration's).
    MJX_LIMIT=${MJX_LIMIT:-250} C_LIMIT=${C_LIMIT:-150} bash "$0" rows
    LIMIT=$((${CALL_S:-580} - SECONDS)) ITERATIONS=${ITERATIONS:-10} bash "$0" tune
    ;;
  devices)
    # Several GPUs of one host: strong scaling (256 patients on 1, 2, 4, 8 of them), then weak
    # (256 patients per GPU), MJX's rows each recording the collectives compiled into its call.
    gpus=$(nvidia-smi -L | wc -l)
    counts=$(for n in 1 2 4 8; do [ "$n" -le "$gpus" ] && echo "$n"; done | xargs)
    section cohort_strong "${STRONG_LIMIT:-300}" $bench --cohort-patients 256 --out /tmp/cs \
      --cohort-backends mjx --cohort-impl "${IMPL:-jax}" --cohort-devices $counts
    cp /tmp/cs/results.json "$out/cohort_strong.json"
    for n in $counts; do
      [ "$n" -gt 1 ] || continue
      section "cohort_weak_$n" "${WEAK_LIMIT:-120}" $bench --cohort-patients $((256 * n)) \
        --out "/tmp/cw$n" --cohort-backends mjx --cohort-impl "${IMPL:-jax}" --cohort-devices "$n"
      cp "/tmp/cw$n/results.json" "$out/cohort_weak_$n.json"
    done
    ;;
  tune)
    sed -e "s/^iterations = .*/iterations = ${ITERATIONS:-150}/" \
      -e "s/^mjx_impl = .*/mjx_impl = \"${IMPL:-jax}\"/" experiments/cohort-gpu.toml > /tmp/cohort.toml
    section cohort_tune "${LIMIT:-540}" python3 -m exojax cohort --config /tmp/cohort.toml \
      --out runs/cohort-gpu --force
    cp runs/cohort-gpu/cohort.json runs/cohort-gpu/report.md "$out/" 2>/dev/null
    ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
