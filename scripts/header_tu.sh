#!/usr/bin/env bash
# Prints the translation unit that checks and times one public header (scripts/check_headers.sh,
# scripts/compile_times.sh): its include, then tests/headers/<header>.inc if there is one (code
# that instantiates the header's main templates, so their bodies are compiled too).
#   bash scripts/header_tu.sh presentpostures/resample.hpp
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
header=$1
echo "#include <$header>"
snippet="$root/tests/headers/$header.inc"
if [ -f "$snippet" ]; then
  echo "#line 1 \"tests/headers/$header.inc\""
  cat "$snippet"
fi
