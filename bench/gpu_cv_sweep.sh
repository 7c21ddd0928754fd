#!/usr/bin/env bash
# Issue 12 on the GPU machine once Warp is installed there (../shared/gpu): the planar cost
# volume's channels per thread (ARAMVS_CV_CHUNK) and feature type, the small ops' backward
# passes, and the whole model, in one call on one card.
#
#   [CHUNKS="8 16 32 4"] [DTYPES="float32 bfloat16-cl"] [NCU=1] bash bench/gpu_cv_sweep.sh
#
# 1. torch's cost volume once per feature type (`aramvs bench --backends torch`, DTU and
#    training cases; "-cl": the volume and its cotangent channels-last, as in the model on
#    CUDA), then the Warp kernels at each chunk size -> $OUT/cv_<type>_<who>.json;
#    bench/cv_sweep_table.py prints torch/Warp ratios of the same call.
# 2. ADIA and depth regression, both backends, forward and backward -> $OUT/small_ops.json;
#    the host cost of a launch and of the small ops' calls (bench/launch_overhead.py) ->
#    $OUT/launch_overhead.md.
# 3. bench_pipeline: DTU-setting inference and the bf16 training step, both backends, at the
#    chunk size the sweep found fastest at dtu-stage2 (forward + backward) -> $OUT/pipeline.json;
#    that chunk size is left in /tmp/aramvs_best_chunk for a later call on the same machine.
# 4. SAMPLER_AB=1 (default): the planar forward's exact and texture samplers side by side
#    (bench/cv_sampler.py: times and the texture's error, DTU and training cases, bf16 and
#    float32) -> $OUT/cv_sampler.json and cv_sampler.md, and the Warp pipeline again with the
#    exact sampler (step 3 used the default: texture for bf16) -> $OUT/pipeline_exact.json.
# 5. NCU=1: Nsight Compute's summary of one stage-2 forward launch at that chunk size
#    (Firecracker machines only; gVisor has no counters) -> $OUT/ncu_stage2.txt.
# With "bfloat16-cl" the Warp rows of step 1 use the default sampler (texture on CUDA).
# Logs in $OUT/cv_sweep.log; the summary is printed last.
set -uo pipefail
NAME=cv_sweep
source bench/gpu_common.sh
reps=${REPS:-30}
# a feature type, with "-cl" the volume and its cotangent channels-last (as in the model)
for v in ${DTYPES:-float32 bfloat16-cl}; do
  dt=${v%-cl}; cl=(); [ "$dt" != "$v" ] && cl=(--channels-last)
  step 150 "cv torch $v" python3 -m aramvs.bench.ops --device cuda --ops cost_volume --cases dtu,train \
    --backends torch --dtype "$dt" "${cl[@]}" --reps "$reps" --json "$out/cv_${v}_torch.json"
  for c in ${CHUNKS:-8 16 32 4}; do
    ARAMVS_CV_CHUNK=$c step 120 "cv warp $v chunk $c" python3 -m aramvs.bench.ops --device cuda \
      --ops cost_volume --cases dtu,train --backends warp --dtype "$dt" "${cl[@]}" --reps "$reps" \
      --json "$out/cv_${v}_c$c.json"
  done
done
step 120 "small ops" python3 -m aramvs.bench.ops --device cuda --ops adia_hypotheses,depth_regression \
  --cases dtu,train --reps 50 --json "$out/small_ops.json"
step 60 "launch overhead" python3 -m bench.launch_overhead --device cuda
sed -n '/^device:/,/^| regression backward, warp/p' "$log" | tail -14 > "$out/launch_overhead.md"
python3 bench/cv_sweep_table.py "$out" > "$out/cv_sweep_table.md" 2>> "$log"
cat "$out/cv_sweep_table.md" "$out/launch_overhead.md" >> "$sum"
best=$(sed -n 's/^best chunk: \([0-9]*\).*/\1/p' "$out/cv_sweep_table.md" | head -1)
best=${best:-8}
echo "$best" > /tmp/aramvs_best_chunk
ARAMVS_CV_CHUNK=$best step 240 "pipeline (chunk $best)" python3 -m bench.bench_pipeline --device cuda --amp bf16 \
  --train-batch 4 --reps 10 --json "$out/pipeline.json"
sed -n "/^=== pipeline (chunk/,\$p" "$log" | grep -E '^\| (infer|train)' >> "$sum"
if [ "${SAMPLER_AB:-1}" = 1 ]; then
  step 240 "cv sampler A/B" python3 -m bench.cv_sampler --device cuda --cases dtu,train --dtypes bfloat16,float32 \
    --reps 30 --json "$out/cv_sampler.json"
  sed -n '/volume channels-last$/,$p' "$log" | grep -E '^(device|\|)' > "$out/cv_sampler.md"
  cat "$out/cv_sampler.md" >> "$sum"
  ARAMVS_CV_CHUNK=$best ARAMVS_CV_SAMPLER=exact step 200 "pipeline, warp, exact sampler" python3 -m bench.bench_pipeline \
    --device cuda --amp bf16 --backends warp --train-batch 4 --reps 10 --json "$out/pipeline_exact.json"
  echo "pipeline with the exact sampler:" >> "$sum"
  sed -n "/^=== pipeline, warp, exact/,\$p" "$log" | grep -E '^\| (infer|train)' >> "$sum"
fi
if [ "${NCU:-1}" = 1 ] && command -v ncu > /dev/null; then
  ARAMVS_CV_CHUNK=$best step 150 "ncu stage-2 forward" ncu --clock-control none --kernel-name regex:cost_volume_fwd_planar \
    --launch-skip 1 --launch-count 1 --section SpeedOfLight --section MemoryWorkloadAnalysis \
    --section Occupancy --section LaunchStats --section WarpStateStats \
    python3 -m aramvs.bench.ops --one cost_volume:dtu-stage2:warp --device cuda --reps 1 --no-backward
  sed -n '/cost_volume_fwd_planar/,$p' "$log" | grep -vE '^\s*$' | tail -120 > "$out/ncu_stage2.txt"
fi
cat "$sum"
