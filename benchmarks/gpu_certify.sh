#!/usr/bin/env bash
# certify on MJX in one batch (issue 27; benchmarks/gpu-certify/README.md), in one device call:
#
#   bash benchmarks/gpu_certify.sh all   # every stage below, in this order
#   bash benchmarks/gpu_certify.sh mjx   # the exact-model paper set on DRAWS (1000) worlds x
#                                        # 4000 steps on MJX, twice: cold (every compile), then
#                                        # warm (the compile read from the persistent cache the
#                                        # first wrote): the wall time, and certificate.json's
#                                        # split (worlds, put, compile, run)
#   bash benchmarks/gpu_certify.sh c     # the C engine on the first COMPARE (20) of those worlds
#                                        # (the first n of a draw are the same n worlds), then
#                                        # $OUT/compare.json: MJX against it world by world; and
#                                        # $OUT/compare-solved.json: MJX against the C engine
#                                        # with its solver converged (c_solved.py)
#   bash benchmarks/gpu_certify.sh c_all # the C engine on all DRAWS worlds, every host core
#                                        # (C_ALL=0 leaves it out of `all`)
#   bash benchmarks/gpu_certify.sh warp  # pytest -q -k warp on the card, where warp's parts are
#                                        # carried (WARP_PARTS) and pytest imports; else skipped
#
# PRECISION=float64 runs MJX's certifies in double precision (`certify --precision`), the C
# engine's arithmetic: what the 1e-3 comparison with the C engine needs on worlds at a torque
# limit (benchmarks/cpu-2026-12-25/dry-friction/).
#
# The worlds: benchmarks/gpu-robust/robust.toml's [uncertainty] (model fields only, the ideal
# loop of the paper's run that tuned the set). SCALE=tiny is the same script at a size a CPU
# runs in minutes (200 steps, 8 worlds, 4 compared), to try it end to end: with
# PY=.venv/bin/python on a machine without the device's wheels.
#
# Every stage appends one row to $OUT/rows.jsonl (benchmarks/gpu-robust/row.py: the card, the
# date, the command, its wall time and exit status, the certificate's figures); the log is
# $OUT/log.txt; the certificates are $OUT/<stage>-certificate.json. Wheels as
# benchmarks/gpu_setup.sh describes (.whl in the call's carry).
set -u
stage=${1:?usage: bash benchmarks/gpu_certify.sh mjx|c|c_all|warp|all}
. benchmarks/gpu_setup.sh
here=benchmarks/gpu-certify
py=${PY:-python3}
runs=${RUNS:-/tmp/gpu-certify}
rows="$out/rows.jsonl"
mkdir -p "$runs"
card=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -n 1)
card=${card:-none}
gains=${GAINS:-benchmarks/cpu-2026-12-22/paper-result.json}
# The warm run's compile comes from here; emptied before the cold one.
export JAX_COMPILATION_CACHE_DIR=$runs/jax-cache

case ${SCALE:-full} in
  full)
    config=${CONFIG:-benchmarks/gpu-robust/robust.toml} draws=${DRAWS:-1000}
    compare=${COMPARE:-20}
    ;;
  tiny)
    config=$runs/tiny.toml draws=${DRAWS:-8} compare=${COMPARE:-4}
    sed -e 's/^steps = 4000$/steps = 200/' benchmarks/gpu-robust/robust.toml >"$config"
    ;;
  *) echo "SCALE must be full or tiny" >&2; exit 2 ;;
esac

timed() {  # timed NAME LIMIT COMMAND...: run with a limit, log it, append its row
  local name=$1 limit=$2 start rc wall
  shift 2
  echo "== $name ($(date -u +%T), limit ${limit}s): $*" | tee -a "$log"
  start=$(date +%s.%N)
  timeout -k 10 "$limit" "$@" 2>&1 | grep --line-buffered -v -e '^WARNING: All log messages' \
    -e '^E0000' | tee -a "$log"
  rc=${PIPESTATUS[0]}
  wall=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }')
  echo "== $name: rc $rc, $wall s" | tee -a "$log"
  "$py" benchmarks/gpu-robust/row.py --rows "$rows" --stage "$name" --kind certify \
    --dir "$runs/$name" --card "$card" --command "$*" --wall "$wall" --rc "$rc" \
    --limit "$limit" --note "${NOTE:-}" 2>&1 | tee -a "$log"
  [ -f "$runs/$name/certificate.json" ] &&
    cp "$runs/$name/certificate.json" "$out/$name-certificate.json"
  return 0
}

certify() {  # certify NAME BACKEND DRAWS LIMIT
  timed "$1" "$4" "$py" -m exojax certify --gains "$gains" --config "$config" --draws "$3" \
    --backend "$2" --precision "${PRECISION:-float32}" --out "$runs/$1"
}

case $stage in
  mjx)
    rm -rf "$JAX_COMPILATION_CACHE_DIR"
    certify mjx_cold mjx "$draws" "${MJX_LIMIT:-240}"
    certify mjx_warm mjx "$draws" "${MJX_LIMIT:-240}"
    # Its row holds its seconds; its worlds and figures are the cold run's (at most 8 files
    # come back from a call).
    rm -f "$out/mjx_warm-certificate.json"
    ;;
  c)
    if [ ! -f "$runs/mjx_cold/certificate.json" ]; then
      echo "== c: no MJX certificate to compare (run the mjx stage first)" | tee -a "$log"
      exit 1
    fi
    certify c_first mujoco "$compare" "${C_LIMIT:-120}"
    "$py" "$here/compare.py" --certificate "$runs/mjx_cold/certificate.json" \
      --reference "$runs/c_first/certificate.json" --out "$out/compare.json" 2>&1 | tee -a "$log"
    # The same worlds on the C engine with its solver run to convergence (c_solved.py says
    # why): which engine the difference above belongs to.
    section c_solved "${C_LIMIT:-120}" "$py" "$here/c_solved.py" --gains "$gains" \
      --config "$config" --draws "$compare" --out "$runs/c_solved.json"
    "$py" "$here/compare.py" --certificate "$runs/mjx_cold/certificate.json" \
      --reference "$runs/c_solved.json" --out "$out/compare-solved.json" 2>&1 | tee -a "$log"
    "$py" "$here/compare.py" --certificate "$runs/c_first/certificate.json" \
      --reference "$runs/c_solved.json" --out "$out/compare-c-solved.json" 2>&1 | tee -a "$log"
    ;;
  c_all)
    certify c_all mujoco "$draws" "${C_ALL_LIMIT:-150}"
    ;;
  warp)
    if [ -z "${WARP_PARTS:-}" ] || ! "$py" -c "import pytest, warp" >/dev/null 2>&1; then
      echo "== warp: skipped (warp's parts not carried, or no pytest)" | tee -a "$log"
    else
      # The tests' conftest keeps JAX on the CPU unless told; warp's kernels run on the card.
      JAX_PLATFORMS=cuda,cpu section warp_tests "${WARP_LIMIT:-240}" \
        "$py" -m pytest -q -k warp tests
    fi
    ;;
  all)
    { nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1
      nproc; grep -m 1 "model name" /proc/cpuinfo; git rev-parse HEAD 2>/dev/null; } |
      tee -a "$log"
    bash "$0" mjx
    bash "$0" c
    [ "${C_ALL:-1}" = 1 ] && bash "$0" c_all
    bash "$0" warp
    ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
