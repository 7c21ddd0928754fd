#!/usr/bin/env bash
# The paper's ablations on the GPU machine without Warp there: four runs from scratch with
# the same seed, data (the packed train scenes rendered here, carried as PACK) and wall-time
# budget, side by side on one GPU, differing only in the model flag under test: full (ADIA
# z-score + ADRP), ADIA linear, ADIA off, ADRP off. Torch kernel backend, bf16 autocast.
#
#   PACK=runs/c1 bash training/gpu_ablate_files.sh SECONDS [extra train options]
#
# AMP=off runs it on a CPU (a plumbing check: AMP=off bash ... 60 --max-size 64); SCENES=DIR
# trains on unpacked scenes there instead of a PACK. INIT=CKPT (or INIT=bundled) fine-tunes
# all four from one trained model instead of training from scratch (the --no-adrp run leaves
# its scale network out); give --max-steps N for the same number of steps on a shared CPU.
#
# With no PACK, trains on the scenes a call before left in /tmp/scenes on a warm machine.
# Leaves in $OUT: ablate_<name>.pt (final weights, weights only, ~10 MiB each) and
# ablate_logs.tgz (the four train_log.jsonl and stdout logs). Score them here on the
# validation split: python training/validate.py ablate_*.pt
set -uo pipefail
budget=$1; shift
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null || echo "no GPU"
scenes=${SCENES:-/tmp/scenes}
if [ -n "${SCENES:-}" ]; then
  ls "$scenes"/*/pair.txt >/dev/null 2>&1 || { echo "SCENES=$scenes holds no scenes"; exit 2; }
elif [ -n "${PACK:-}" ] && [ -d "$PACK" ]; then
  python3 training/pack_scenes.py unpack "$PACK" /tmp/scenes
elif ! ls /tmp/scenes/*/pair.txt >/dev/null 2>&1; then
  echo "no pack (PACK=${PACK:-}) and no scenes in /tmp/scenes: carry a pack"; exit 2
fi
init=()
[ -n "${INIT:-}" ] && init=(--init "$INIT")
common=(--data "scenes:$scenes" "${init[@]}" --backend torch --amp "${AMP:-bf16}" --batch-size 4 --num-src 4 --loss-unit interval
        --max-steps 1000000 --epochs 100000 --ckpt-every 100 --log-every 10 --image-every 100000000 --workers 3
        --seed 11 --no-progress "$@")
declare -A flags=([full]="" [adia_linear]="--adia linear" [adia_off]="--adia off" [adrp_off]="--no-adrp")
names=(full adia_linear adia_off adrp_off)
pids=()
for name in "${names[@]}"; do
  rm -rf "/tmp/ablate_$name"
  # shellcheck disable=SC2086
  python3 -m aramvs.cli.main train --out "/tmp/ablate_$name" "${common[@]}" ${flags[$name]} \
    > "/tmp/ablate_$name.out" 2>&1 &
  pids+=($!)
done
# SIGTERM after SECONDS, then the weights and logs into $OUT
source training/ablate_finish.sh
finish_ablations "$budget" "$out" "${INIT:+from $INIT}" "${pids[@]}"
