#!/usr/bin/env bash
# One GPU-machine session (after the warp install calls): the cost-volume microbenchmarks
# first (the log is written as it goes, so a call cut short still returns them), then CUDA
# parity of every Warp kernel (both cost-volume layouts), optionally the vec4 layout's timings
# (WITH_VEC4=1) and a channel-chunk sweep (CHUNKS="4 16"), then the whole-model timings. Everything goes to $OUT/session.log plus a few
# JSON files (the device tool returns at most 8 files); each part has a time limit so the
# whole call ends inside the device tool's 10-minute limit.
set -u
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1
OUT=${OUT:-/tmp/out}
LOG=$OUT/session.log
run() {  # run LIMIT_S NAME CMD...: log everything, print the exit status
  local limit=$1 name=$2; shift 2
  echo "=== $name: $*" >> $LOG
  timeout "$limit" "$@" >> $LOG 2>&1; echo "$name rc=$?" | tee -a $LOG
}
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee $LOG
run ${T_CV:-150} bench_cv_planar env ARAMVS_CV_LAYOUT=planar python3 -m bench.bench_ops --device cuda \
  --ops cost_volume --cases dtu,train --reps 20 --json $OUT/ops_cv_planar.json
[ -n "${WITH_VEC4:-}" ] && run ${T_CV4:-90} bench_cv_vec4 env ARAMVS_CV_LAYOUT=vec4 python3 -m bench.bench_ops \
  --device cuda --ops cost_volume --cases dtu-stage2,dtu-stage4 --backends warp --reps 20 --json $OUT/ops_cv_vec4.json
run ${T_CHECK:-120} check_cuda python3 bench/check_cuda.py --cases ${CHECK_CASES:-2}
grep -E "MISMATCH|parity" $LOG
for c in ${CHUNKS:-}; do
  run ${T_CHUNK:-60} bench_cv_chunk$c env ARAMVS_CV_LAYOUT=planar ARAMVS_CV_CHUNK=$c python3 -m bench.bench_ops \
    --device cuda --ops cost_volume --cases dtu-stage2,dtu-stage4 --backends warp --reps 20 \
    --json $OUT/ops_cv_chunk$c.json
done
run ${T_PIPE:-150} bench_pipeline python3 -m bench.bench_pipeline --device cuda
# the tables, last, for the call's output tail
grep -E "^\||^device:|rc=" $LOG | grep -v "^| op | case\|^|---" | tail -60
