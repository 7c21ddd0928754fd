# Sourced by training/gpu_ablate.sh and training/gpu_ablate_files.sh once their four trainers
# run in the background:  finish_ablations SECONDS OUT ORIGIN PID...
# SIGTERM to every trainer after SECONDS (each finishes its step and writes its checkpoint;
# SIGKILL 50 s later), then per run /tmp/ablate_<name>: its last log lines and
# OUT/ablate_<name>.pt (training/ablate_export.py; ORIGIN goes into its summary, "" = from
# scratch), and OUT/ablate_logs.tgz with the four train_log.jsonl and stdout logs.
finish_ablations() {
  local budget=$1 out=$2 origin=$3 name watch
  shift 3
  ( sleep "$budget"; kill -TERM "$@" 2>/dev/null; sleep 50; kill -KILL "$@" 2>/dev/null ) >/dev/null 2>&1 &
  watch=$!
  wait "$@"
  pkill -P "$watch" 2>/dev/null; kill "$watch" 2>/dev/null
  for name in full adia_linear adia_off adrp_off; do
    grep -v 'libpng warning' "/tmp/ablate_$name.out" | tail -n 2
    python3 training/ablate_export.py "/tmp/ablate_$name" "$out/ablate_$name.pt" "$name" "$origin"
  done
  tar czf "$out/ablate_logs.tgz" -C /tmp ablate_full/train_log.jsonl ablate_adia_linear/train_log.jsonl \
    ablate_adia_off/train_log.jsonl ablate_adrp_off/train_log.jsonl \
    ablate_full.out ablate_adia_linear.out ablate_adia_off.out ablate_adrp_off.out
}
