#!/usr/bin/env bash
# Score the four ablation models that training/gpu_ablate.sh left (ablate_<name>.pt in DIR) on
# this CPU, one thread a job, two jobs at a time:
#
#   bash training/score_ablations.sh DIR [OUT]
#
# 1. the validation split (training/validate.py: 8 scenes x 2 references, 320x256 and
#    640x512), into OUT/validate_<size>.txt;
# 2. the synthetic test split, 3 scenes a family at 320x256, 8 views, 4 sources, and DTU
#    scan 24 at 640x512 on reference views 0, 1, 2, 9-13 (the README's CPU table), one
#    scoreboard per model into OUT/sb_<name>/ (the scenes cached in CACHE, default OUT/cache).
# OUT defaults to DIR/scores. A rerun redoes the validation and skips finished scoreboard jobs.
set -euo pipefail
dir=$1; out=${2:-$1/scores}
py=${PYTHON:-.venv/bin/python}
aramvs=${ARAMVS:-.venv/bin/aramvs}
names=(full adia_linear adia_off adrp_off)
for n in "${names[@]}"; do
  [ -f "$dir/ablate_$n.pt" ] || { echo "missing $dir/ablate_$n.pt"; exit 2; }
done
mkdir -p "$out"
export OMP_NUM_THREADS=1
ckpts=("${names[@]/#/$dir/ablate_}"); ckpts=("${ckpts[@]/%/.pt}")
cache=${CACHE:-$out/cache}
taskset -c 0 "$py" training/validate.py "${ckpts[@]}" --size 320x256 > "$out/validate_320x256.txt" 2>&1 &
taskset -c 1 "$py" training/validate.py "${ckpts[@]}" --size 640x512 > "$out/validate_640x512.txt" 2>&1 &
# the test scenes rendered once into the cache, before two scoreboards read it at a time
"$py" - "$cache" <<'PY'
import sys
from pathlib import Path
from aramvs.pipeline.scoreboard import ScoreboardConfig, cached_scene, scene_configs
for _, sc in scene_configs(ScoreboardConfig(scenes=3, size=(320, 256), num_views=8)):
    cached_scene(sc, Path(sys.argv[1]), "cpu")
PY
wait
board() {
  taskset -c "$2" "$aramvs" scoreboard --out "$out/sb_$1" --checkpoint "$dir/ablate_$1.pt" --methods network \
    --scenes 3 --size 320x256 --views 8 --dtu ../shared/data --dtu-views 0,1,2,9,10,11,12,13 --device cpu \
    --cache "$cache" --no-progress > "$out/sb_$1.log" 2>&1
}
board full 0 & board adia_linear 1 & wait
board adia_off 0 & board adrp_off 1 & wait
cat "$out/validate_320x256.txt" "$out/validate_640x512.txt"
for n in "${names[@]}"; do
  echo "== $n"; grep -E "^\| network \| all|^\| network \| [0-9]" "$out/sb_$n/scoreboard.md"
done
