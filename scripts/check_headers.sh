#!/usr/bin/env bash
# Every public header alone in its own translation unit, with strict warnings as errors:
#   bash scripts/check_headers.sh [compiler...]        (default: g++ clang++; C++17 and C++20)
# The headers are found by a glob (include/presentpostures/**/*.hpp), so a new header is
# checked without editing a list. The C++17 TU is the header's include plus, if present,
# tests/headers/<header path>.inc: code that instantiates the header's main templates (a
# warning inside a template shows only when it is instantiated); the C++20 TU is the include alone. Headers that need optional
# dependencies (nanoflann, nlohmann-json) find them in the default system include path,
# where Debian installs them; Eigen comes from pkg-config, as -isystem.
# PRESENTPOSTURES_JOBS (default 2) compiles run at once. Exits 1 if any TU fails.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
compilers=("$@")
[ ${#compilers[@]} -gt 0 ] || compilers=(g++ clang++)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

eigen_dir=$(pkg-config --cflags-only-I eigen3 | sed 's/^ *-I//; s/ .*//')
export root work eigen_dir

# Combinations a third-party header cannot compile, each with its reason; reported as "skip".
# websocketpp 0.8.2 (Debian, the latest release) writes template-ids as constructor names, which
# C++20 forbids and GCC refuses (zaphoyd/websocketpp issues 991 and 1124; Clang accepts them).
known_failure() {
  case "$1 $2 $3" in
  "g++ c++20 presentpostures/adapters/ws_view.hpp") echo "websocketpp 0.8.2 is not C++20 with GCC" ;;
  *) return 1 ;;
  esac
}
export -f known_failure

check_one() {
  local compiler=$1 standard=$2 header=$3
  local name tu log reason
  if reason=$(known_failure "$compiler" "$standard" "$header"); then
    echo "skip $compiler $standard $header: $reason"
    return 0
  fi
  name=$(echo "$header" | tr '/.' '__')
  # C++17 with the instantiation code; C++20 the header alone (the instantiations cost most of the
  # time and their warnings rarely depend on the standard; what C++20 changes in the header itself
  # is parsed either way).
  tu="$work/${name}.cpp"
  [ "$standard" = c++17 ] || tu="$work/${name}_alone.cpp"
  log="$work/${name}_${compiler}_${standard}.log"
  if "$compiler" -std="$standard" -fsyntax-only -Wall -Wextra -Wpedantic -Wshadow -Wconversion \
    -Wsign-conversion -Werror -I"$root/include" -isystem "$eigen_dir" "$tu" >"$log" 2>&1; then
    echo "ok   $compiler $standard $header"
  else
    echo "FAIL $compiler $standard $header"
    head -40 "$log"
    return 1
  fi
}
export -f check_one

headers=$(cd "$root/include" && find presentpostures -name '*.hpp' | sort)
for header in $headers; do
  name=$(echo "$header" | tr '/.' '__')
  bash "$root/scripts/header_tu.sh" "$header" >"$work/${name}.cpp"
  echo "#include <$header>" >"$work/${name}_alone.cpp"
done
status=0
for compiler in "${compilers[@]}"; do
  for standard in c++17 c++20; do
    for header in $headers; do echo "$compiler $standard $header"; done
  done
done | xargs -P "${PRESENTPOSTURES_JOBS:-2}" -L 1 bash -c 'check_one "$@"' _ | tee "$work/results.txt" || status=1
echo "headers: $(echo "$headers" | wc -w), compilers: ${compilers[*]}, standards: c++17 c++20," \
  "$(grep -c '^ok' "$work/results.txt") passed, $(grep -c '^FAIL' "$work/results.txt" || true) failed," \
  "$(grep -c '^skip' "$work/results.txt" || true) skipped (a dependency's own limit, named above)"
exit $status
