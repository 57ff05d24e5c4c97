#!/usr/bin/env bash
# Installs the Debian 12 packages the project builds and tests with, when
# any is missing. Needs root (or sudo) only when something is missing.
set -euo pipefail

packages=(
  cmake g++ make pkg-config
  libeigen3-dev          # the only dependency of the core headers
  catch2                 # tests
  libbenchmark-dev       # benchmarks
  libnanoflann-dev       # kd-tree for the shape metrics
  libcli11-dev           # the presentpostures command-line program
  nlohmann-json3-dev     # JSON output of the command-line program
  libxdf-dev             # independent XDF reader, tests only
  clang libclang-rt-14-dev  # libFuzzer targets in CI
  doxygen                # API reference (docs/Doxyfile), CI
  g++-mingw-w64-x86-64   # Windows cross-compile of the core tests (scripts/mingw_tests.sh), CI
  wine64                 # runs those Windows tests, CI
  liblo-dev              # OSC (KinectV2-OSC in, VMC out): adapters/kinect_osc.hpp, adapters/vmc.hpp; optional
  liblo-tools            # oscdump, the independent OSC decoder the VMC tests read
  libpugixml-dev         # InkML output of replay --ink (io/inkml.hpp)
  python3                # cli_live_ink reads the live InkML with an independent parser (xml.etree)
  chromium               # the viewer's browser tests (puppeteer-core drives it; node and npm: scripts/install-viewer.sh)
  libwebsocketpp-dev libboost-dev  # the live viewer's HTTP + WebSocket server (adapters/ws_view.hpp)
)

missing=()
for package in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
echo "installing: ${missing[*]}" >&2
sudo_cmd=()
[ "$(id -u)" -eq 0 ] || sudo_cmd=(sudo)
"${sudo_cmd[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
