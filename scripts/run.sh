#!/usr/bin/env bash
# The README's two quick-start commands:
#   bash scripts/run.sh demo   install what is missing, build, run the main job on bundled data
#   bash scripts/run.sh test   install what is missing, build, run every test
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${PRESENTPOSTURES_BUILD_DIR:-$root/build}
jobs=${PRESENTPOSTURES_JOBS:-2}

bash "$root/scripts/install-deps.sh"
# three.js for DIR/viewer.html and puppeteer-core for its browser tests (viewer/package-lock.json).
bash "$root/scripts/install-viewer.sh"
# PRESENTPOSTURES_CMAKE_ARGS: extra configure options (CI passes -DPRESENTPOSTURES_WERROR=ON).
# shellcheck disable=SC2086
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release ${PRESENTPOSTURES_CMAKE_ARGS:-} >/dev/null

case "${1:-}" in
  demo)
    # The main job: replay the bundled simulated session (setting 2, see
    # examples/data/README.md), print Table I, write traces, BVH and figure.
    cmake --build "$build" -j "$jobs" --target presentpostures_cli
    "$build/examples/presentpostures" replay "$root/examples/data/session_setting2.xdf" --out "$build/demo"
    echo "outputs: $build/demo (trace_<setup>.csv, motion_<setup>.bvh, report.json, traces.svg, viewer.html)"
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
