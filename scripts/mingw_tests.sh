#!/usr/bin/env bash
# Cross-compiles the core tests for Windows with mingw-w64 (Debian g++-mingw-w64-x86-64) and,
# where wine is installed (Debian wine64), runs them:
#   bash scripts/mingw_tests.sh [build dir]          (default: build-mingw)
# The core tests are every tests/test_*.cpp that uses no socket, child process, command-line
# program or optional dependency (the exclusion pattern below), so a new core test is covered
# without editing a list. Catch2 and Eigen are header-only: the Debian headers serve both
# targets. -O1: test_auto_calibration is the longest compile (docs/build.md, "Portability").
# PRESENTPOSTURES_JOBS (default 2) compiles at once; PRESENTPOSTURES_MINGW_RUN=0 only builds.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
out=$(realpath -m "${1:-$root/build-mingw}")
cxx=${PRESENTPOSTURES_MINGW_CXX:-x86_64-w64-mingw32-g++-posix}
mkdir -p "$out/include"
# Only Catch2's directory, not all of /usr/include (glibc's headers are not mingw's).
ln -sfn /usr/include/catch2 "$out/include/catch2"
[ ! -f /usr/include/nanoflann.hpp ] || ln -sfn /usr/include/nanoflann.hpp "$out/include/nanoflann.hpp"
eigen_dir=$(pkg-config --cflags-only-I eigen3 | sed 's/^ *-I//; s/ .*//')
warnings=(-Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wsign-conversion -Werror)
# The core headers alone first, with nothing defined: no POSIX header, no M_PI (POSIX, hidden
# by mingw's strict -std=c++17 as by MSVC), no compiler extension (-Wpedantic). Core: the top
# level and detail/ (not its socket code); io/ is files, portable too; adapters/ (sockets),
# pipeline/ and sim/ are not core.
core_headers=$(cd "$root/include" && ls presentpostures/*.hpp presentpostures/detail/*.hpp presentpostures/io/*.hpp |
  grep -v 'posix_socket\|inkml')  # io/inkml.hpp needs pugixml, an optional library
for header in $core_headers; do
  echo "#include <$header>" | $cxx -std=c++17 "${warnings[@]}" -I"$root/include" -isystem "$eigen_dir" -isystem "$out/include" \
    -x c++ -fsyntax-only - || { echo "mingw-w64: $header does not compile alone"; exit 1; }
done
echo "mingw-w64: $(echo "$core_headers" | wc -w) core headers compile alone"
# The tests themselves use M_PI: _USE_MATH_DEFINES, as on MSVC.
flags=(-std=c++17 -O1 "${warnings[@]}" -D_USE_MATH_DEFINES
  -I"$root/include" -isystem "$eigen_dir" -isystem "$out/include"
  -DPRESENTPOSTURES_TEST_DATA_DIR="\"$root/tests/data\"")
export cxx out
export flags_string="${flags[*]}"

excluded='abi/|udp_|posix_socket|PRESENTPOSTURES_CLI|xdf|session_log|metrics|nlohmann|pipeline/|bvh_presenter|sys/|unistd|inkml|ws_view|kinect_osc|vmc.hpp'
tests=()
for source in "$root"/tests/test_*.cpp; do
  grep -q -E "$excluded" "$source" || tests+=("$(basename "$source" .cpp)")
done
echo "mingw-w64 core tests (${#tests[@]}): ${tests[*]}"

[ -f "$out/catch_main.o" ] || $cxx ${flags_string} -c "$root/tests/catch_main.cpp" -o "$out/catch_main.o"
build_one() {
  # -static: the .exe needs no mingw runtime DLLs next to it.
  $cxx ${flags_string} "$1" "$out/catch_main.o" -static -o "$out/$2.exe" && echo "built $2.exe"
}
export -f build_one
for test in "${tests[@]}"; do echo "$root/tests/$test.cpp $test"; done |
  xargs -P "${PRESENTPOSTURES_JOBS:-2}" -L 1 bash -c 'build_one "$@"' _

wine=$(command -v wine64 || command -v wine || ls /usr/lib/wine/wine64 2>/dev/null || true)
if [ "${PRESENTPOSTURES_MINGW_RUN:-1}" = 0 ] || [ -z "$wine" ]; then
  echo "built only (wine: ${wine:-not installed})"
  exit 0
fi
export WINEPREFIX="$out/wineprefix" WINEDEBUG=-all
passed=0
failed=0
for test in "${tests[@]}"; do
  if "$wine" "$out/$test.exe" >"$out/$test.log" 2>&1; then
    passed=$((passed + 1))
    echo "passed $test: $(grep -E 'All tests passed|test cases' "$out/$test.log" | tail -1)"
  else
    failed=$((failed + 1))
    echo "FAILED $test under wine:"
    tail -30 "$out/$test.log"
  fi
done
echo "mingw-w64 under wine: $passed passed, $failed failed"
[ "$failed" -eq 0 ]
