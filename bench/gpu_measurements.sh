#!/usr/bin/env bash
# The GPU measurements of BENCHMARKS.md and RESULTS.md; logs flat under ${OUT:-bench_out}/.
#   bash bench/gpu_measurements.sh PART...  (PART: variants flags warp train train_full compile
#                                           push wall eval)
# variants: MJX physics of wall for several scene/solver settings and a phase profile, all
#           compiled in parallel processes and timed one at a time (bench --measure-lock);
# flags:    the same for XLA flag candidates (FLAG_VARIANTS), at the training and eval batches;
# warp:     wall physics on MuJoCo Warp (through MJX) and on MJX's JAX pipeline, at the
#           training and eval batches, compiled in parallel and timed one at a time;
# train:    bench/train_throughput.py --update-only at batch 8192 and 32768 (train_full: every
#           phase of a cycle with the mjx training defaults);
# compile:  bench/compile_epoch.py (test in or after the cycles) at the sizes of an 8192-env
#           wall run;
# push:     a Push run with the mjx defaults for PUSH_SECONDS of training (default 330);
# wall:     a Wall run with the mjx defaults for WALL_SECONDS of training (default 400);
# eval:     500,000 eval episodes of the Wall run, or of EVAL_RUN (the sweep timing).
# A training part written bg:push (or bg:wall) compiles (on the CPU) while the following parts
# run, is paused (SIGSTOP) from the end of its compile until they finish, then trains for its
# SECONDS and is interrupted (SIGINT: it checkpoints); the parts timed meanwhile have the GPU
# alone. The part `resume` does that at its place in the list (e.g. bg:wall train resume eval);
# otherwise it happens after the last part.
# eval runs EVAL_EPISODES (default 500000), EVAL_CHUNK (default 25000) episodes per program,
# with EVAL_SET (KEY=VALUE env overrides added to the run's) for a timing with other physics,
# on EVAL_BACKEND (default auto).
# Run directories live under RUNS (default /tmp/runs): checkpoints hold the replay and are big.
set -uo pipefail
out="${OUT:-bench_out}"
runs="${RUNS:-/tmp/runs}"
mkdir -p "$out" "$runs"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee -a "$out/gpu.txt"
quiet() { grep -v -i "import warp\|mujoco_warp"; }
finish_training() {
  tr '\r' '\n' < "$out/$1.log" | tail -3
  cp "$runs/$1/metrics.csv" "$out/${1}_metrics.csv"
  cp "$runs/$1/config.json" "$out/${1}_config.json"
}
bg_tasks=()
bg_secs=()
bg_watchers=()
resume_bg() {  # resume the paused trainings, let each train its seconds, wait for them
  for i in "${!bg_tasks[@]}"; do
    task=${bg_tasks[$i]}
    wait "${bg_watchers[$i]}"  # until its compile has ended and it is paused
    echo "== resume $task $(date -u +%FT%TZ)" | tee -a "$out/gpu.txt"
    pkill -CONT -f "train.py --env $task"
    ( sleep "${bg_secs[$i]}"; pkill -INT -f "train.py --env $task" ) &
  done
  wait
  for task in "${bg_tasks[@]}"; do finish_training "$task"; done
  bg_tasks=(); bg_secs=()
}

for part in "$@"; do
  echo "== $part $(date -u +%FT%TZ)" | tee -a "$out/gpu.txt"
  case $part in
  variants)
    lock="$out/.lock"; : > "$lock"
    E="python3 bench/env_throughput.py --env wall --backend mjx --seconds 6 --json --measure-lock $lock"
    P="python3 bench/physics_phases.py --env wall --batch 8192 --json --measure-lock $lock"
    old="n_substeps=10 physics_timestep=0.0046 solver_iterations=6 ls_iterations=8 integrator=implicitfast"
    pids=()
    i=0
    for cmd in \
        "$E --batch 8192 16384 --env-set $old" \
        "$E --batch 8192 16384 32768" \
        "$E --batch 16384 --env-set max_contact_points=12" \
        "$E --batch 16384 --env-set n_substeps=10 physics_timestep=0.0046" \
        "$E --batch 16384 --env-set solver_iterations=6 ls_iterations=8" \
        "$P --env-set $old" \
        "$P"; do
      ( $cmd 2>&1 | quiet > "$runs/variant_$i.log" ) &
      pids+=($!); i=$((i + 1))
    done
    wait "${pids[@]}"
    for f in "$runs"/variant_*.log; do echo "### $f"; cat "$f"; done > "$out/variants.log"
    ;;
  flags)  # name=XLA_FLAGS pairs; each compiles in its own process, timed one at a time
    lock="$out/.lock"; : > "$lock"
    E="python3 bench/env_throughput.py --env wall --backend mjx --seconds 6 --json --measure-lock $lock"
    pids=()
    for spec in ${FLAG_VARIANTS:-none= triton_gemm_any=--xla_gpu_triton_gemm_any=True}; do
      name=${spec%%=*}
      ( XLA_FLAGS="${spec#*=}" $E --batch 8192 25000 2>&1 | quiet > "$runs/flags_$name.log" ) &
      pids+=($!)
    done
    ( XLA_FLAGS=--xla_gpu_triton_gemm_any=True $E --batch 25000 --env-set max_contact_points=12 \
      2>&1 | quiet > "$runs/flags_triton_gemm_any_contacts12.log" ) &
    wait "${pids[@]}" $!
    for f in "$runs"/flags_*.log; do echo "### $f"; cat "$f"; done > "$out/flags.log"
    ;;
  warp)
    lock="$out/.lock"; : > "$lock"
    E="python3 bench/env_throughput.py --env wall --seconds 6 --json --measure-lock $lock"
    $E --backend warp --batch 8192 25000 50000 > "$out/warp_throughput.json" 2> "$out/warp_throughput.err" &
    $E --backend mjx --batch 8192 25000 > "$out/warp_mjx_throughput.json" 2> "$out/warp_mjx_throughput.err" &
    wait
    cat "$out/warp_throughput.json" "$out/warp_mjx_throughput.json"
    grep -v "^Module" "$out/warp_throughput.err" | tail -5
    ;;
  train)  # gradient steps alone (no env program to compile), at two batch sizes
    for b in 8192 32768; do
      python3 bench/train_throughput.py --env wall --backend mjx --update-only --num-envs 1024 \
        --batch-size $b --n-batches 200 --buffer-size 10000000 --seconds 3 --json 2>&1 | quiet
    done | tee "$out/train_throughput.json"
    ;;
  compile)  # the epoch with the test in the cycles and after them
    C="python3 bench/compile_epoch.py --env wall --backend mjx --num-envs 8192 --num-test-envs 1000
       --batch-size 8192 --n-batches 200 --n-cycles 10 --buffer-size 10000000 --json"
    $C 2>&1 | quiet | tee "$out/compile_epoch.json"
    ;;
  train_full)  # every phase of a cycle with the mjx training defaults
    python3 bench/train_throughput.py --env wall --backend mjx --num-envs 8192 \
      --batch-size 8192 --n-batches 200 --buffer-size 10000000 --json 2>&1 | quiet \
      | tee "$out/train_throughput_full.json"
    ;;
  push|wall|bg:push|bg:wall)
    task=${part#bg:}
    secs_var="${task^^}_SECONDS"; default_secs=$([[ $task == push ]] && echo 330 || echo 400)
    rm -rf "$runs/$task"
    secs="${!secs_var:-$default_secs}"
    limit=$([[ $part == bg:* ]] && echo 0 || echo "$secs")  # bg: interrupted $secs after resuming
    python3 train.py --env "$task" --total-steps 100000000 --out "$runs/$task" \
      --checkpoint-every 1000 --time-limit-s "$limit" ${TRAIN_ARGS:-} > "$out/$task.log" 2>&1 &
    if [[ $part == bg:* ]]; then
      bg_secs+=("$secs")
      trainer=$!
      (  # pause it as soon as its compile has ended
        until grep -q "compiled the epoch program" "$out/$task.log" 2>/dev/null; do
          sleep 0.1; kill -0 $trainer 2>/dev/null || exit
        done
        kill -STOP $trainer && echo "$task paused after compile $(date -u +%T)" >> "$out/gpu.txt"
      ) &
      bg_watchers+=($!)
      bg_tasks+=("$task")
      continue
    fi
    wait $!
    finish_training "$task"
    ;;
  eval)
    src="${EVAL_RUN:-$runs/wall}"; backend="${EVAL_BACKEND:-auto}"
    tag=eval; [[ $backend != auto ]] && tag="eval_$backend"
    if [[ -n "${EVAL_SET:-}" ]]; then  # the run with a config that adds the overrides
      tag="${tag}_set"; rm -rf "$runs/eval_set_run"; mkdir -p "$runs/eval_set_run"
      cp "$src/config.json" "$runs/eval_set_run/"  # the checkpoints (GBs) are linked
      ln -s "$(realpath "$src/checkpoints")" "$runs/eval_set_run/checkpoints"
      python3 -c "import json,sys; p='$runs/eval_set_run/config.json'; c=json.load(open(p)); \
c['env_set']=list(c.get('env_set',[]))+sys.argv[1:]; json.dump(c,open(p,'w'))" $EVAL_SET
      src="$runs/eval_set_run"
    fi
    python3 eval.py "$src" --backend "$backend" --episodes "${EVAL_EPISODES:-500000}" \
      --record-steps 2000 --chunk "${EVAL_CHUNK:-25000}" --out "$runs/$tag" > "$out/$tag.log" 2>&1
    tr '\r' '\n' < "$out/$tag.log" | grep -v "^Module" | tail -12
    cp "$runs/$tag/summary.csv" "$out/${tag}_summary.csv" 2>/dev/null
    ;;
  resume) resume_bg ;;
  *) echo "unknown part $part" ;;
  esac
done

resume_bg
