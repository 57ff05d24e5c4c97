#!/usr/bin/env bash
# Before/after compile time of some headers, interleaved: each round times every header with the
# old headers, then with this tree's (scripts/compile_times.sh, user CPU seconds). Taking turns
# spreads the shared machine's changing load over both columns.
#   bash scripts/compile_times_compare.sh OLD_INCLUDE_DIR ROUNDS header...
#   e.g. mkdir -p /tmp/before && git archive cfb28ba include | tar -x -C /tmp/before &&
#        bash scripts/compile_times_compare.sh /tmp/before/include 3 presentpostures/pipeline/replay.hpp
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
old=$1 rounds=$2
shift 2
for ((round = 1; round <= rounds; ++round)); do
  for header in "$@"; do
    echo "$round before $(PRESENTPOSTURES_INCLUDE_DIR=$old bash "$root/scripts/compile_times.sh" "$header" | grep '^| `')"
    echo "$round after  $(bash "$root/scripts/compile_times.sh" "$header" | grep '^| `')"
  done
done
echo "load average $(cut -d' ' -f1-3 /proc/loadavg)"
