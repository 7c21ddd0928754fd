#!/usr/bin/env bash
# Issue 12 on the GPU machine: `aramvs infer` end to end (reading the images, the network,
# writing PFM / PNG) on a carried scene, with the reading and writing overlapped
# (--io-threads 2, the default) and without (--io-threads 0), in one call.
#
#   bash bench/gpu_infer_e2e.sh SCENE [infer options, e.g. --num-src 6 --planes dtu_test]
#
# SCENE is a copy of ../shared/data/dtu_scan24 (images/, cams/, pair.txt: about 19 MB; the
# masks are not needed) carried as e.g. runs/dtu24_full. Prints, per setting, the whole
# call's time a view (what the CLI prints) and the median network time a view (from
# infer_log.jsonl, the first view left out as the warm-up); logs go to $OUT/infer_io*.log.
set -uo pipefail
scene=$1; shift
export PYTHONPATH=$PWD PYTHONUNBUFFERED=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader
python3 -c "import torch; print('torch', torch.__version__)"
for io in 2 0; do
  d=/tmp/infer_e2e_io$io
  rm -rf "$d"
  python3 -m aramvs.cli.main infer "$scene" --out "$d" --io-threads "$io" --no-progress "$@" \
    > "$out/infer_io$io.log" 2>&1
  echo "io-threads $io: exit $?"
  grep -E 'end to end|all [0-9]+' "$out/infer_io$io.log" || tail -5 "$out/infer_io$io.log"
  python3 -m bench.infer_log_summary "$d/infer_log.jsonl"
done
