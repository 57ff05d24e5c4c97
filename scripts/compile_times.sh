#!/usr/bin/env bash
# Compile time of each public header: a TU that includes it and instantiates its main
# templates (scripts/header_tu.sh), compiled with g++ -std=c++17 -O2 -c. Prints a Markdown
# table of user CPU seconds (/usr/bin/time %U: on a shared machine wall time measures the
# load, not the compiler) and peak memory.
#   bash scripts/compile_times.sh [header...]     (default: every include/presentpostures header)
# PRESENTPOSTURES_INCLUDE_DIR times another copy of the headers with the same TUs, e.g. an
# older commit's: git archive main include | tar -x -C /tmp/old && PRESENTPOSTURES_INCLUDE_DIR=/tmp/old/include ...
# (headers or snippets that do not compile there are reported as such).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
include_dir=${PRESENTPOSTURES_INCLUDE_DIR:-$root/include}
cxx=${CXX:-g++}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
eigen_dir=$(pkg-config --cflags-only-I eigen3 | sed 's/^ *-I//; s/ .*//')

headers=("$@")
[ ${#headers[@]} -gt 0 ] || mapfile -t headers < <(cd "$root/include" && find presentpostures -name '*.hpp' | sort)
echo "| header | user CPU s | peak MB |"
echo "| --- | ---: | ---: |"
for header in "${headers[@]}"; do
  tu="$work/tu.cpp"
  bash "$root/scripts/header_tu.sh" "$header" >"$tu"
  if [ ! -f "$include_dir/$header" ]; then
    echo "| \`$header\` | absent | |"
    continue
  fi
  if /usr/bin/time -f '%U %M' -o "$work/time" "$cxx" -std=c++17 -O2 -I"$include_dir" -isystem "$eigen_dir" \
    -c "$tu" -o "$work/tu.o" 2>"$work/log"; then
    read -r user kb <"$work/time"
    echo "| \`$header\` | $user | $((kb / 1024)) |"
  else
    echo "| \`$header\` | does not compile | |"
  fi
done
echo
echo "$($cxx --version | head -1), -std=c++17 -O2, $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg)"
