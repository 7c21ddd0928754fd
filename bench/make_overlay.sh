#!/usr/bin/env bash
# The files of aramvs/ and kernels/ that changed since REV, as they were at REV, under DIR (the OVERLAY of
# bench/gpu_round.sh PART=7/11: the device copies this tree and lays DIR over it to run the
# old code beside the new in one call; the device has no git). Run here, then carry DIR.
#   bash bench/make_overlay.sh 0f35136 runs/old_overlay11
set -euo pipefail
rev=${1:?REV}
dir=${2:?DIR}
rm -rf "$dir" && mkdir -p "$dir"
git diff --name-only --diff-filter=MD "$rev" -- aramvs kernels | while read -r f; do
  mkdir -p "$dir/$(dirname "$f")"
  git show "$rev:$f" > "$dir/$f"
done
# files added since REV would still be imported from this tree: list them
added=$(git diff --name-only --diff-filter=A "$rev" -- aramvs kernels)
[ -z "$added" ] || echo "make_overlay: added since $rev (left in place): $added" >&2
echo "$(find "$dir" -type f | wc -l) files of $rev in $dir"
