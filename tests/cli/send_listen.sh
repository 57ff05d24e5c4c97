#!/usr/bin/env bash
# presentpostures send -> listen over loopback (127.0.0.1 only).
#   send_listen.sh CLI ANDROID_CSV roundtrip   send a real Android stream as two sensors, listen, compare
#   send_listen.sh CLI ANDROID_CSV signals     listen stops cleanly on SIGTERM, SIGINT and --duration-s
#   send_listen.sh CLI ANDROID_CSV malformed   malformed PACKETS.csv and options exit 2 naming the position
#   send_listen.sh CLI ANDROID_CSV replay      receive a session log, replay it (watch-only: orientations)
#   send_listen.sh CLI ANDROID_CSV many_sensors  300 sensors from one sender: the 1 Hz report stays bounded
set -euo pipefail
cli=$1
android=$2
mode=$3
work=$(mktemp -d)
listen_pid=
cleanup() {
  if [ -n "$listen_pid" ]; then kill -KILL "$listen_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL: $*" >&2
  for f in "$work"/*.err; do [ -f "$f" ] && { echo "--- $f" >&2; tail -20 "$f" >&2; }; done
  exit 1
}

# Starts listen (or another receiving COMMAND) on a free loopback port; sets listen_pid and port.
# The output files exist before the child starts (it only appends to them), so polling them never
# races the child's own redirections; the wait is generous (60 s) for a loaded machine.
start_listen() {
  local name=$1
  shift
  : >"$work/$name.out"
  : >"$work/$name.err"
  "$cli" "${COMMAND:-listen}" --bind 127.0.0.1 --port 0 "$@" >>"$work/$name.out" 2>>"$work/$name.err" &
  listen_pid=$!
  port=
  for _ in $(seq 600); do
    port=$(sed -n 's/.*udp receiver on 127\.0\.0\.1:\([0-9][0-9]*\).*/\1/p' "$work/$name.err" || true)
    [ -n "$port" ] && return 0
    kill -0 "$listen_pid" 2>/dev/null || fail "listen ($name) exited before reporting its port"
    sleep 0.1
  done
  fail "listen did not report its port"
}

# Waits (up to 60 s) until the receiver's once-a-second report counts at least $2 accepted packets.
wait_accepted() {
  local name=$1 want=$2 got
  for _ in $(seq 600); do
    got=$(sed -n 's/.* sensors, \([0-9][0-9]*\) packets,.*/\1/p' "$work/$name.err" | tail -1 || true)
    [ -n "$got" ] && [ "$got" -ge "$want" ] && return 0
    sleep 0.1
  done
  fail "the receiver ($name) counted ${got:-no} packets of $want"
}

# Waits for listen to exit; checks status 0 and the final summary line.
finish_listen() {
  local name=$1 rc=0
  wait "$listen_pid" || rc=$?
  listen_pid=
  [ "$rc" -eq 0 ] || fail "listen ($name) exited with $rc"
  grep -q '^presentpostures: stopped after' "$work/$name.err" || fail "listen ($name) printed no summary"
}

# Sensor 0 and 1 both carry the recording; timestamps relative to its first row.
awk -F, 'NR == 1 { print "sensor_id,timestamp_ms,w,x,y,z"; next }
         { if (t0 == "") t0 = $2; for (s = 0; s < 2; ++s) print s "," ($2 - t0) "," $4 "," $5 "," $6 "," $7 }' \
  "$android" >"$work/packets.csv"
rows=$(($(wc -l <"$work/packets.csv") - 1))

case "$mode" in
roundtrip)
  start_listen roundtrip
  "$cli" send "$work/packets.csv" --to "127.0.0.1:$port" --speed 10 2>"$work/send.err" || fail "send failed"
  grep -q "sent $rows of $rows packets" "$work/send.err" || fail "send did not send $rows packets"
  wait_accepted roundtrip "$rows"
  kill -INT "$listen_pid"
  finish_listen roundtrip
  head -1 "$work/roundtrip.out" | grep -qx 'receive_ns,source,sensor_id,timestamp_ms,w,x,y,z' || fail "bad CSV header"
  got=$(($(wc -l <"$work/roundtrip.out") - 1))
  [ "$got" -eq "$rows" ] || fail "received $got of $rows packets"
  grep -q "accepted $rows\|$rows accepted" "$work/roundtrip.err" || fail "summary does not count $rows accepted"
  # Per sensor, the received rows are the sent rows in the same order; floats within float rounding.
  awk -F, 'NR == FNR { if (FNR > 1) { want[$1, n[$1]++] = $0 }; next }
           FNR == 1 { next }
           { s = $3; k = m[s]++; split(want[s, k], w, ",")
             if ($2 != "127.0.0.1" || w[2] != $4) { print "row " FNR ": " $0 " vs " want[s, k]; bad = 1; exit }
             for (i = 3; i <= 6; ++i) { d = w[i] - $(i + 2); if (d < 0) d = -d
               if (d > 1e-7) { print "row " FNR ": component " i " " $(i + 2) " vs " w[i]; bad = 1; exit } }
             if ($1 < last[s]) { print "row " FNR ": receive time went back"; bad = 1; exit }
             last[s] = $1 }
           END { exit bad }' "$work/packets.csv" "$work/roundtrip.out" || fail "received rows differ from sent rows"
  grep -q "127.0.0.1-0: .*lost 0 " "$work/roundtrip.err" || fail "no per-sensor report with zero loss"
  grep -q "receive time: " "$work/roundtrip.err" || fail "log does not name the receive clock"
  ;;
signals)
  for signal in TERM INT; do
    start_listen "sig$signal"
    kill -"$signal" "$listen_pid"
    finish_listen "sig$signal"
  done
  start_listen duration --duration-s 0.3
  finish_listen duration
  [ "$(cat "$work/duration.out")" = "receive_ns,source,sensor_id,timestamp_ms,w,x,y,z" ] || fail "idle listen printed rows"
  ;;
malformed)
  expect_rc2() {
    local pattern=$1 rc=0
    shift
    "$cli" "$@" >"$work/bad.out" 2>"$work/bad.err" || rc=$?
    [ "$rc" -eq 2 ] || fail "expected exit 2 from '$*', got $rc"
    grep -q -- "$pattern" "$work/bad.err" || fail "stderr of '$*' lacks '$pattern': $(cat "$work/bad.err")"
    [ "$(wc -l <"$work/bad.err")" -eq 1 ] || fail "expected one line on stderr"
  }
  printf 'sensor_id,timestamp_ms,w,x,y\n0,0,1,0,0\n' >"$work/header.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n0,0,1,0,0,0\n0,20,1,abc,0,0\n' >"$work/number.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n4294967296,0,1,0,0,0\n' >"$work/range.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n0,1.5,1,0,0,0\n' >"$work/decimal.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n0,0,1,0,0\n' >"$work/columns.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n0,0,1e39,0,0,0\n' >"$work/float.csv"
  printf 'sensor_id,timestamp_ms,w,x,y,z\n0,0,1,0,0,0\n' >"$work/good.csv"
  expect_rc2 "header.csv:1: expected header 'sensor_id,timestamp_ms,w,x,y,z'" send "$work/header.csv" --to 127.0.0.1:9
  expect_rc2 "number.csv:3:4: not a number: 'abc'" send "$work/number.csv" --to 127.0.0.1:9
  expect_rc2 "range.csv:2:1: integer out of range" send "$work/range.csv" --to 127.0.0.1:9
  expect_rc2 "decimal.csv:2:2: not an integer" send "$work/decimal.csv" --to 127.0.0.1:9
  expect_rc2 "columns.csv:2: expected 6 columns, got 5" send "$work/columns.csv" --to 127.0.0.1:9
  expect_rc2 "float.csv:2:3: outside the float range" send "$work/float.csv" --to 127.0.0.1:9
  expect_rc2 "missing.csv: cannot open file" send "$work/missing.csv" --to 127.0.0.1:9
  expect_rc2 "--to: expected IPv4ADDR:PORT" send "$work/good.csv" --to localhost:5040
  expect_rc2 "--speed: must be a positive number" send "$work/good.csv" --to 127.0.0.1:9 --speed 0
  expect_rc2 "not an IPv4 address: '127.0.0'" listen --bind 127.0.0 --port 0 --duration-s 0.1
  ;;
replay)
  # What `receive` records (watches only: no Kinect, no bone assignment) replays into orientations.
  # One more packet of sensor 0, off the unit sphere (norm 2): accepted by the receiver (flagged
  # off_unit) but not recorded, since the session log reader refuses it: receive never writes a file
  # its own reader refuses.
  cp "$work/packets.csv" "$work/packets_off_unit.csv"
  last_ms=$(awk -F, '$1 == 0 { t = $2 } END { print t }' "$work/packets.csv")
  echo "0,$((last_ms + 20)),2,0,0,0" >>"$work/packets_off_unit.csv"
  COMMAND=receive start_listen receive -o "$work/session.xdf"
  "$cli" send "$work/packets_off_unit.csv" --to "127.0.0.1:$port" --speed 10 2>"$work/send.err" || fail "send failed"
  wait_accepted receive "$((rows + 1))"
  kill -INT "$listen_pid"
  wait "$listen_pid" || fail "receive exited with $?"
  listen_pid=
  grep -q '^presentpostures: 1 packets not recorded: quaternion norm not within 0.001 of 1$' "$work/receive.err" ||
    fail "receive did not report the packet it did not record"
  "$cli" replay "$work/session.xdf" --out "$work/replay" >"$work/replay.out" 2>"$work/replay.err" ||
    fail "replay of the received log failed: $(cat "$work/replay.err")"
  grep -q "watch-only session: 2 watches" "$work/replay.out" || fail "replay did not report a watch-only session"
  grep -q '"watch_only": true' "$work/replay/report.json" || fail "report.json lacks watch_only"
  for sensor in 0 1; do
    file="$work/replay/orientation_127.0.0.1-$sensor.csv"
    [ "$(head -1 "$file")" = "t_ms,w,x,y,z" ] || fail "bad header in $file"
    # Unit quaternions on the grid inside the samples (sent at 10x: 0.5 s of receive time, ~50 frames).
    awk -F, 'NR > 1 && $2 != "nan" { n++; q = $2 * $2 + $3 * $3 + $4 * $4 + $5 * $5
               if (q < 0.999999 || q > 1.000001) { print "not unit at line " NR; exit 1 } }
             END { if (n < 40) { print "only " n " frames"; exit 1 } }' "$file" || fail "orientations in $file"
  done
  ls "$work/replay"/trace_*.csv >/dev/null 2>&1 && fail "a watch-only replay wrote traces"
  ;;
many_sensors)
  # 300 distinct sensors from one loopback sender, 3 packets each, sensor after sensor (so each is
  # admitted by the default run of 3 plausible packets, 4 ms apart at --speed 10): the once-a-second
  # report stays within its documented bound, a header line, at most 16 sensor lines and one line
  # "... and N more sensors" (docs/robustness.md), whatever the number of sensors.
  awk 'BEGIN { print "sensor_id,timestamp_ms,w,x,y,z"
               for (s = 0; s < 300; ++s) for (k = 0; k < 3; ++k) print s "," 20 * k ",1,0,0,0" }' >"$work/many.csv"
  start_listen many --max-sensors 400
  "$cli" send "$work/many.csv" --to "127.0.0.1:$port" --speed 10 2>"$work/send.err" || fail "send failed"
  wait_accepted many 900
  kill -INT "$listen_pid"
  finish_listen many
  [ "$(($(wc -l <"$work/many.out") - 1))" -eq 900 ] || fail "listen printed $(wc -l <"$work/many.out") lines, not 1 + 900"
  # Per report: the lines indented under its header line.
  read -r reports worst last < <(awk '/^\[[0-9.]+ s\] / { if (n > worst) worst = n; n = 0; open = 1; ++reports; next }
      open && /^  / { ++n; next }
      { if (n > worst) worst = n; if (open) last = n; n = 0; open = 0 }
      END { if (n > worst) worst = n; if (open) last = n; print reports + 0, worst + 0, last + 0 }' "$work/many.err")
  [ "$reports" -ge 1 ] || fail "no periodic report"
  [ "$worst" -le 17 ] || fail "a report has $worst sensor lines (bound: 16 and one '... and N more')"
  [ "$last" -eq 17 ] || fail "the last report has $last sensor lines, expected the full 17"
  grep -q '^\[[0-9.]* s\] 300 sensors, 900 packets' "$work/many.err" || fail "the report does not count 300 sensors"
  grep -q '^  \.\.\. and 284 more sensors$' "$work/many.err" || fail "no '... and 284 more sensors' line"
  longest=$(awk '/^\[[0-9.]+ s\] |^  / { if (length($0) > m) m = length($0) } END { print m + 0 }' "$work/many.err")
  [ "$longest" -le 200 ] || fail "a report line of $longest bytes"
  ;;
*)
  echo "usage: send_listen.sh CLI ANDROID_CSV roundtrip|signals|malformed|replay|many_sensors" >&2
  exit 2
  ;;
esac
echo "ok: $mode"
