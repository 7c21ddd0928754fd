#!/usr/bin/env bash
# Issue 12, a shorter call than gpu_warp_bench.sh: `aramvs infer` end to end on SCENE (a copy
# of ../shared/data/dtu_scan24, carried) at 1280 in float32 with both kernel backends, with
# TF32 on (torch's default) and off, the agreement of each pair, then Warp bf16 at 1600 and
# `aramvs fuse` of those depth maps on the GPU (section 3 of gpu_warp_bench.sh, which adds
# Warp bf16 at 1280).   [CFGS="BACKEND AMP SIZE,..."] bash bench/gpu_e2e_retime.sh SCENE
# AMP: off, bf16 or notf32 (float32 with TF32 off), each with an optional +cudnn (cuDNN
# autotuning on, torch.backends.cudnn.benchmark), e.g. CFGS="warp bf16 1280,warp bf16+cudnn 1280".
# E2E_ARGS: more `aramvs infer` options for every configuration (e.g. "--io-threads 8").
set -uo pipefail
scene=$1
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}; mkdir -p "$out"; log=$out/e2e_retime.log; sum=$out/e2e_retime_summary.txt; : > "$sum"
nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | tee -a "$sum"
# python3 -m MODULE with TF32 off (E2E_NOTF32=1) and/or cuDNN autotuning on (E2E_CUDNN=1); an
# array, not a function: `timeout` runs programs only
wrapped=(python3 -c "import os, runpy, sys, torch
if os.environ.get('E2E_NOTF32') == '1':
    torch.backends.cudnn.allow_tf32 = False
    torch.backends.cuda.matmul.allow_tf32 = False
if os.environ.get('E2E_CUDNN') == '1':
    torch.backends.cudnn.benchmark = True
mod = sys.argv[1]; sys.argv = sys.argv[1:]
runpy.run_module(mod, run_name='__main__', alter_sys=True)")
# this call's outputs only: a folder per call, so no pair below compares a run of an earlier call
root=$(mktemp -d /tmp/e2e.XXXXXX)
IFS=, read -ra cfgs <<< "${CFGS:-torch off 1280,warp off 1280,torch notf32 1280,warp notf32 1280,warp bf16 1600}"
for cfg in "${cfgs[@]}"; do
  set -- $cfg
  # AMP token: off | bf16 | notf32 (float32, TF32 off), each optionally +cudnn (autotuning on)
  d=$root/$1_${2/+/_}_$3; amp=${2%+cudnn}; notf32=0; cudnn=0
  [ "$amp" = notf32 ] && notf32=1 && amp=off
  [ "$2" != "${2%+cudnn}" ] && cudnn=1
  t0=$(date +%s%N)
  E2E_NOTF32=$notf32 E2E_CUDNN=$cudnn timeout "${T_E2E:-150}" "${wrapped[@]}" aramvs.cli.main infer "$scene" --out "$d" --backend "$1" --amp "$amp" --num-src 6 \
    --planes dtu_test --max-size "$3" --no-progress ${E2E_ARGS:-} >> "$log" 2>&1
  echo "infer $cfg: exit $?, $(( ($(date +%s%N) - t0) / 1000000 )) ms" | tee -a "$sum"
  grep -E 'end to end' "$log" | tail -1 >> "$sum"
  grep -E '^  of which' "$log" | tail -1 >> "$sum"
  python3 -m bench.infer_log_summary "$d/infer_log.jsonl" "$cfg" >> "$sum"
done
for pair in "torch_off_1280 warp_off_1280" "torch_off_1280 warp_bf16_1280" "warp_bf16_1280 warp_bf16_cudnn_1280" "torch_notf32_1280 warp_notf32_1280" \
            "torch_off_1280 torch_notf32_1280"; do
  set -- $pair
  [ -d "$root/$1" ] && [ -d "$root/$2" ] || continue
  python3 -m bench.compare_depths "$root/$1" "$root/$2" > /tmp/cmp.txt 2>&1
  cat /tmp/cmp.txt >> "$log"; echo "$2 vs $1: $(grep -E 'within 1 interval' /tmp/cmp.txt | tail -1)" >> "$sum"
done
if [ -d "$root/warp_bf16_1600" ]; then
  python3 -m aramvs.cli.main fuse --depth "$root/warp_bf16_1600" --out "$root/fused.ply" --backend warp \
    --device cuda --no-progress --overwrite >> "$log" 2>&1
  tail -4 "$log" >> "$sum"
fi
cat "$sum"
