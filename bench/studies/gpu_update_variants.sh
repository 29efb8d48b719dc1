#!/usr/bin/env bash
# Gradient-step throughput on one GPU: the update's variants side by side in one command
# (plain, fused passes, an unrolled update loop, bfloat16 products, the whole update loop as
# CUDA graphs), at batch 8192 and 32768 (and 256) on a replay filled to capacity, and the
# older bench's figure on a small corner of the replay.
#   bash bench/studies/gpu_update_variants.sh      (logs and JSON lines under ${OUT:-bench_out};
#   BATCHES="8192 32768" for fewer batch sizes; FUSION_FLAGS=1: XLA's fusion flags instead, plain
#   float32 at the start and the end, batch 8192 unless BATCHES says; BOUNDS=1: what bounds the
#   step, the same float32 step without the critic's layer norm and at hidden widths 128 and 512,
#   batch 8192 unless BATCHES says; KERNEL=1: the hidden layers as Pallas kernels against XLA's
#   form, float32 and bfloat16, batch 8192 and 32768 unless BATCHES says, after
#   bench/fused_layer.py's one-layer check of the kernels' values, gradients and time)
set -uo pipefail
out="${OUT:-bench_out}"; mkdir -p "$out"
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > "$out/gpu.txt" 2>/dev/null
base="--env wall --backend mjx --num-envs 2048 --buffer-size 10000000 --critic-layer-norm --stages adam --seconds 1.5 --json"
graphs="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL --xla_gpu_graph_min_graph_size=1"
profile() {  # XLA_FLAGS, then update_profile.py flags: one JSON line tagged with the XLA flags
  local flags=$1; shift
  XLA_FLAGS="$flags" timeout 120 python3 bench/update_profile.py $base "$@" 2>>"$out/variants.err" |
    python3 -c "import json,sys; [print(json.dumps({**json.loads(l), 'xla_flags': sys.argv[1]})) for l in sys.stdin if l.startswith('{')]" "$flags" |
    tee -a "$out/variants.jsonl"
}
if [[ "${FUSION_FLAGS:-0}" == 1 ]]; then  # XLA's fusion flags alone, float32, plain first
  for b in ${BATCHES:-8192}; do
    # (the device's jaxlib knows no --xla_gpu_experimental_enable_triton_softmax_priority_fusion)
    for f in "" "--xla_gpu_triton_gemm_any=true" "--xla_gpu_enable_cublaslt=true" \
             "--xla_gpu_unsupported_enable_triton_multi_output_fusion=true" ""; do
      profile "$f" --batch-size $b --n-batches 200
    done
  done
  exit 0
fi
if [[ "${KERNEL:-0}" == 1 ]]; then  # the Pallas hidden layers: do they lower, agree, and pay?
  timeout 240 python3 bench/fused_layer.py --widths 256 512 --json 2>>"$out/variants.err" |
    tee -a "$out/fused_layer.jsonl"
  for b in ${BATCHES:-8192 32768}; do
    n=$(( b == 256 ? 1000 : 200 ))
    for v in "" "--hidden-kernel pallas" "--matmul-dtype bfloat16" \
             "--hidden-kernel pallas --matmul-dtype bfloat16" "--hidden-kernel pallas --fused-update"; do
      profile "" --batch-size $b --n-batches $n $v
    done
  done
  exit 0
fi
if [[ "${BOUNDS:-0}" == 1 ]]; then  # a step bound by its products scales as width^2, by
  # its elementwise passes over the activations as width; the layer norm's share of the step
  for b in ${BATCHES:-8192}; do
    for v in "" "--no-critic-layer-norm" "--hidden 128 128 128" "--hidden 512 512 512" \
             "--hidden 128 128 128 --no-critic-layer-norm"; do
      profile "" --batch-size $b --n-batches 200 $v
    done
  done
  exit 0
fi
for b in ${BATCHES:-8192 32768 256}; do
  n=$(( b == 256 ? 1000 : 200 ))
  for v in "" "--matmul-dtype bfloat16" "--fused-update" "--update-unroll 4" \
           "--fused-update --matmul-dtype bfloat16"; do
    profile "" --batch-size $b --n-batches $n $v
  done
  profile "$graphs" --batch-size $b --n-batches $n
  profile "$graphs" --batch-size $b --n-batches $n --matmul-dtype bfloat16
done
XLA_FLAGS= timeout 120 python3 bench/train_throughput.py --env wall --backend mjx --update-only --num-envs 2048 \
  --batch-size 8192 --n-batches 200 --buffer-size 10000000 --critic-layer-norm --seconds 3 --json \
  2>>"$out/variants.err" | tee -a "$out/update_only_corner.jsonl"
