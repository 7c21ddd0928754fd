#!/usr/bin/env bash
# The paper's ablations from scratch with one short budget, on the GPU machine with Warp there
# (../shared/gpu: the last part's install-on-device.sh), the synthetic world streamed and
# rendered on the GPU inside each trainer (--synth):
#
#   bash training/gpu_ablate.sh STEPS SECONDS
#
# Four runs side by side on one GPU, with the same seed, data stream, optimizer and step
# budget, differing only in the model flag under test: full (ADIA z-score + ADRP), ADIA
# linear, ADIA off, ADRP off. Each stops at STEPS optimizer steps or after SECONDS (SIGTERM:
# it finishes its step and writes its checkpoint), whichever comes first. A later call on the
# warm machine resumes all four from /tmp/ablate_<name> (the step each reached is in its log
# and in the summary printed at the end). Leaves in $OUT: ablate_<name>.pt (last weights,
# weights only, ~10 MiB each) and ablate_logs.tgz (the four train_log.jsonl and stdout logs).
# Score them here: python training/validate.py ablate_*.pt
#
# LR (default 3e-4), SIZE (default 320x256), NUM_SRC (default 2: the paper's 3 training
# views), BACKEND, AMP (default warp, bf16; AMP=off for a CPU plumbing check: SIZE=64x64
# AMP=off bash training/gpu_ablate.sh 3 300) and SYNTH_WORKERS (per run, default 3) set the
# shared recipe of a new start.
set -uo pipefail
steps=$1; budget=$2
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null || echo "no GPU"
common=(--synth objects,room,outdoor,weak --synth-size "${SIZE:-320x256}" --synth-views 10 --synth-pool 24
        --synth-uses 12 --backend "${BACKEND:-warp}" --amp "${AMP:-bf16}" --batch-size 4 --num-src "${NUM_SRC:-2}" --loss-unit interval
        --lr "${LR:-0.0003}" --epochs 100000 --samples-per-epoch 8000 --val-every 500 --val-scenes 8 --val-refs 2
        --ckpt-every 100 --log-every 10 --image-every 100000000 --seed 0)
declare -A flags=([full]="" [adia_linear]="--adia linear" [adia_off]="--adia off" [adrp_off]="--no-adrp")
names=(full adia_linear adia_off adrp_off)
pids=()
for name in "${names[@]}"; do
  run=/tmp/ablate_$name
  if [ -f "$run/ckpt/last.pt" ]; then
    args=(--resume)
  else
    rm -rf "$run"
    # shellcheck disable=SC2206
    args=("${common[@]}" ${flags[$name]})
  fi
  python3 -m aramvs.cli.main train --out "$run" "${args[@]}" --max-steps "$steps" --no-progress \
    --synth-workers "${SYNTH_WORKERS:-3}" >> "$run.out" 2>&1 &
  pids+=($!)
done
# SIGTERM after SECONDS, then the weights and logs into $OUT
source training/ablate_finish.sh
finish_ablations "$budget" "$out" "" "${pids[@]}"
