#!/usr/bin/env bash
# The methods study (python -m exojax.experiments.methods) on MJX over the full 8 s horizon, 10
# paired seeds, 30 particles, ITERATIONS of the paper's 150 (default 20), in as many device calls
# as it takes:
#
#   bash benchmarks/gpu_methods.sh
#
# The study's folder lives in $OUT/methods-study, so what a call cut off by its limit leaves
# (Z-N results, every iteration's checkpoint) comes back with it; copy that folder to
# runs/methods-gpu here, carry runs/methods-gpu in the next call, and the study resumes from its
# last checkpoint and ends where one uninterrupted call would have.
# Wheels as benchmarks/gpu_setup.sh describes (evosax and dotmap among them, for CMA-ES).
set -u
. benchmarks/gpu_setup.sh
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee -a "$log"
study="$out/methods-study"
if [ -d runs/methods-gpu ]; then
  cp -r runs/methods-gpu "$study" && chmod -R u+w "$study"
fi
section methods "${LIMIT:-570}" python3 -m exojax.experiments.methods --out "$study" --resume \
  --seeds 10 --particles 30 --iterations "${ITERATIONS:-20}" --backend mjx
