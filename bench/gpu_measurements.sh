#!/usr/bin/env bash
# The GPU measurements of BENCHMARKS.md still to be made, in one go; logs under ${OUT:-bench_out}/.
#   bash bench/gpu_measurements.sh [env|train|push|eval|all]
# env:   MJX env throughput of wall at 4096 / 8192 / 16384 envs and the scene variants;
# train: bench/train_throughput.py with the mjx training defaults;
# push:  a Push learning run with the mjx defaults, cut at PUSH_SECONDS (default 300);
# eval:  500,000 eval episodes of that Push run (the sweep timing).
set -uo pipefail
out="${OUT:-bench_out}"
mkdir -p "$out"
what="${1:-all}"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$out/gpu.txt"

if [[ $what == env || $what == all ]]; then
  B="python3 bench/env_throughput.py --env wall --backend mjx --seconds 6 --json"
  {
    $B --batch 4096 8192 16384
    $B --batch 16384 --set max_contact_points=12
    $B --batch 16384 --set solver_iterations=3 ls_iterations=4
    $B --batch 16384 --set n_substeps=6 physics_timestep=0.0076666667
  } 2>&1 | grep -v -i warp | tee "$out/env_variants.json"
fi
if [[ $what == train || $what == all ]]; then
  python3 bench/train_throughput.py --env wall --backend mjx --num-envs 1024 \
    --batch-size 8192 --n-batches 200 --buffer-size 10000000 --json 2>&1 | grep -v -i warp \
    | tee "$out/train_throughput.json"
fi
if [[ $what == push || $what == all ]]; then
  timeout "${PUSH_SECONDS:-300}" python3 train.py --env push --total-steps 20000000 \
    --out "$out/push" --checkpoint-every 2 2>&1 | grep -v -i warp | tee "$out/push.log"
fi
if [[ $what == eval || $what == all ]]; then
  python3 eval.py "$out/push" --episodes 500000 --record-steps 2000 --chunk 16384 \
    --out "$out/push_eval" 2>&1 | grep -v -i warp | tr '\r' '\n' | tail -12 \
    | tee "$out/eval.log"
fi
