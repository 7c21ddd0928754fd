#!/usr/bin/env bash
# Issue 12's GPU measurements of the twenty-seventh session in two calls on one warm machine
# (Warp installed there, ../shared/gpu), the most wanted first so that a call cut short
# still brings back the rest of its summary:
#
#   PART=1 bash bench/gpu_round.sh          # kernels and the whole model
#   PART=2 bash bench/gpu_round.sh SCENE    # `aramvs infer` end to end (SCENE: a carried copy of dtu_scan24)
#
# PART=1: CUDA parity of every op against its twin (bench/check_cuda.py; the regression's
# per-plane backward is new); ADIA and depth regression, both backends, forward and backward;
# the planar cost volume's exact and texture samplers (bench/cv_sampler.py, forward times and
# the texture's error); the cost volume's backward at the DTU and training cases (bf16,
# channels-last, as in the model); bench_pipeline bf16 (DTU inference, training step B = 4,
# both backends); the Tanks-and-Temples setting with Warp bf16 (peak, textures included).
# PART=2: Warp bf16 at 1280 end to end, alternately with the warm-up on (the default) and
# off, twice; torch bf16 beside it; then both float32 paths with TF32 off and their agreement
# (bench/gpu_e2e_retime.sh's pairs).
# Outputs in $OUT (JSON per step, logs); the summary ($OUT/round<PART>_summary.txt) is printed last.
set -uo pipefail
NAME=round${PART:?PART=1 or PART=2}
source bench/gpu_common.sh
if [ "$PART" = 1 ]; then
  step 120 "cuda parity" python3 bench/check_cuda.py --cases 2
  grep -E 'MISMATCH|cuda parity' "$log" >> "$sum"
  step 120 "small ops" python3 -m aramvs.bench.ops --device cuda --ops adia_hypotheses,depth_regression \
    --cases dtu,train --reps 50 --json "$out/small_ops.json"
  sed -n '/^=== small ops/,$p' "$log" | grep -E '^\| (adia|depth)' >> "$sum"
  step 240 "cv sampler A/B" python3 -m bench.cv_sampler --device cuda --cases dtu,train \
    --dtypes bfloat16,float32 --reps 30 --json "$out/cv_sampler.json"
  sed -n '/volume channels-last$/,$p' "$log" | grep -E '^(device|\|)' >> "$sum"
  step 150 "cv backward bf16-cl" python3 -m aramvs.bench.ops --device cuda --ops cost_volume --cases dtu,train \
    --dtype bfloat16 --channels-last --reps 20 --json "$out/cv_bf16_cl.json"
  sed -n '/^=== cv backward/,$p' "$log" | grep -E '^\| cost_volume' >> "$sum"
  step 200 "pipeline bf16" python3 -m bench.bench_pipeline --device cuda --amp bf16 --train-batch 4 --reps 10 \
    --json "$out/pipeline.json"
  sed -n '/^=== pipeline bf16/,$p' "$log" | grep -E '^\| (infer|train)' >> "$sum"
  step 120 "tanks setting" python3 -m bench.bench_pipeline --device cuda --amp bf16 --train '' --backends warp \
    --infer 1920x1024:11 --infer-planes 16,128,32,16 --reps 5 --json "$out/pipeline_tnt.json"
  sed -n '/^=== tanks setting/,$p' "$log" | grep -E '^\| infer' >> "$sum"
else
  scene=${1:?PART=2 needs the scene}
  for k in 1 2; do
    for w in auto off; do
      OUT=$out/e2e_${w}_$k CFGS="warp bf16 1280" E2E_ARGS="--io-threads 8 --warmup $w" \
        step 60 "e2e warp bf16 warmup $w ($k)" bash bench/gpu_e2e_retime.sh "$scene"
      grep -E '^(end to end|  of which|  warp)' "$out/e2e_${w}_$k/e2e_retime_summary.txt" >> "$sum"
    done
  done
  OUT=$out/e2e_ref CFGS="torch bf16 1280,torch notf32 1280,warp notf32 1280" E2E_ARGS="--io-threads 8" \
    step 150 "e2e torch bf16, float32 pair" bash bench/gpu_e2e_retime.sh "$scene"
  grep -vE '^NVIDIA' "$out/e2e_ref/e2e_retime_summary.txt" >> "$sum"
fi
cat "$sum"
