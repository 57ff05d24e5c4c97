# Sourced by the loopback CLI tests (live_ink.sh, live_loopback.sh): an own temporary directory
# ($work), the background children to kill on exit ($pids), and fail MESSAGE, which prints the
# tail of every $work/*.err (the children's stderr) and exits 1.
work=$(mktemp -d)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill -KILL "$pid" 2>/dev/null || true; done
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$work"/*.err; do [ -f "$f" ] && { echo "--- $f" >&2; tail -30 "$f" >&2; }; done
  exit 1
}
# start_child COMMAND...: runs it in the background, killed on exit; its pid in $child_pid.
start_child() {
  "$@" &
  child_pid=$!
  pids+=("$child_pid")
}
