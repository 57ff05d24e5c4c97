#!/usr/bin/env bash
# The README's two quick-start commands:
#   bash scripts/run.sh demo   install what is missing, build, run the main job on bundled data
#   bash scripts/run.sh test   install what is missing, build, run every test
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${PRESENTPOSTURES_BUILD_DIR:-$root/build}
jobs=${PRESENTPOSTURES_JOBS:-2}

bash "$root/scripts/install-deps.sh"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null

case "${1:-}" in
  demo)
    cmake --build "$build" -j "$jobs" --target presentpostures_cli
    "$build/examples/presentpostures" calibrate "$root/tests/data/broad_07_fast_rotation_B.csv" \
      --quaternion-columns opt_qw,opt_qx,opt_qy,opt_qz --align-ms 0,20000 --pose-ms 170000,184000
    ;;
  test)
    cmake --build "$build" -j "$jobs"
    ctest --test-dir "$build" -j "$jobs" --output-on-failure
    ;;
  *)
    echo "usage: bash scripts/run.sh demo|test" >&2
    exit 2
    ;;
esac
