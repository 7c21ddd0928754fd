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
#    Section 3 is bench/gpu_e2e_retime.sh (its own log and summary in $OUT too).
# Logs in $OUT/warp_bench.log; the summary is printed last.
set -uo pipefail
scene=${1:-}
NAME=warp_bench
source bench/gpu_common.sh
step "${T_PIPE:-240}" pipeline python3 -m bench.bench_pipeline --device cuda --amp off,bf16 --train-batch 4 \
  --reps 10 --json "$out/pipeline.json"
step "${T_TNT:-120}" pipeline_tnt python3 -m bench.bench_pipeline --device cuda --amp bf16 --train '' \
  --infer 1920x1024:11 --infer-planes 16,128,32,16 --reps 5 --json "$out/pipeline_tnt.json"
grep -E '^\| (infer|train)' "$log" >> "$sum"
if [ -n "$scene" ]; then  # section 3: the end-to-end script, with the bf16 row at 1280 too
  CFGS="torch off 1280,warp off 1280,warp bf16 1280,torch notf32 1280,warp notf32 1280,warp bf16 1600" \
    bash bench/gpu_e2e_retime.sh "$scene" >> "$log" 2>&1
  echo "e2e_retime: exit $?" | tee -a "$sum"
  cat "$out/e2e_retime_summary.txt" >> "$sum"
fi
cat "$sum"
