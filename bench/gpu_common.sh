# Sourced by the GPU-session scripts (bench/gpu_warp_bench.sh, bench/gpu_cv_sweep.sh):
#   NAME=cv_sweep; source bench/gpu_common.sh
# sets PYTHONPATH for the Warp of ../shared/gpu, $out ($OUT, made), $log ($out/NAME.log) and
# $sum ($out/NAME_summary.txt, emptied), writes the card, driver, torch and warp versions to
# the summary, and defines `step LIMIT NAME CMD...`: CMD under `timeout LIMIT`, its output to
# the log, its exit status and wall time to the summary.
# PYTHONSAFEPATH: `python3 -m` would put the working directory (this tree) first on sys.path,
# ahead of PYTHONPATH, so that a run given an older tree's PYTHONPATH (an OVERLAY) ran this one
export PYTHONPATH=/tmp/site:$PWD PYTHONUNBUFFERED=1 PYTHONSAFEPATH=1
out=${OUT:-/tmp/out}
mkdir -p "$out"
log=$out/$NAME.log
sum=$out/${NAME}_summary.txt
: > "$sum"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$sum"
python3 -c "import torch, warp; print('torch', torch.__version__, 'warp', warp.__version__)" 2>&1 | tail -1 | tee -a "$sum"
step() {  # step LIMIT NAME CMD...
  local limit=$1 name=$2; shift 2
  echo "=== $name: $*" >> "$log"
  local t0; t0=$(date +%s%N)
  timeout "$limit" "$@" >> "$log" 2>&1
  local rc=$?
  echo "$name: exit $rc, $(( ($(date +%s%N) - t0) / 1000000 )) ms" | tee -a "$sum"
  return $rc
}
