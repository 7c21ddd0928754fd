#!/usr/bin/env bash
# Issue 12 on the GPU machine once Warp is installed there (../shared/gpu): every ratio in
# one call, on one card.
#
#   bash bench/gpu_warp_bench.sh [SCENE]
#
# 1. bench_pipeline: inference at the DTU test setting (1280x960, 1 + 6, planes 16,64,16,8)
#    and the training step (640x512, 1 + 2, B = 4), torch and Warp kernels, float32 and bf16
#    autocast -> $OUT/pipeline.json.
# 2. The Tanks-and-Temples setting (1920x1024, 1 + 10, planes 16,128,32,16), bf16, both
#    backends -> $OUT/pipeline_tnt.json.
# 3. With SCENE (a copy of ../shared/data/dtu_scan24, carried): `aramvs infer` end to end on
#    all 49 views at 1280x960 (--max-size 1280), float32 torch (the reference), Warp float32
#    and Warp bf16; the share of pixels within one interval of the reference
#    (bench/compare_depths.py); the same two float32 paths with TF32 off in cuDNN and
#    cuBLAS (torch's default lets float32 convolutions run in TF32 on Hopper), to see
#    whether TF32 is what separates them; then Warp bf16 at the full 1600x1200 and
#    `aramvs fuse` of those 49 depth maps on the GPU.
# Logs in $OUT/warp_bench.log; the summary is printed last.
set -uo pipefail
scene=${1:-}
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
log=$out/warp_bench.log
sum=$out/warp_bench_summary.txt
: > "$sum"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$sum"
python3 -c "import torch, warp; print('torch', torch.__version__, 'warp', warp.__version__)" 2>&1 | tail -1 | tee -a "$sum"
notf32() {  # notf32 MODULE ARGS...: python3 -m MODULE ARGS with TF32 off
  python3 -c "import runpy, sys, torch
torch.backends.cudnn.allow_tf32 = False
torch.backends.cuda.matmul.allow_tf32 = False
mod = sys.argv[1]; sys.argv = sys.argv[1:]
runpy.run_module(mod, run_name='__main__', alter_sys=True)" "$@"
}
step() {  # step LIMIT NAME CMD...
  local limit=$1 name=$2; shift 2
  echo "=== $name: $*" >> "$log"
  local t0; t0=$(date +%s%N)
  timeout "$limit" "$@" >> "$log" 2>&1
  local rc=$?
  echo "$name: exit $rc, $(( ($(date +%s%N) - t0) / 1000000 )) ms" | tee -a "$sum"
  return $rc
}
step "${T_PIPE:-240}" pipeline python3 -m bench.bench_pipeline --device cuda --amp off,bf16 --train-batch 4 \
  --reps 10 --json "$out/pipeline.json"
step "${T_TNT:-120}" pipeline_tnt python3 -m bench.bench_pipeline --device cuda --amp bf16 --train '' \
  --infer 1920x1024:11 --infer-planes 16,128,32,16 --reps 5 --json "$out/pipeline_tnt.json"
grep -E '^\| (infer|train)' "$log" >> "$sum"
if [ -n "$scene" ]; then
  for cfg in "torch off 1280" "warp off 1280" "warp bf16 1280" "torch notf32 1280" "warp notf32 1280" \
             "warp bf16 1600"; do
    set -- $cfg
    d=/tmp/e2e_$1_$2; [ "$3" = 1280 ] || d=${d}_$3
    rm -rf "$d"
    py=(python3 -m); amp=$2
    [ "$2" = notf32 ] && py=(notf32) && amp=off
    step "${T_E2E:-120}" "infer_$1_$2_$3" "${py[@]}" aramvs.cli.main infer "$scene" --out "$d" --backend "$1" \
      --amp "$amp" --num-src 6 --planes dtu_test --max-size "$3" --no-progress
    grep -E 'end to end' "$log" | tail -1 >> "$sum"
    python3 -m bench.infer_log_summary "$d/infer_log.jsonl" "$1 $2 $3" >> "$sum"
  done
  for pair in "torch_off warp_off" "torch_off warp_bf16" "torch_notf32 warp_notf32" "torch_off torch_notf32"; do
    set -- $pair
    step 120 "compare_$2_vs_$1" python3 -m bench.compare_depths /tmp/e2e_$1 /tmp/e2e_$2
    grep -E "within 1 interval" "$log" | tail -1 >> "$sum"
  done
  step 120 fuse_gpu python3 -m aramvs.cli.main fuse --depth /tmp/e2e_warp_bf16_1600 --out /tmp/e2e_fused.ply \
    --backend warp --device cuda --no-progress --overwrite
  tail -3 "$log" >> "$sum"
fi
cat "$sum"
