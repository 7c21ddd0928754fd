# One device call on the GPU machine, after Warp is installed there (../shared/gpu):
#
#   bash training/calls/table_and_ablations.sh TBL [ABL]
#
# The default evaluation table (`aramvs scoreboard`, the bundle, DTU from runs/sbdata, which
# the call carries) in the background until TBL seconds of the call, and, with ABL > 0, the
# four ablation trainers (training/gpu_ablate.sh) in front until ABL seconds. Keep TBL <= 585
# and ABL <= TBL - 60 (a stopping trainer may take 50 s). Both resume on a warm machine
# (/tmp/table, /tmp/ablate_*). On a fresh machine the table starts from the jobs finished
# (docs/tables/2026-12-24_gpu_default_table_results.tgz: all 62 of them, whose
# fingerprints name the bundle's sha256, so only a new bundle redoes them).
# Leaves in $OUT: table.tgz (scoreboard.json / .md and every result.json) and the
# ablation files of training/gpu_ablate.sh.
set -u
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
tbl=$(( $1 - SECONDS )); abl=$(( ${2:-0} - SECONDS ))
seed=docs/tables/2026-12-24_gpu_default_table_results.tgz
if [ ! -d /tmp/table/runs ] && [ -f "$seed" ]; then
  mkdir -p /tmp/table && tar xzf "$seed" -C /tmp/table && echo "table seeded from $seed"
fi
echo "table budget $tbl s, ablation budget $abl s"
( timeout -s TERM -k 15 $tbl python3 -m aramvs.cli.main scoreboard --out /tmp/table --cache /tmp/sbcache \
    --checkpoint aramvs/weights/aramvs_synth.pt --dtu runs/sbdata --synth-device cuda --no-progress \
    >> /tmp/table.log 2>&1; echo "table rc $? at $SECONDS s" >> /tmp/table.log ) &
tpid=$!
if [ "${2:-0}" -gt 0 ]; then
  SYNTH_WORKERS=2 bash training/gpu_ablate.sh 4000 $abl 2>&1 | grep -v 'libpng warning'
fi
wait $tpid
grep -v 'libpng warning' /tmp/table.log | tail -n 5
cd /tmp/table && tar czf $OUT/table.tgz scoreboard.json scoreboard.md $(find runs -name result.json) 2>/dev/null
python3 -c "import json; d=json.load(open('/tmp/table/scoreboard.json')); print(d['jobs'])"
grep -A12 "^| method | split" /tmp/table/scoreboard.md | head -30
ls -la $OUT
