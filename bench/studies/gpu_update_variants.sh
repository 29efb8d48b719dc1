#!/usr/bin/env bash
# Gradient-step throughput on one GPU: the update's variants side by side in one command
# (plain, fused passes, an unrolled update loop, both), at batch 256 / 8192 / 32768 on a
# replay filled to capacity, and the older bench's figure on a small corner of the replay.
#   bash bench/studies/gpu_update_variants.sh      (logs and JSON lines under ${OUT:-bench_out};
#   BATCHES="8192 32768" for fewer batch sizes)
set -uo pipefail
out="${OUT:-bench_out}"; mkdir -p "$out"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$out/gpu.txt" 2>/dev/null
base="--env wall --backend mjx --num-envs 2048 --buffer-size 10000000 --critic-layer-norm --stages adam --seconds 1.5 --json"
for b in ${BATCHES:-8192 32768 256}; do
  n=$(( b == 256 ? 1000 : 200 ))
  for v in "" "--fused-update" "--update-unroll 4" "--fused-update --update-unroll 4"; do
    timeout 120 python3 bench/update_profile.py $base --batch-size $b --n-batches $n $v \
      2>>"$out/variants.err" | tee -a "$out/variants.jsonl"
  done
done
timeout 120 python3 bench/update_profile.py --env wall --backend mjx --num-envs 2048 --buffer-size 10000000 \
  --batch-size 8192 --n-batches 200 --seconds 1.5 --json 2>>"$out/variants.err" | tee -a "$out/profile_8192_noln.jsonl"
timeout 120 python3 bench/train_throughput.py --env wall --backend mjx --update-only --num-envs 2048 \
  --batch-size 8192 --n-batches 200 --buffer-size 10000000 --critic-layer-norm --seconds 3 --json \
  2>>"$out/variants.err" | tee -a "$out/update_only_corner.jsonl"
