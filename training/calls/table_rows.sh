# One device call on the GPU machine, after Warp is installed there (../shared/gpu):
#
#   bash training/calls/table_rows.sh END [ABL_DIR]
#
# Every row of the default evaluation table at 640x512 (issue 10, item 5):
# - the shipped model and the plane sweep (`aramvs scoreboard`, DTU from runs/sbdata, which
#   the call carries) into /tmp/table;
# - with ABL_DIR (ablate_full.pt, ablate_adia_linear.pt, ablate_adia_off.pt,
#   ablate_adrp_off.pt, carried), each ablation model, network only, into /tmp/abl_<name>.
# The synthetic scenes are rendered first, one process per family, into the shared cache
# /tmp/sbcache, so no two scoreboards render the same scene at once; then the table's
# scoreboard and the ablation models' (one after another: side by side, four of them took
# 67-91 GB of GPU memory each at the peaks and ran out on an H200) run until END seconds of
# the call, 6 CPU threads each. Everything resumes on a warm machine; on a fresh one
# /tmp/table starts from the finished table (docs/tables/2026-12-24_gpu_default_table_results.tgz,
# all 62 jobs, whose fingerprints name the bundle's sha256: only a new bundle redoes them).
# Leaves $OUT/tables.tgz: each folder's scoreboard.json / .md and every result.json.
# CPU plumbing check (tiny scenes, no DTU, no seeding):
#   ROOT=/tmp/tr SYNTH_DEVICE=cpu DTU=none SEED=none ABL_SEED=none EXTRA="--scenes 1 --size 64x64 --views 3 --device cpu" \
#     OUT=/tmp/tr_out bash training/calls/table_rows.sh 300 runs/abl
set -u
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 PYTORCH_CUDA_ALLOC_CONF=expandable_segments:True
end=$1
abl_dir=${2:-}
R=${ROOT:-/tmp}
mkdir -p $R
DTU=${DTU:-runs/sbdata}
sb="python3 -m aramvs.cli.main scoreboard --cache $R/sbcache --synth-device ${SYNTH_DEVICE:-cuda} --no-progress
    --dtu $DTU ${EXTRA:-}"
seed=${SEED:-docs/tables/2026-12-24_gpu_default_table_results.tgz}
if [ ! -d $R/table/runs ] && [ -f "$seed" ]; then
  mkdir -p $R/table && tar xzf "$seed" -C $R/table && echo "table seeded from $seed"
fi
# the ablation models' jobs finished on 2026-12-24 (abl_<name>/runs/.../result.json)
abl_seed=${ABL_SEED:-docs/tables/2026-12-24_ablation_rows_results.tgz}
if [ -n "$abl_dir" ] && [ -f "$abl_seed" ] && ! ls -d $R/abl_* > /dev/null 2>&1; then
  tar xzf "$abl_seed" -C $R && echo "ablation rows seeded from $abl_seed"
fi
for fam in objects room weak; do
  ( timeout -s TERM -k 15 $(( end - SECONDS )) $sb --out $R/table --families $fam --render-only \
      > $R/render_$fam.log 2>&1; echo "render $fam rc $? at $SECONDS s" ) &
done
wait
tail -qn 1 $R/render_*.log
left=$(( end - SECONDS ))
echo "scoreboards: $left s"
( OMP_NUM_THREADS=6 timeout -s TERM -k 15 $left $sb --out $R/table --checkpoint aramvs/weights/aramvs_synth.pt \
    >> $R/table.log 2>&1; echo "table rc $? at $SECONDS s" >> $R/table.log ) &
dirs="table"
if [ -n "$abl_dir" ]; then
  for pt in "$abl_dir"/ablate_*.pt; do
    name=$(basename "$pt" .pt); dirs="$dirs abl_${name#ablate_}"
  done
  # a job that runs out of GPU memory beside the table is tried again (finished jobs are kept)
  ( for pt in "$abl_dir"/ablate_*.pt; do
      name=$(basename "$pt" .pt); name=${name#ablate_}
      for try in 1 2 3; do
        [ $(( end - SECONDS )) -gt 30 ] || break
        OMP_NUM_THREADS=6 timeout -s TERM -k 15 $(( end - SECONDS )) $sb --out $R/abl_$name --checkpoint "$pt" \
          --methods network >> $R/abl_$name.log 2>&1
        rc=$?; echo "abl_$name rc $rc at $SECONDS s (try $try)" >> $R/abl_$name.log
        [ $rc -eq 1 ] || break
      done
    done ) &
fi
wait
cd $R
files=""
for d in $dirs; do
  grep -v 'libpng warning' $R/$d.log | tail -n 2
  [ -f $d/scoreboard.json ] || continue
  files="$files $d/scoreboard.json $d/scoreboard.md $(find $d/runs -name result.json)"
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[1], d['jobs'])" $d/scoreboard.json
done
tar czf $OUT/tables.tgz $files
grep -A12 "^| method | split" $R/table/scoreboard.md | head -14
ls -la $OUT
