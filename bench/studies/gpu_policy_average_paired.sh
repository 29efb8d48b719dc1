#!/usr/bin/env bash
# Wall (or ENV) at the GPU default with --policy-average 0.9, alone on one GPU, then its final
# checkpoint swept twice on the same warp episodes: the average (what its test episodes ran)
# and the actor as learned (--raw-actor), a paired comparison of one learning run. Both are
# exported for native sweeps elsewhere; bench/paired_success.py gives the paired difference
# (A the actor, B the average). Everything lands in $OUT/avg_paired_${ENV}_s$SEED.tgz.
#   SEED=1 TRAIN_S=360 EPISODES=500000 bash bench/studies/gpu_policy_average_paired.sh
#   ENV=ditch SEED=0 ... (any env of the registry)
# EVAL_BACKEND (default warp) and TRAIN_ARGS (more train.py flags) make a small trial elsewhere.
set -uo pipefail
out="${OUT:-bench_out}"; env="${ENV:-wall}"; seed="${SEED:-1}"; train_s="${TRAIN_S:-360}"
episodes="${EPISODES:-500000}"
name="${env}_s${seed}_avg09"; run="${RUNS:-/tmp/runs}/$name"; study="/tmp/study_$name"
mkdir -p "$out" "$study"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$study/gpu.txt"
pack() { tar czf "$out/avg_paired_${env}_s$seed.tgz" -C /tmp "$(basename "$study")"; }
t0=$(date +%s)
# Ctrl-C after the limit plus compile time at most: train.py checkpoints on it
timeout -s INT -k 60 $(( train_s + 150 )) python3 train.py --env "$env" --seed "$seed" \
  --time-limit-s "$train_s" --checkpoint-every 1000 --policy-average 0.9 --out "$run" ${TRAIN_ARGS:-} \
  > "$study/train.log" 2>&1
echo "whole command $(( $(date +%s) - t0 )) s" >> "$study/train.log"
cp "$run/metrics.csv" "$run/config.json" "$study/" 2>/dev/null
pack
for policy in average actor; do
  flag=(); [[ $policy == actor ]] && flag=(--raw-actor)
  python3 eval.py export "$run" --out "$study/policy_$policy" "${flag[@]}" > /dev/null 2>&1
  python3 eval.py "$run" --episodes "$episodes" --record-steps 0 --backend "${EVAL_BACKEND:-warp}" \
    --out "$run/eval_$policy" "${flag[@]}" > "$study/eval_$policy.log" 2>&1
  cp "$run/eval_$policy/summary.csv" "$study/summary_$policy.csv" 2>/dev/null
  python3 bench/episode_digest.py "$run/eval_$policy/episodes.parquet" "$study/$policy" \
    >> "$study/eval_$policy.log" 2>&1
  pack
done
python3 bench/paired_success.py "$run/eval_actor/episodes.parquet" \
  "$run/eval_average/episodes.parquet" --csv "$study/paired_actor_average.csv" \
  > "$study/paired.txt" 2>&1
pack
cat "$study/paired.txt"
tail -n 3 "$study/metrics.csv" | cut -c1-300
grep -h "success" "$study"/eval_*.log | head -12
