#!/usr/bin/env bash
# One training call on the GPU machine (the `device` tool), run from the repository root
# after Warp is installed there (../shared/gpu: the last part's install-on-device.sh), so
# the synthetic world renders on the GPU inside the training process (--synth):
#
#   bash training/gpu_train.sh RUN SECONDS [train options for a new run]
#
# Resumes run RUN from the newest state there is: /tmp/runs/RUN on a warm machine (the call
# before left it there; nothing to carry), else the committed training/state/RUN/last.pt,
# else starts it with the given options. Trains until SECONDS have passed (then SIGTERM: the
# loop finishes its step and writes a checkpoint), and leaves in $OUT what the next call
# and the repository need: last.pt (model, optimizer, stream position; < 16 MiB), best.pt
# (best validation weights), train_log.jsonl and train_stdout.log. Copy them back into
# training/state/RUN/. With AVERAGE=N (and --keep-every in the run's options) it also leaves
# mean.pt: the mean of the last N kept checkpoints (training/average.py), weights only.
set -uo pipefail
run=$1; budget=$2; shift 2
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
work=/tmp/runs/$run
mkdir -p "$work/ckpt" "$out"
if [ -f "$work/ckpt/last.pt" ]; then
  echo "resuming from $work/ckpt/last.pt (left by the call before on this machine)"
  args=(--resume)
elif [ -f "training/state/$run/last.pt" ]; then
  echo "resuming from training/state/$run/last.pt"
  cp "training/state/$run/last.pt" "$work/ckpt/last.pt"
  [ -f "training/state/$run/best.pt" ] && cp "training/state/$run/best.pt" "$work/ckpt/best.pt"
  [ -f "training/state/$run/train_log.jsonl" ] && cp "training/state/$run/train_log.jsonl" "$work/train_log.jsonl"
  args=(--resume)
else
  args=("$@")
fi
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
t0=$(date +%s)
timeout -s TERM -k 60 "$budget" python3 -m aramvs.cli.main train --out "$work" "${args[@]}" --no-progress \
  --synth-workers "${SYNTH_WORKERS:-10}" > "$out/train_stdout.log" 2>&1
rc=$?
grep -v -e 'libpng warning' "$out/train_stdout.log" | tail -n 20
echo "train exit $rc after $(( $(date +%s) - t0 )) s"
rm -rf "$work/tb"
for f in "$work/ckpt/last.pt" "$work/ckpt/best.pt" "$work/train_log.jsonl"; do
  [ -f "$f" ] && cp "$f" "$out/"
done
if [ "${AVERAGE:-0}" -gt 1 ]; then
  mapfile -t kept < <(ls "$work"/ckpt/step_*.pt 2>/dev/null | sort | tail -n "$AVERAGE")
  if [ "${#kept[@]}" -ge 2 ]; then
    python3 training/average.py "$out/mean.pt" "${kept[@]}"
  else
    echo "AVERAGE=$AVERAGE: only ${#kept[@]} kept checkpoint(s) in $work/ckpt (train with --keep-every)"
  fi
fi
# the run so far, as `aramvs train-log` tabulates it (header and the last rows)
python3 -m aramvs.cli.main train-log "$work/train_log.jsonl" --every 200 > /tmp/train_log_table.md 2>&1 \
  && { head -n 2 /tmp/train_log_table.md; tail -n 6 /tmp/train_log_table.md; } || cat /tmp/train_log_table.md
