#!/usr/bin/env bash
# A learning study on one GPU: train.py settings trained side by side (sharing the GPU), then
# each final policy evaluated; logs, metrics and eval tables in one archive, $OUT/study.tgz.
#   bash bench/learning_study.sh SETTINGS_FILE
# SETTINGS_FILE: one run per line, "NAME train.py-arguments..." ('#' starts a comment).
# Env: RUNS (run directories, default /tmp/runs), EVAL_EPISODES (sweep on EVAL_BACKEND, default
# warp; 0: none), NATIVE_EPISODES (a second sweep on native MuJoCo; 0: none) with NATIVE_SET
# (KEY=VALUE scene settings over the run's, e.g. finer physics; default none), SERIAL=1 trains
# the settings one after the other (for wall-clock figures) instead of side by side.
# TRAIN_TIMEOUT=S interrupts (Ctrl-C: it checkpoints) a training still running after S seconds
# (default 0: none). STUDY_DIR: the working folder (default $OUT/study; put it outside $OUT
# where only a few files may come back). EXPORT=1 adds each final policy (eval.py export, < 1 MB) to the archive,
# for sweeps elsewhere.
set -uo pipefail
out="${OUT:-bench_out}"
runs="${RUNS:-/tmp/runs}"
study="${STUDY_DIR:-$out/study}"  # the working folder; $out gets only study.tgz if it lies elsewhere
mkdir -p "$out" "$study" "$runs"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$study/gpu.txt"
train() {  # NAME ARGS...: one run, its log ending with the whole command's seconds
  local name=$1; shift
  local t0; t0=$(date +%s)
  timeout -s INT -k 60 "${TRAIN_TIMEOUT:-0}" python3 train.py --out "$runs/$name" "$@" \
    > "$study/$name.log" 2>&1
  echo "whole command $(( $(date +%s) - t0 )) s" >> "$study/$name.log"
}
names=()
while read -r name args; do
  [[ -z "$name" || "$name" == \#* ]] && continue
  names+=("$name")
  echo "$name $args" >> "$study/settings.txt"
  if [[ "${SERIAL:-0}" == 1 ]]; then train "$name" $args; else train "$name" $args & fi
done < "$1"
wait
archive() { tar czf "$out/study.tgz" -C "$(dirname "$study")" "$(basename "$study")"; }  # after each stage: a cut call keeps it
for name in "${names[@]}"; do
  cp "$runs/$name/metrics.csv" "$study/${name}_metrics.csv" 2>/dev/null
  cp "$runs/$name/config.json" "$study/${name}_config.json" 2>/dev/null
  if [[ "${EXPORT:-0}" == 1 ]]; then
    python3 eval.py export "$runs/$name" --out "$study/${name}_policy" > /dev/null 2>&1
  fi
  archive
  for sweep in "${EVAL_BACKEND:-warp}:${EVAL_EPISODES:-0}" "native:${NATIVE_EPISODES:-0}"; do
    backend=${sweep%%:*}; episodes=${sweep##*:}
    [[ "$episodes" == 0 ]] && continue
    set_args=()
    [[ "$backend" == native && -n "${NATIVE_SET:-}" ]] && set_args=(--env-set ${NATIVE_SET})
    python3 eval.py "$runs/$name" --episodes "$episodes" --record-steps 0 --backend "$backend" \
      --out "$runs/$name/eval_$backend" "${set_args[@]}" > "$study/${name}_eval_$backend.log" 2>&1
    cp "$runs/$name/eval_$backend/summary.csv" "$study/${name}_summary_$backend.csv" 2>/dev/null
    python3 bench/episode_digest.py "$runs/$name/eval_$backend/episodes.parquet" \
      "$study/${name}_$backend" >> "$study/${name}_eval_$backend.log" 2>&1
    archive
  done
done
for name in "${names[@]}"; do  # the last epochs of each run, for a first look
  echo "== $name: $(grep -h 'whole command' "$study/$name.log")"
  python3 - "$study/${name}_metrics.csv" <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
for r in rows[-3:]:
  print(" ".join(f"{k} {float(r[k]):.3g}" for k in
                 ("env_steps", "wall_time", "test_success", "share_punch", "share_grab", "physics_faults")
                 if k in r))
PY
done
archive
