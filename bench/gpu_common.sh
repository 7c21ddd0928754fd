# Sourced by the GPU-session scripts (bench/gpu_warp_bench.sh, bench/gpu_cv_sweep.sh):
#   NAME=cv_sweep; source bench/gpu_common.sh
# sets PYTHONPATH for the Warp of ../shared/gpu, $out ($OUT, made), $log ($out/NAME.log) and
# $sum ($out/NAME_summary.txt, emptied), writes the card, driver, torch and warp versions to
# the summary, writes Python's byte code of Warp and the tree (BYTECODE=1, the default), and
# defines `step LIMIT NAME CMD...`: CMD under `timeout LIMIT`, its output to the log, its exit
# status and wall time to the summary.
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
# Python's byte code of Warp and this tree, as pip writes it on install: Warp is unpacked there
# from ../shared/gpu's parts without it, and Python on that machine writes none, so every process
# compiled Warp's sources again (its import 0.85-0.96 s against 0.32-0.36 s, the interpreter lock
# held 0.55-0.65 s of it; bench/RESULTS.md, thirty-fifth session). BYTECODE=0 leaves it out.
if [ "${BYTECODE:-1}" = 1 ]; then
  python3 -m compileall -q -j 8 /tmp/site/warp aramvs kernels bench > /dev/null 2>&1 \
    && echo "byte code written (Warp, aramvs)" | tee -a "$sum"
fi
step() {  # step LIMIT NAME CMD...
  local limit=$1 name=$2; shift 2
  echo "=== $name: $*" >> "$log"
  local t0; t0=$(date +%s%N)
  timeout "$limit" "$@" >> "$log" 2>&1
  local rc=$?
  echo "$name: exit $rc, $(( ($(date +%s%N) - t0) / 1000000 )) ms" | tee -a "$sum"
  return $rc
}
