#!/usr/bin/env bash
# A GPU training call that needs no Warp on the GPU machine: the scenes were rendered here
# and packed (training/pack_scenes.py, carried as runs/pack), the model runs on the torch
# kernel backend with bf16 autocast. For calls too short to install Warp first.
#
#   bash training/gpu_train_files.sh RUN SECONDS [extra train options]
#
# Resumes RUN from training/state/RUN/last.pt when it exists, else starts from the shipped
# weights; writes the run folder straight into $OUT/RUN (checkpoint every 40 steps), so
# what was trained comes back even if the call is cut short.
set -uo pipefail
run=$1; budget=$2; shift 2
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}/$run
mkdir -p "$out/ckpt"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
python3 -c "import torch; print('torch', torch.__version__)"
if [ -d "${PACK:-runs/pack}" ]; then
  python3 training/pack_scenes.py unpack "${PACK:-runs/pack}" /tmp/scenes
elif ls /tmp/scenes/*/pair.txt >/dev/null 2>&1; then
  echo "no pack carried: training on the $(ls -d /tmp/scenes/*/ | wc -l) scenes a call before left on this machine"
else
  echo "no pack (${PACK:-runs/pack}) and no scenes in /tmp/scenes: carry the pack"; exit 2
fi
# a warm machine keeps the run of the call before in /tmp/runs (newer than the committed
# state, and nothing to carry): it wins; a fresh machine resumes from the committed state
state=/tmp/runs/$run
[ -f "$state/last.pt" ] || state=training/state/$run
if [ -f "$state/last.pt" ]; then
  echo "resuming from $state/last.pt"
  cp "$state/last.pt" "$out/ckpt/last.pt"
  [ -f "$state/train_log.jsonl" ] && cp "$state/train_log.jsonl" "$out/train_log.jsonl"
  args=(--resume --max-steps 1000000 --epochs 100000)
else
  args=(--data scenes:/tmp/scenes --init aramvs/weights/aramvs_synth.pt --backend torch --amp bf16 \
        --batch-size 4 --num-src 4 --loss-unit interval --max-steps 1000000 --epochs 100000 \
        --ckpt-every 40 --log-every 10 --image-every 100000000 --workers 8 --seed 3 "$@")
fi
t0=$(date +%s)
# SIGTERM to the trainer alone after SECONDS (it finishes its step and writes the checkpoint;
# its DataLoader workers ignore SIGTERM since 2026-12-17, so a group signal works too), with
# the output in a file that comes back in $OUT.
python3 -m aramvs.cli.main train --out "$out" "${args[@]}" --backend torch --no-progress \
  > "$out/train_stdout.log" 2>&1 &
pid=$!
( sleep "$budget"; kill -TERM "$pid" 2>/dev/null; sleep 60; kill -KILL "$pid" 2>/dev/null ) >/dev/null 2>&1 &
watch=$!
wait "$pid"; rc=$?
pkill -P "$watch" 2>/dev/null; kill "$watch" 2>/dev/null
grep -v 'libpng warning' "$out/train_stdout.log" | tail -n 25
echo "train exit $rc after $(( $(date +%s) - t0 )) s"
rm -rf "$out/tb"
mkdir -p /tmp/runs/$run && cp "$out/ckpt/last.pt" "$out/train_log.jsonl" /tmp/runs/$run/ 2>/dev/null
# the run so far, as `aramvs train-log` tabulates it (header and the last rows)
python3 -m aramvs.cli.main train-log "$out/train_log.jsonl" --every 200 > /tmp/train_log_table.md 2>&1 \
  && { head -n 2 /tmp/train_log_table.md; tail -n 6 /tmp/train_log_table.md; } || cat /tmp/train_log_table.md
