#!/usr/bin/env bash
# The robust tune and certify measurements (benchmarks/gpu-robust/README.md), fitted to one
# device call of 10 minutes:
#
#   bash benchmarks/gpu_robust.sh c         # the robust tune on the C engine (every host core)
#                                           # for C_ITERATIONS (5) iterations: its rate
#   bash benchmarks/gpu_robust.sh mjx       # the same tune on MJX (JAX's kernels) for
#                                           # ITERATIONS (150), cut at LIMIT s: its rate, and a
#                                           # set where it ends in time
#   bash benchmarks/gpu_robust.sh certify   # the MJX set (else the C engine's) and the
#                                           # exact-model paper set, each on DRAWS (1000) fresh
#                                           # worlds on the C engine, every core
#   MJX_IMPL=warp bash benchmarks/gpu_robust.sh mjx   # the tune on MJX with Warp's kernels
#                                           # (warp's parts unpacked: gpu_setup.sh), as
#                                           # warp_tune; RESUME=1 continues a run that an
#                                           # earlier call of the held machine left unfinished;
#                                           # WORLDS=E tunes on E worlds instead of 64
#   bash benchmarks/gpu_robust.sh all       # c, then mjx in what is left less CERT_RESERVE
#                                           # (ITERATIONS unset: as many as should end in
#                                           # it), then certify
#
# The tune: benchmarks/gpu-robust/robust.toml (default subject, 30 particles, E = 64 worlds
# that change model fields only, CVaR_0.25, 4000 steps of 2 ms, the ideal loop). `all` runs the
# C engine first, as it is short and bounded, so that MJX gets whatever its measured time left.
# SCALE=tiny is the same script at a size a CPU runs in minutes (4 particles, 2 worlds,
# 2 iterations, 200 steps, 8 worlds certified), to try it end to end: with PY=.venv/bin/python
# on a machine without the device's wheels.
#
# Every stage appends one row to $OUT/rows.jsonl (the card, the date, the command, its wall
# time and exit status, each iteration's seconds read from the run, killed or not); the log is
# $OUT/log.txt; the runs (checkpoints and traces left out) are $OUT/runs.tar.gz. Wheels as
# benchmarks/gpu_setup.sh describes (.whl in the call's carry).
set -u
stage=${1:?usage: bash benchmarks/gpu_robust.sh c|mjx|certify|all}
. benchmarks/gpu_setup.sh
here=benchmarks/gpu-robust
py=${PY:-python3}
runs=${RUNS:-/tmp/gpu-robust}
rows="$out/rows.jsonl"
mkdir -p "$runs"
card=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -n 1)
card=${card:-none}
# The exact-model set certify compares with: the paper's run (experiments/paper.toml, the same
# swarm, horizon and loop on the exact model), tuned on the C engine and checked in.
exact=${EXACT_GAINS:-benchmarks/cpu-2026-12-22/paper-result.json}

case ${SCALE:-full} in
  full)
    config=${CONFIG:-$here/robust.toml} particles=30 draws=${DRAWS:-1000}
    iterations=${ITERATIONS:-150} c_iterations=${C_ITERATIONS:-5}
    ;;
  tiny)
    config=$runs/tiny.toml particles=4 draws=${DRAWS:-8}
    iterations=${ITERATIONS:-2} c_iterations=${C_ITERATIONS:-2}
    sed -e 's/^draws = 64$/draws = 2/' -e 's/^steps = 4000$/steps = 200/' \
      "$here/robust.toml" >"$config"
    ;;
  *) echo "SCALE must be full or tiny" >&2; exit 2 ;;
esac
mjx_name=mjx_tune tune_config=$config
if [ -n "${WORLDS:-}" ]; then  # WORLDS=E: the tune's [uncertainty] draws (64 in the configs)
  sed -e "s/^draws = 64\$/draws = $WORLDS/" "$tune_config" >"$runs/worlds.toml"
  grep -q "^draws = $WORLDS\$" "$runs/worlds.toml" || { echo "no draws = 64 in $config" >&2; exit 2; }
  tune_config=$runs/worlds.toml
fi
if [ "${MJX_IMPL:-jax}" = warp ]; then
  sed -e 's/^mjx_impl = "jax"$/mjx_impl = "warp"/' "$tune_config" >"$runs/warp.toml"
  grep -q '^mjx_impl = "warp"$' "$runs/warp.toml" || { echo "no mjx_impl in $config" >&2; exit 2; }
  tune_config=$runs/warp.toml mjx_name=warp_tune
fi

timed() {  # timed NAME KIND DIR LIMIT COMMAND...: run with a limit, log it, append its row
  local name=$1 kind=$2 dir=$3 limit=$4 start rc wall
  shift 4
  echo "== $name ($(date -u +%T), limit ${limit}s): $*" | tee -a "$log"
  start=$(date +%s.%N)
  timeout -k 10 "$limit" "$@" 2>&1 | grep --line-buffered -v -e '^WARNING: All log messages' \
    -e '^E0000' | tee -a "$log"
  rc=${PIPESTATUS[0]}
  wall=$(awk -v a="$start" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }')
  echo "== $name: rc $rc, $wall s" | tee -a "$log"
  "$py" "$here/row.py" --rows "$rows" --stage "$name" --kind "$kind" --dir "$dir" \
    --card "$card" --command "$*" --wall "$wall" --rc "$rc" --limit "$limit" \
    --note "${NOTE:-}" 2>&1 | tee -a "$log"
  tar -czf "$out/runs.tar.gz" -C "$runs" --exclude=checkpoints --exclude=worst-traces.npz . \
    2>/dev/null
  return "$rc"
}

tune() {  # tune NAME ENGINE ITERATIONS LIMIT
  local flag=--force
  [ -n "${RESUME:-}" ] && [ -d "$runs/$1/checkpoints" ] && flag=--resume
  timed "$1" tune "$runs/$1" "$4" "$py" -m exojax tune --config "$tune_config" --backend "$2" \
    --iterations "$3" --particles "$particles" --out "$runs/$1" "$flag"
  [ -f "$runs/$1/result.json" ] && cp "$runs/$1/result.json" "$out/$1-result.json"
  return 0
}

certify_one() {  # certify_one NAME GAINS LIMIT
  timed "$1" certify "$runs/$1" "$3" "$py" -m exojax certify --gains "$2" --config "$config" \
    --draws "$draws" --out "$runs/$1"
  [ -f "$runs/$1/certificate.json" ] && cp "$runs/$1/certificate.json" "$out/$1-certificate.json"
  return 0
}

left() {  # left RESERVE: the seconds of the call left after RESERVE, at least 15
  local s=$((${CALL_S:-570} - SECONDS - $1))
  echo $((s > 15 ? s : 15))
}

case $stage in
  c)
    tune c_tune mujoco "$c_iterations" "${C_LIMIT:-150}"
    ;;
  mjx)
    tune "$mjx_name" mjx "$iterations" "${LIMIT:-540}"
    ;;
  certify)
    first=$(left 0)
    first=$((first < ${CERT_LIMIT:-90} ? first : ${CERT_LIMIT:-90}))
    # The robust set of the MJX tune where it finished, else the C engine's (few iterations);
    # the exact-model set on the same worlds (certify's seed) for the side by side.
    if [ -f "$runs/$mjx_name/result.json" ]; then
      certify_one "certify_robust_${mjx_name%_tune}" "$runs/$mjx_name/result.json" "$first"
      certify_one certify_exact "$exact" "$(left 0)"
    else
      echo "== no MJX set (its tune did not finish): the exact set, then the C engine's" |
        tee -a "$log"
      certify_one certify_exact "$exact" "$first"
      [ -f "$runs/c_tune/result.json" ] &&
        certify_one certify_robust_c "$runs/c_tune/result.json" "$(left 0)"
    fi
    ;;
  all)
    nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>&1 |
      tee -a "$log"
    { nproc; grep -m 1 "model name" /proc/cpuinfo; git rev-parse HEAD 2>/dev/null; } |
      tee -a "$log"
    bash "$0" c
    # MJX gets the call less what certify needs: two certifies of about 15 s each on 16 cores
    # (1000 worlds x 4000 steps took 53 ms a world on 2 busy cores here).
    limit=$(left "${CERT_RESERVE:-80}")
    its=${ITERATIONS:-}
    if [ -z "$its" ] && [ "${SCALE:-full}" = full ]; then
      # As many iterations as should end inside the limit, so that the run ends with its set
      # (and pays its final candidates' compile, part of a real run's time): MJX_FIXED_S for
      # Z-N, the two compiles and the last evaluation, MJX_ITER_S an iteration (the H100's
      # 2026-12-22 cohort rows put about 5.2 s on 31 x 64 rollouts, plus the loop's host work).
      its=$(awk -v l="$limit" -v f="${MJX_FIXED_S:-100}" -v r="${MJX_ITER_S:-6.5}" \
        'BEGIN { n = int((l - f) / r); print (n > 150 ? 150 : (n < 2 ? 2 : n)) }')
      echo "== mjx_tune: $its iterations planned in ${limit} s" | tee -a "$log"
    fi
    ITERATIONS=$its LIMIT=$limit bash "$0" mjx
    CALL_S=$((${CALL_S:-570} - SECONDS)) bash "$0" certify
    ;;
  *) echo "unknown stage $stage" >&2; exit 2 ;;
esac
