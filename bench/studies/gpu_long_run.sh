#!/usr/bin/env bash
# One run at the GPU default to the paper's 100M env steps on one GPU, over several commands of
# at most 10 minutes on one warm machine (its /tmp, where the run lives, is kept while it is
# held): the first trains from scratch for TRAIN_S seconds, each later one resumes for TRAIN_S
# more, the last then sweeps the final policy and the kept ones (every POLICY_EVERY epochs).
#   STAGE=train TRAIN_S=450 bash bench/studies/gpu_long_run.sh   # a fresh machine: compile + 450 s
#   STAGE=more TRAIN_S=530 bash bench/studies/gpu_long_run.sh    # resume for 530 s more
#   STAGE=final TRAIN_S=300 KEPT_S=120 bash bench/studies/gpu_long_run.sh   # resume, then sweeps
#   STAGE=once TRAIN_S=390 bash bench/studies/gpu_long_run.sh   # one command: train, then sweeps
# Env: ENV (wall), SEED (0), TOTAL (100000000 env steps), TRAIN_S (seconds of training in this
# command), POLICY_EVERY (5), RUN (default /tmp/runs/ENV_long_sSEED), EPISODES (500000, the final
# policy's sweep), KEPT_EPISODES (100000 each kept policy), KEPT_S (seconds for the kept sweep,
# 0: none), EVAL_BACKEND (warp), WORK (the working folder, /tmp/long_out), TRAIN_ARGS (more
# train.py arguments for the first stage).
# Each stage leaves $OUT/long.tgz: metrics.csv, the logs, the exported final policy; the final
# stage adds the sweep's summary and by-x tables and kept.csv.
set -uo pipefail
env_name="${ENV:-wall}"; seed="${SEED:-0}"
run="${RUN:-/tmp/runs/${env_name}_long_s${seed}}"
work="${WORK:-/tmp/long_out}"; out="${OUT:-bench_out}"
mkdir -p "$work" "$out"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
stage="${STAGE:-train}"
train_s="${TRAIN_S:?set TRAIN_S, the seconds of training in this command}"
archive() { tar czf "$out/long.tgz" -C "$(dirname "$work")" "$(basename "$work")"; }
# Ctrl-C 90 s after the limit at the latest: the epoch in flight ends and checkpoints
limit=$(( train_s + 90 ))
case "$stage" in
  train|once)
    nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$work/gpu.txt" 2>/dev/null
    timeout -s INT -k 60 "$limit" python3 train.py --env "$env_name" --seed "$seed" \
      --total-steps "${TOTAL:-100000000}" --time-limit-s "$train_s" --checkpoint-every 1000 \
      --policy-every "${POLICY_EVERY:-5}" --out "$run" ${TRAIN_ARGS:-} > "$work/train_1.log" 2>&1 ;;
  more|final)
    [[ -f "$run/config.json" ]] ||
      { echo "no run at $run: was the machine given back?" >&2; exit 2; }
    n=$(( $(ls "$work"/train_*.log 2>/dev/null | wc -l) + 1 ))
    timeout -s INT -k 60 "$limit" python3 train.py --resume --out "$run" \
      --time-limit-s "$train_s" > "$work/train_$n.log" 2>&1 ;;
  *) echo "STAGE must be train, more, final or once" >&2; exit 2 ;;
esac
echo "stage $stage: train.py exited $?" >> "$work/stages.log"
cp "$run/metrics.csv" "$work/metrics.csv"
rm -rf "$work/policy" && python3 eval.py export "$run" --out "$work/policy" > /dev/null 2>&1
archive
tail -n 3 "$(ls -t "$work"/train_*.log | head -1)"
if [[ "$stage" == final || "$stage" == once ]]; then
  python3 eval.py "$run" --episodes "${EPISODES:-500000}" --record-steps 0 \
    --backend "${EVAL_BACKEND:-warp}" --out "$run/eval_final" > "$work/eval_final.log" 2>&1
  cp "$run/eval_final/summary.csv" "$work/summary_final.csv"
  python3 bench/episode_digest.py "$run/eval_final/episodes.parquet" "$work/final" \
    >> "$work/eval_final.log" 2>&1
  rm -f "$work"/final*episodes.parquet
  archive
  tail -3 "$work/eval_final.log"
  if (( ${KEPT_S:-0} > 0 )); then
    python3 bench/kept_policy_sweep.py "$run" --episodes "${KEPT_EPISODES:-100000}" \
      --backend "${EVAL_BACKEND:-warp}" --deadline-s "$KEPT_S" --csv "$work/kept.csv" \
      2> "$work/kept.log"
    tail -2 "$work/kept.log"
    archive
  fi
fi
