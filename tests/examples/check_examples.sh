#!/usr/bin/env bash
# Runs one example program (examples/*.cpp) on bundled data and checks that its
# output makes sense. Run from the source directory (ctest does):
#   check_examples.sh replay_table|calibrate_watch|resample_imu|live_watch PROGRAM CLI
set -euo pipefail
name=$1
program=$2
cli=$3
work=$(mktemp -d)
live_pid=
cleanup() {
  if [ -n "$live_pid" ]; then kill -KILL "$live_pid" 2>/dev/null || true; fi
  rm -rf "$work"
}
trap cleanup EXIT
fail() {
  echo "FAIL ($name): $*" >&2
  for f in "$work"/*; do [ -f "$f" ] && { echo "--- $f" >&2; tail -20 "$f" >&2; }; done
  exit 1
}

case "$name" in
replay_table)
  "$program" examples/data/session_setting2.xdf >"$work/out" 2>"$work/err" || fail "exit $?"
  cat "$work/out"
  # Every setup has a row per shape with finite numbers below 20 cm and enough points, and,
  # as in the paper (Table I, setting 2), K W A traces the large shapes better than K.
  awk '$1 ~ /^(K|KW|KWA|fused)$/ && $2 ~ /^(large|small)_/ {
         rows++; gsub(/[()]/, "")
         if (NF != 7 || $3 + 0 <= 0 || $3 + 0 > 20 || $5 + 0 <= 0 || $5 + 0 > 20 || $7 + 0 < 100) bad = bad "\n" $0
         if ($2 ~ /^large_/) fit[$1] += $3 }
       END { if (rows != 16) { print "expected 16 rows, got " rows; exit 1 }
             if (bad != "") { print "implausible rows:" bad; exit 1 }
             if (!(fit["KWA"] < fit["K"])) { print "KWA does not beat K on the large shapes"; exit 1 } }' \
    "$work/out" || fail "Table I"
  grep -q '^examples/data/session_setting2.xdf: [0-9]* frames' "$work/out" || fail "no frame count"
  ;;
calibrate_watch)
  "$program" examples/data/session_setting2.xdf >"$work/out" 2>"$work/err" || fail "exit $?"
  cat "$work/out"
  grep -q '^calibrated 2 of 2 watches$' "$work/out" || fail "not both watches calibrated"
  # The simulated user holds the poses with 1.5-3 degree errors: the bone offsets within 12 degrees
  # of the truth (docs/simulator.md), windows of many samples that did not move.
  awk '/bone offset error/ { n++; if ($(NF - 1) + 0 > 12) { print "error " $(NF - 1) " deg"; exit 1 } }
       /alignment [0-9]+ samples/ { split($0, a, "alignment "); split(a[2], s, " "); if (s[1] + 0 < 20) { print "few samples"; exit 1 } }
       END { if (n != 2) { print "expected 2 truth comparisons, got " n; exit 1 } }' "$work/out" ||
    fail "calibration quality"
  ;;
resample_imu)
  "$program" tests/data/broad_07_fast_rotation_B.csv >"$work/out" 2>"$work/err" || fail "exit $?"
  cat "$work/out"
  # 52518 samples at 3.5 ms; slerp of a ~30 Hz stream of fast rotation: mean well under a degree
  # (docs/clocks-resampling.md measured mean 0.52, p95 2.10 degrees with another thinning).
  grep -q '52518 samples; kept 5[0-9][0-9][0-9] as a ~30 Hz stream' "$work/out" || fail "sample counts"
  awk '/^error/ { found = 1; if (!($4 + 0 > 0.1 && $4 + 0 < 1.5 && $8 + 0 < 5)) { print "mean " $4 " p95 " $8; exit 1 } }
       /frames on the 3.5 ms grid/ { if ($1 + 0 < 50000 || $8 + 0 < 45000) { print "too few frames"; exit 1 } }
       END { if (!found) exit 1 }' "$work/out" || fail "resampling error"
  ;;
live_watch)
  # Two sensors carry the real Android recording (52 Hz), sent at 10x over loopback.
  awk -F, 'NR == 1 { print "sensor_id,timestamp_ms,w,x,y,z"; next }
           { if (t0 == "") t0 = $2; for (s = 0; s < 2; ++s) print s "," ($2 - t0) "," $4 "," $5 "," $6 "," $7 }' \
    tests/data/android_rotvec_digit0.csv >"$work/packets.csv"
  rows=$(($(wc -l <"$work/packets.csv") - 1))
  "$program" --bind 127.0.0.1 --port 0 --duration-s 120 --packets "$rows" --sensors 2 >"$work/out" 2>"$work/err" &
  live_pid=$!
  port=
  for _ in $(seq 300); do
    port=$(sed -n 's/^live_watch: listening on 127\.0\.0\.1:\([0-9][0-9]*\)$/\1/p' "$work/err")
    [ -n "$port" ] && break
    sleep 0.1
  done
  [ -n "$port" ] || fail "live_watch did not print its port"
  "$cli" send "$work/packets.csv" --to "127.0.0.1:$port" --speed 10 2>"$work/send.err" || fail "send failed"
  rc=0
  wait "$live_pid" || rc=$?
  live_pid=
  [ "$rc" -eq 0 ] || fail "live_watch exited with $rc"
  cat "$work/err"
  grep -q "accepted $rows\b\|$rows accepted" "$work/err" || fail "not all $rows packets accepted"
  [ "$(head -1 "$work/out")" = "t_ms,channel,w,x,y,z" ] || fail "bad header"
  # Frames 10 ms apart, both channels per frame, unit quaternions wherever a value is given;
  # 0.5 s of receive time at 10x gives about 50 frames.
  awk -F, 'NR == 1 { next }
           { if ($2 == 0) { if (n > 0 && ($1 - last < 9.999 || $1 - last > 10.001)) { print "step " $1 - last; exit 1 }
                            last = $1; n++ }
             if ($3 != "nan") { v++; q = $3 * $3 + $4 * $4 + $5 * $5 + $6 * $6
                                if (q < 0.99999 || q > 1.00001) { print "not unit at line " NR; exit 1 } } }
           END { if (n < 30 || v < 40) { print n " frames, " v " values"; exit 1 } }' "$work/out" ||
    fail "frames"
  ;;
*)
  echo "usage: check_examples.sh replay_table|calibrate_watch|resample_imu|live_watch PROGRAM CLI" >&2
  exit 2
  ;;
esac
echo "ok: $name"
