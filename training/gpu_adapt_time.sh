#!/usr/bin/env bash
# Issue 11 on the GPU machine: time `aramvs adapt` of a calibrated scene (carried, e.g. a copy
# of ../shared/data/dtu_scan24_640x512 as runs/dtu24_640) at one or more working sizes, on the
# torch kernel backend (the GPU machine has no Warp unless ../shared/gpu installed it).
#
#   bash training/gpu_adapt_time.sh SCENE STEPS SIZE [SIZE ...]
#
# ADAPT_ARGS="--synth-ratio 0.25" passes more options to every `aramvs adapt`; TAG names
# the folders adapt_TAG_SIZE instead of adapt_SIZE.
#
# Leaves $OUT/adapt.tgz: for each SIZE, adapt_SIZE/{adapted.pt, adapt.json, adapt_log.jsonl,
# adapt_loss.png, stdout.log}; score the adapted models here with `aramvs scoreboard
# --checkpoint ...`. The summary line's "seconds" is the training call (its data loader,
# model set-up and checkpoints included; process start, imports and the final write of
# adapted.pt not); the whole command's time is printed beside it.
set -uo pipefail
scene=$1; steps=$2; shift 2
export PYTHONPATH=${PYTHONPATH:+$PYTHONPATH:}$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
work=/tmp/adapt_time
mkdir -p "$work" "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
for size in "$@"; do
  d=$work/adapt_${TAG:+${TAG}_}$size
  rm -rf "$d"
  t0=$(date +%s.%N)
  python3 -m aramvs.cli.main adapt "$scene" --out "$d" --steps "$steps" --max-size "$size" \
    --backend "${BACKEND:-torch}" --no-progress ${ADAPT_ARGS:-} > "$work/stdout_$size.log" 2>&1
  rc=$?
  t1=$(date +%s.%N)
  mkdir -p "$d" && mv "$work/stdout_$size.log" "$d/stdout.log"
  rm -rf "$d/ckpt" "$d/tb"
  python3 - "$d" "$size" "$rc" "$t0" "$t1" <<'PY'
import json, sys
from pathlib import Path
d, size, rc, t0, t1 = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
try:
    lines = (d / "stdout.log").read_text().splitlines()
    r = json.loads(next(l for l in lines if l.startswith('{"checkpoint"')))
    print(f"{d.name}: max-size {size}: {r['steps']} steps, adaptation {r['seconds']:.1f} s "
          f"({1000 * r['seconds_per_step']:.0f} ms a step), whole command {t1 - t0:.1f} s, "
          f"loss {r['first_loss']:.4f} -> {r['last_loss']:.4f}")
except (OSError, KeyError, ValueError, StopIteration):
    print(f"max-size {size}: adapt exit {rc}, no summary line; tail of stdout:")
    print("".join((d / "stdout.log").read_text().splitlines(True)[-15:]) if (d / "stdout.log").is_file() else "-")
PY
done
tar czf "$out/adapt.tgz" -C "$work" .
