#!/usr/bin/env bash
# Installs the viewer's npm packages (viewer/package.json, pinned by
# viewer/package-lock.json): three (inlined into DIR/viewer.html by
# `presentpostures replay`) and puppeteer-core (the browser tests drive the
# system Chromium with it). Needs node and npm; `npm ci` installs exactly the
# lockfile's versions. See docs/viewer.md.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root/viewer"
command -v npm >/dev/null || { echo "install-viewer.sh: npm not found (install Node.js 18 or later with npm)" >&2; exit 1; }
npm ci --no-audit --no-fund --loglevel=error
