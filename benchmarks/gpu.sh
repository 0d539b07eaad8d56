#!/usr/bin/env bash
# The GPU measurements behind benchmarks/results.json and RESULTS.md, one stage per call.
#
#   bash benchmarks/gpu.sh baseline   # throughput at 30..16384 on both engines, parity, tunes
#   bash benchmarks/gpu.sh precision  # parity at full float32; command buffers (ALL=1: also XLA's
#                                     # default precision, the former solver setting), at 31
#   bash benchmarks/gpu.sh variants   # unroll, and the MJX tune (30 iterations) with and without
#                                     # command buffers
#   bash benchmarks/gpu.sh changes    # the most telling of precision and variants, in one call
#   CMDBUF=1 bash benchmarks/gpu.sh baseline   # the baseline with command buffers for the loops
#   bash benchmarks/gpu.sh alongside  # what warp is compared with: JAX at 31 and 16384, solver caps
#   WARP_PARTS="a b" bash benchmarks/gpu.sh warp  # MJX on MuJoCo Warp's kernels (--impl warp)
#
# Wheels (and warp's parts, WARP_PARTS) as benchmarks/gpu_setup.sh describes.
# Every section has its own time limit, so a slow one costs only itself; figures land in
# $OUT (or runs/gpu when OUT is unset) as each section ends.
set -u
stage=${1:?usage: bash benchmarks/gpu.sh baseline|variants|precision|changes|alongside|warp}
if [ "${CMDBUF:-0}" = 1 ] && [ "$stage" != baseline ]; then
  echo "CMDBUF=1 is for the baseline: $stage times command buffers beside a run without" >&2
  exit 2
fi
. benchmarks/gpu_setup.sh
py=python3
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.max.sm --format=csv | tee -a "$log"
$py -c "import jax, mujoco; print('jax', jax.__version__, jax.devices(), 'mujoco', mujoco.__version__)" \
  2>&1 | tail -1 | tee -a "$log"
bench="$py -m exojax.experiments.bench"
# Command buffers (CUDA graphs) for the loops too, so that their trips run on the device.
cmdbuf=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL
# CMDBUF=1 runs the baseline with them; the other stages time them beside a run without.
if [ "${CMDBUF:-0}" = 1 ]; then
  export XLA_FLAGS="${XLA_FLAGS:-} $cmdbuf"
  echo "XLA_FLAGS=$XLA_FLAGS" | tee -a "$log"
fi

# The paper's batch beside its baseline: the solver caps the model had before (4 iterations, 8
# line search) and XLA's default precision. Three stages end with them.
at31="--batches 31 --cpu-batches 31 --repeats 1 --no-tune"
former_caps_and_default() {
  section solver_before 45 $bench --out /tmp/s0 $at31 --option iterations=4 ls_iterations=8
  cp /tmp/s0/results.json "$out/p_solver_before.json"
  section default 45 $bench --out /tmp/s1 $at31 --precision default
  cp /tmp/s1/results.json "$out/p_default.json"
}

case $stage in
baseline)
  section throughput 330 $bench --out /tmp/b0 --batches 30 256 1024 4096 16384 \
    --cpu-batches 30 91 256 1024 4096 --repeats 1 --no-tune
  cp /tmp/b0/results.json "$out/throughput.json"
  cp /tmp/b0/throughput.png "$out/throughput.png"
  section parity 60 $py -m exojax.experiments.parity --steps 1000 --particles 8 \
    --out "$out/parity.json"
  # The C engine's tune first: its time is predictable, the MJX one is what is measured.
  section tune 190 $bench --out /tmp/t0 --batches --cpu-batches --tune-backends mujoco mjx
  cp /tmp/t0/results.json "$out/tune.json"
  ;;
variants)
  # Unroll at the paper's batch beside its baseline, and the MJX tune, shortened to 30 of its
  # 150 iterations so that it fits a call (Z-N, compile and steady iterations are recorded
  # apart), with and without command buffers.
  v="--batches 31 --cpu-batches --repeats 1 --no-tune"
  section base 45 $bench --out /tmp/v0 $v
  cp /tmp/v0/results.json "$out/v_base.json"
  section unroll4 60 $bench --out /tmp/v1 $v --unroll 4
  cp /tmp/v1/results.json "$out/v_unroll4.json"
  t="--batches --cpu-batches --tune-backends mjx --tune-iterations 30"
  section tune_mjx 200 $bench --out /tmp/v2 $t
  cp /tmp/v2/results.json "$out/v_tune_mjx.json"
  section tune_mjx_cmdbuf 200 env XLA_FLAGS=$cmdbuf $bench --out /tmp/v3 $t
  cp /tmp/v3/results.json "$out/v_tune_mjx_cmdbuf.json"
  ;;
precision)
  # The parity fix and the two cheapest speed changes at the paper's batch, each beside a
  # baseline in this call (one repeat each, to keep the call short).
  section parity 45 $py -m exojax.experiments.parity --steps 1000 --particles 8 \
    --out "$out/parity_highest.json"
  section step_cost 40 $py -m exojax.experiments.step_cost --out "$out/step_cost.json"
  section highest 45 $bench --out /tmp/p0 $at31
  cp /tmp/p0/results.json "$out/p_highest.json"
  section cmdbuf 45 env XLA_FLAGS=$cmdbuf $bench --out /tmp/p2 $at31
  cp /tmp/p2/results.json "$out/p_cmdbuf.json"
  if [ "${ALL:-0}" = 1 ]; then  # the rest, where there is time
    former_caps_and_default
  fi
  ;;
changes)
  # What fits one call when machines are scarce, most telling first: command buffers beside the
  # baseline at the paper's batch, parity at full float32, the GPU's kernel count, the MJX tune
  # (30 iterations) with command buffers, then the solver setting the model had before (4
  # iterations, 8 line search), default precision.
  section highest 45 $bench --out /tmp/c0 $at31
  cp /tmp/c0/results.json "$out/p_highest.json"
  section cmdbuf 45 env XLA_FLAGS=$cmdbuf $bench --out /tmp/c1 $at31
  cp /tmp/c1/results.json "$out/p_cmdbuf.json"
  section parity 45 $py -m exojax.experiments.parity --steps 1000 --particles 8 \
    --out "$out/parity_highest.json"
  section step_cost 40 $py -m exojax.experiments.step_cost --out "$out/step_cost.json"
  section tune_mjx_cmdbuf 170 env XLA_FLAGS=$cmdbuf $bench --out /tmp/c2 --batches \
    --cpu-batches --tune-backends mjx --tune-iterations 30
  cp /tmp/c2/results.json "$out/v_tune_mjx_cmdbuf.json"
  former_caps_and_default
  ;;
alongside)
  # What the warp stage is compared with, short enough for the call that carries warp's first
  # part: the JAX implementation at the paper's batch and at 16 384, and the solver setting the
  # model had before (4 iterations, 8 line search) and XLA's default precision at 31.
  section jax 90 $bench --out /tmp/a0 --batches 31 16384 --cpu-batches 31 --repeats 1 --no-tune
  cp /tmp/a0/results.json "$out/a_jax.json"
  former_caps_and_default
  ;;
warp)
  # MuJoCo Warp's kernels through MJX: throughput from the paper's batch up past JAX's largest,
  # most telling first, then the C engine on all cores in the same process; parity with the C
  # engine over a gait cycle; the step's XLA operations and unroll 4; the paper-sized MJX tune
  # (logged an iteration at a time, so a cut one still tells). Warp compiles its kernels in the
  # first section and caches them on the machine for the rest.
  section warp_throughput 330 $bench --out /tmp/w0 --batches 31 16384 65536 4096 1024 256 \
    --cpu-batches 31 4096 --repeats 1 --no-tune --impl warp
  cp /tmp/w0/results.json "$out/w_throughput.json"
  section warp_parity 60 $py -m exojax.experiments.parity --steps 1000 --particles 8 \
    --impl warp --out "$out/parity_warp.json"
  # What sets the step's floor at 31: XLA's operations around Warp's call, and the scan's trips.
  section warp_step_cost 60 $py -m exojax.experiments.step_cost --impl warp \
    --out "$out/step_cost_warp.json"
  section warp_unroll4 60 $bench --out /tmp/w2 --batches 31 --cpu-batches --repeats 1 --no-tune \
    --impl warp --unroll 4
  cp /tmp/w2/results.json "$out/w_unroll4.json"
  section warp_tune 150 $bench --out /tmp/w1 --batches --cpu-batches --tune-backends mjx \
    --impl warp
  cp /tmp/w1/results.json "$out/w_tune.json"
  ;;
*)
  echo "unknown stage: $stage" >&2
  exit 2
  ;;
esac
echo "== done ($(date -u +%T))" | tee -a "$log"
