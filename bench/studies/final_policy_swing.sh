#!/usr/bin/env bash
# How much the final policy of a GPU Wall run depends on where training stops: train at the GPU
# default, then resume one epoch at a time and sweep each epoch's final policy, so that the
# successive final policies (one epoch, 5 cycles apart) are set side by side with the training
# curve's test success of the same epochs. Two commands on one warm machine, each < 10 minutes:
#   STAGE=train bash bench/studies/final_policy_swing.sh   # 420 s of training, then a sweep
#   STAGE=swing bash bench/studies/final_policy_swing.sh   # + one epoch and a sweep, until DEADLINE_S
# or one command, since STAGE=train keeps every epoch's policy (train.py --policy-every 1):
#   TRAIN_S=300 STAGE=train bash ... && DEADLINE_S=150 STAGE=kept bash ...
# STAGE=kept sweeps the run's kept policies (RUN/policies/EPOCH), newest first, until DEADLINE_S,
# in one process (bench/kept_policy_sweep.py: kept.csv, kept.log), then the best of them and
# the newest again over TEST_EPISODES (500000) fresh episodes.
# STAGE=swing and STAGE=kept take any run directory (RUN=DIR), e.g. a CPU run with
# EVAL_BACKEND=native.
# Env: SEED (0), TRAIN_S (420), EPISODES (100000 per sweep, warp), DEADLINE_S (510: no new epoch
# starts after it), RUNS (/tmp/runs), RUN (the run directory, default RUNS/wall_swing_sSEED),
# EVAL_BACKEND (warp), TRAIN_ARGS / RESUME_ARGS (more train.py arguments for either stage).
# Everything lands in $OUT/swing (swing.csv: one row a sweep).
set -uo pipefail
out="${OUT:-bench_out}/swing"
run="${RUN:-${RUNS:-/tmp/runs}/wall_swing_s${SEED:-0}}"
mkdir -p "$out"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
t0=$(date +%s)
metric() {  # FIELD ROW: a field of a metrics.csv row: ROW -1 the last, -2 the one before, eN epoch N
  python3 -c "
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
key = sys.argv[3]
row = next(r for r in rows if r['epoch'] == key[1:]) if key[0] == 'e' else rows[int(key)]
print(row[sys.argv[2]])" "$run/metrics.csv" "$1" "$2"
}
last() { python3 -c "print(int(float('$(metric "$1" "${2:--1}")')))"; }  # FIELD [ROW], an integer
need_run() {
  [[ -f "$run/metrics.csv" ]] || { echo "no run at $run (metrics.csv missing): train it first (STAGE=train) or set RUN" >&2; exit 2; }
}
sweep() {  # [POLICY EPOCH]: a policy (default the run's final one) over EPISODES episodes; one row of swing.csv
  local policy="${1:-$run}" epoch="${2:-$(last epoch)}"
  python3 eval.py "$policy" --episodes "${EPISODES:-100000}" --record-steps 0 \
    --backend "${EVAL_BACKEND:-warp}" --out "$run/eval_e$epoch" > "$out/eval_e$epoch.log" 2>&1 \
    || { echo "the sweep of epoch $epoch failed: see $out/eval_e$epoch.log" >&2; return 1; }
  cp "$run/eval_e$epoch/summary.csv" "$out/summary_e$epoch.csv"
  python3 bench/episode_digest.py "$run/eval_e$epoch/episodes.parquet" "$out/e$epoch" \
    >> "$out/eval_e$epoch.log" 2>&1
  rm -f "$run/eval_e$epoch/episodes.parquet" "$out/e${epoch}_episodes.parquet"  # the tables suffice
  python3 - "$out/summary_e$epoch.csv" "$out/swing.csv" "$epoch" "$(metric env_steps "e$epoch")" \
    "$(metric test_success "e$epoch")" <<'PY'
import csv, os, sys
final = {r["strategy"]: r for r in csv.DictReader(open(sys.argv[1]))}["all"]
new = not os.path.exists(sys.argv[2])
with open(sys.argv[2], "a") as f:
  if new:
    f.write("epoch,env_steps,test_success_of_epoch,final_policy_success\n")
  f.write(f"{sys.argv[3]},{sys.argv[4]},{sys.argv[5]},{final['success_rate']}\n")
PY
  tail -1 "$out/swing.csv"
}
case "${STAGE:-train}" in
  train)
    nvidia-smi --query-gpu=name --format=csv,noheader > "$out/gpu.txt" 2>/dev/null
    timeout -s INT -k 60 540 python3 train.py --env wall --seed "${SEED:-0}" \
      --time-limit-s "${TRAIN_S:-420}" --checkpoint-every 1000 --policy-every 1 --out "$run" \
      ${TRAIN_ARGS:-} \
      > "$out/train.log" 2>&1
    need_run
    sweep ;;
  swing)
    need_run
    per_epoch=$(( $(last env_steps) - $(last env_steps -2) ))
    while (( $(date +%s) - t0 < ${DEADLINE_S:-510} )); do
      python3 train.py --resume --out "$run" --total-steps $(( $(last env_steps) + per_epoch )) \
        ${RESUME_ARGS:-} >> "$out/resume.log" 2>&1 \
        || { echo "the resume failed: see $out/resume.log" >&2; break; }
      sweep || break
    done ;;
  kept)  # every kept policy on one compiled program (bench/kept_policy_sweep.py)
    need_run
    python3 bench/kept_policy_sweep.py "$run" --episodes "${EPISODES:-100000}" \
      --backend "${EVAL_BACKEND:-warp}" --deadline-s "${DEADLINE_S:-510}" \
      --test-episodes "${TEST_EPISODES:-500000}" --csv "$out/kept.csv" 2> "$out/kept.log" \
      || { echo "the sweep of the kept policies failed: see $out/kept.log" >&2; exit 1; }
    tail -3 "$out/kept.log" ;;
  *) echo "STAGE must be train, swing or kept" >&2; exit 2 ;;
esac
cp "$run/metrics.csv" "$out/metrics.csv"
