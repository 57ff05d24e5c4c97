#!/usr/bin/env bash
# Regression tests of issue 22 (hostile and careless input) on the real program:
#   hostile.sh CLI DATA_DIR BUNDLED_SESSION MUTATE_HELPER GROUP
# GROUP: files (decoded values in CSV, Kinect and BVH files), options (command-line numbers),
# outputs (never clobber, atomic outputs, write errors), sessions (mutated session logs).
# DATA_DIR is tests/data (adversarial/ holds the campaign's files, see tests/data/README.md).
# Malformed input must exit 2 with exactly one line on stderr naming the position, and leave no output.
set -euo pipefail
cli=$1
data=$2
bundled=$3
mutate=$4
group=$5
adv=$data/adversarial
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
failures=0
fail() {
  echo "FAIL: $*" >&2
  failures=$((failures + 1))
}

# expect RC STDERR_REGEX ARGS...: exit status RC; for RC 2 exactly one stderr line matching the regex
# and nothing on stdout.
expect() {
  local want=$1 pattern=$2 rc=0
  shift 2
  "$cli" "$@" >"$work/out" 2>"$work/err" || rc=$?
  if [ "$rc" -ne "$want" ]; then
    fail "'$*': exit $rc, expected $want; stderr: $(head -c 400 "$work/err")"
    return
  fi
  if [ -n "$pattern" ] && ! grep -Eq -- "$pattern" "$work/err"; then
    fail "'$*': stderr lacks /$pattern/: $(head -c 400 "$work/err")"
    return
  fi
  if [ "$want" -eq 2 ]; then
    [ "$(wc -l <"$work/err")" -eq 1 ] || fail "'$*': expected one line on stderr, got $(wc -l <"$work/err")"
    [ ! -s "$work/out" ] || fail "'$*': expected nothing on stdout"
  fi
  echo "ok: $*"
}

case "$group" in
files)
  # 1. A joint at x = 1e200 m: refused at its line and field (was SIGABRT in skeleton.hpp).
  expect 2 'keraal_1e200.txt:1:8: SpineMid.x: position 1e\+200 m is not finite or beyond \+-1e6 m' \
    kinect "$adv/keraal_1e200.txt" --format keraal
  # 8. A distance of 1e200 was reported as 1.34e154: the position is refused.
  expect 2 'big200.csv:2:1: column 1: position 1e\+200 m' metrics "$adv/big200.csv" --truth "$adv/origin.csv"
  # 8. sync: int64 offset overflow reported an offset of -2e-06 ms: the times are refused.
  expect 2 's_ovf.csv:2:1: time 9223372036854.775807 ms is beyond' sync "$adv/s_ovf.csv"
  expect 2 'span.csv:3:1: time 9000000000000 ms is beyond' resample "$adv/span.csv" --frame-ms 10
  expect 2 'max2.csv:2:1: time' resample "$adv/max2.csv" --frame-ms 10
  # 7. resample --frame-ms 0.000001 over 10 ms: 1e7 frames, capped.
  expect 2 'output frames: 10000001 is more than the limit of 2000000' \
    resample "$adv/good.csv" --frame-ms 0.000001
  # 7. BVH with CHANNELS 0 and Frames: 10000000: refused (was 1e7 empty frames of work).
  expect 2 'chan0_frames_1e7.bvh:[0-9]+:[0-9]+ \(byte [0-9]+\): Frames: 10000000 but the hierarchy has no channels' \
    simulate --seed 1 --motion "$adv/chan0_frames_1e7.bvh" -o "$work/s.xdf" --truth "$work/s.csv"
  [ ! -e "$work/s.xdf" ] && [ ! -e "$work/s.csv" ] || fail "simulate left outputs after refusing its motion"
  # 6. 40,000 identical points: each measure 0 (the index holds each distinct point once).
  expect 0 '' metrics "$adv/dups_40k.csv" --truth "$adv/dups_40k.csv"
  grep -q '"max": 0' "$work/out" || fail "metrics of identical point sets is not 0"
  # Low: a UTF-8 byte order mark before the header is not part of it.
  expect 0 '' resample "$adv/bom.csv" --frame-ms 1
  [ "$(head -1 "$work/out")" = "t_ms,w,x,y,z" ] || fail "resample of bom.csv"
  # Low: an error quotes at most 80 bytes of a field, control bytes escaped.
  { printf 'x,y\n'; head -c 100000 /dev/zero | tr '\0' '7'; printf 'z,1\n'; } >"$work/long.csv"
  expect 2 "long.csv:2:1: not a number: '7{80}\\.\\.\\. \\(100001 bytes\\)'" metrics "$work/long.csv" --truth "$adv/origin.csv"
  [ "$(wc -c <"$work/err")" -lt 300 ] || fail "error line for a 100 kB field is $(wc -c <"$work/err") bytes"
  printf 'x,y\n1\001\033,2\n' >"$work/control.csv"
  expect 2 "control.csv:2:1: not a number: '1\\\\x01\\\\x1B'" metrics "$work/control.csv" --truth "$adv/origin.csv"
  # Low: a tiny quaternion is not "zero".
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,1e-320,0,0,0\n' >"$work/tiny.csv"
  expect 2 "tiny.csv:3: quaternion \\(1e-320,0,0,0\\) is too small or too large to normalise" \
    resample "$work/tiny.csv" --frame-ms 5
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,0,0,0,0\n' >"$work/zero.csv"
  expect 2 "zero.csv:3: zero quaternion" resample "$work/zero.csv" --frame-ms 5
  # Watch quaternions are rotations within 1e-3 of unit (float data), checked where they enter:
  # a norm of 1.002 was normalised silently; 1.0009 (5-digit text, float rounding) is accepted.
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,1.002,0,0,0\n' >"$work/norm.csv"
  expect 2 "norm.csv:3:2: quaternion \\(1.002,0,0,0\\): quaternion norm 1.002 is not within 0.001 of 1" \
    resample "$work/norm.csv" --frame-ms 5
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,1.0009,0,0,0\n' >"$work/near.csv"
  expect 0 '' resample "$work/near.csv" --frame-ms 5
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,0.5,0,0,1e300\n' >"$work/huge.csv"
  expect 2 "huge.csv:3:2: quaternion \\(0.5,0,0,1e300\\): quaternion norm 1e\\+300 is not within 0.001 of 1" \
    resample "$work/huge.csv" --frame-ms 5
  # calibrate: the same check (NaN rows are still skipped and counted, as documented).
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,nan,nan,nan,nan\n20,0,2,0,0\n' >"$work/cal_norm.csv"
  expect 2 "cal_norm.csv:4:2: quaternion \\(0,2,0,0\\): quaternion norm 2 is not within 0.001 of 1" \
    calibrate "$work/cal_norm.csv" --align-ms 0,20 --pose-ms 0,20
  printf 'q0,t_ms,qx,qy,qz\n1,0,0,0,0\n1,10,0,0,0\n0.5,20,0.5,0.5,0.6\n' >"$work/cal_columns.csv"
  expect 2 "cal_columns.csv:4:1: quaternion \\(0.5,0.5,0.5,0.6\\): quaternion norm 1.05[0-9]+ is not within 0.001" \
    calibrate "$work/cal_columns.csv" --quaternion-columns q0,qx,qy,qz --align-ms 0,20 --pose-ms 0,20
  ;;
options)
  # CLI11's Range and PositiveNumber let NaN through: every floating option is checked finite.
  expect 2 '--rate-hz' kinect "$data/keraal_G3_kinect_ELK_P1T1.txt" --format keraal --rate-hz nan
  expect 2 '--duration-s' simulate --seed 1 --duration-s 1e10 -o "$work/a.xdf" --truth "$work/a.csv"
  expect 2 '--duration-s' simulate --seed 1 --duration-s nan -o "$work/a.xdf" --truth "$work/a.csv"
  expect 2 '--pen-speed' simulate --seed 1 --pen-speed nan -o "$work/a.xdf" --truth "$work/a.csv"
  expect 2 '--seed' simulate --seed -1 -o "$work/a.xdf" --truth "$work/a.csv"
  expect 2 '--seed' simulate --seed 1e23 -o "$work/a.xdf" --truth "$work/a.csv"
  expect 2 '--gap-ms' info "$bundled" --gap-ms nan
  expect 2 '--size-m' pattern --shape circle --size-m nan
  expect 2 '--frame-ms' replay "$bundled" --frame-ms nan --out "$work/r"
  expect 2 '--frame-ms' replay "$bundled" --frame-ms 0.001 --out "$work/r"
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n' >"$work/cal.csv"
  expect 2 '--max-spread-deg' calibrate "$work/cal.csv" --max-spread-deg nan
  # 8. listen --duration-s 9.3e9 overflowed and stopped at once: refused.
  expect 2 '--duration-s' listen --bind 127.0.0.1 --port 0 --duration-s 9.3e9
  # 10. receive --max-sensors 100000 wrote files info called corrupt (more than 4096 streams).
  expect 2 '--max-sensors' receive --bind 127.0.0.1 --port 0 --max-sensors 100000 -o "$work/r.xdf"
  [ ! -e "$work/r.xdf" ] || fail "receive --max-sensors 100000 created its output"
  expect 0 '' simulate --seed 18446744073709551615 --duration-s 1 -o "$work/a.xdf" --truth "$work/a.csv"
  ;;
outputs)
  good=$data/adversarial/good.csv
  # 3. A symlink output is written through (its target replaced atomically), the link kept.
  echo old >"$work/target.csv"
  ln -s target.csv "$work/link.csv"
  expect 0 '' resample "$good" --frame-ms 5 -o "$work/link.csv"
  [ -L "$work/link.csv" ] || fail "resample -o replaced the symlink"
  grep -q '^5,1,0,0,0$' "$work/target.csv" || fail "resample -o did not write through the symlink"
  # 3. A FIFO output is written through, never replaced.
  mkfifo "$work/fifo"
  cat "$work/fifo" >"$work/from_fifo" &
  reader=$!
  expect 0 '' resample "$good" --frame-ms 5 -o "$work/fifo"
  wait "$reader"
  [ -p "$work/fifo" ] || fail "resample -o replaced the FIFO"
  grep -q '^10,1,0,0,0$' "$work/from_fifo" || fail "nothing came through the FIFO"
  # A directory output is refused; an output naming the input is refused.
  mkdir "$work/dir"
  expect 2 'is a directory' resample "$good" --frame-ms 5 -o "$work/dir"
  cp "$good" "$work/input.csv"
  expect 2 '-o .*names an input' resample "$work/input.csv" --frame-ms 5 -o "$work/input.csv"
  cmp -s "$good" "$work/input.csv" || fail "resample -o INPUT changed its input"
  expect 2 'names an input' simulate --seed 1 --duration-s 1 -o "$work/same" --truth "$work/same"
  [ ! -e "$work/same" ] || fail "simulate -o X --truth X wrote X"
  cp "$data/keraal_G3_kinect_ELK_P1T1.txt" "$work/k.txt"
  expect 2 'names an input' kinect "$work/k.txt" --format keraal --trace WristRight -o "$work/k.txt"
  cmp -s "$data/keraal_G3_kinect_ELK_P1T1.txt" "$work/k.txt" || fail "kinect -o INPUT changed its input"
  # A failed run leaves no partial output and keeps the old file.
  echo keep >"$work/kept.csv"
  printf 't_ms,w,x,y,z\n0,1,0,0,0\n10,abc,0,0,0\n' >"$work/bad.csv"
  expect 2 'bad.csv:3:2' resample "$work/bad.csv" --frame-ms 5 -o "$work/kept.csv"
  [ "$(cat "$work/kept.csv")" = keep ] || fail "a failed resample changed its output"
  ls -a "$work" | grep -q '^\.presentpostures-' && fail "a temporary file was left behind"
  # 9. stdout on /dev/full: a write error is exit 1, never 0.
  if [ -w /dev/full ]; then
    printf 'receive_ms,timestamp_ms\n10,0\n20,10\n' >"$work/sync.csv"
    for args in "resample $good --frame-ms 5" "metrics $adv/origin.csv --truth $adv/origin.csv" \
      "sync $work/sync.csv" "info $bundled" "kinect $data/keraal_G3_kinect_ELK_P1T1.txt --format keraal" \
      "pattern --shape circle --size-m 0.5"; do
      rc=0
      # shellcheck disable=SC2086
      "$cli" $args >/dev/full 2>"$work/err" || rc=$?
      [ "$rc" -eq 1 ] || fail "'$args' >/dev/full: exit $rc, expected 1"
      grep -q 'writing to standard output failed' "$work/err" || fail "'$args' >/dev/full: $(cat "$work/err")"
      echo "ok: $args >/dev/full"
    done
  fi
  # A closed stdout too.
  rc=0
  "$cli" pattern --shape circle --size-m 0.5 >&- 2>/dev/null || rc=$?
  [ "$rc" -eq 1 ] || fail "pattern with stdout closed: exit $rc, expected 1"
  # Low: replay --out FILE exits 2 with one line, not a raw filesystem error.
  echo x >"$work/file"
  expect 2 '--out .*file exists and is not a directory' replay "$bundled" --out "$work/file"
  expect 1 'cannot create the directory' replay "$bundled" --out "$work/file/sub"
  [ ! -s "$work/out" ] || fail "replay --out FILE/sub printed: $(head -c 200 "$work/out")"
  # replay prints Table I only once its outputs are committed: report.json cannot be written (a
  # directory is in its place), which fails the run after the table is computed: no Table I, no file.
  mkdir -p "$work/blocked/report.json"
  rc=0
  "$cli" replay "$bundled" --setup K --out "$work/blocked" >"$work/out" 2>"$work/err" || rc=$?
  [ "$rc" -eq 2 ] || fail "replay with report.json blocked: exit $rc, expected 2"
  grep -q 'report.json is a directory, not an output file' "$work/err" || fail "replay blocked: $(tail -2 "$work/err")"
  [ ! -s "$work/out" ] || fail "a failed replay printed: $(head -c 300 "$work/out")"
  [ "$(ls -A "$work/blocked")" = report.json ] || fail "a failed replay left files: $(ls -A "$work/blocked")"
  echo "ok: replay with report.json blocked prints nothing"
  # receive writes its log as packets arrive (not staged: a recording must survive SIGKILL), so its
  # output is checked as a stream: a directory is refused, a symlink, device or FIFO written through
  # and never replaced.
  mkdir "$work/log_dir"
  expect 2 '-o .*log_dir is a directory, not an output file' receive --bind 127.0.0.1 --port 0 -o "$work/log_dir"
  [ -z "$(ls -A "$work/log_dir")" ] || fail "receive -o DIR wrote into it"
  ln -s log_target.xdf "$work/log_link.xdf"
  expect 0 '' receive --bind 127.0.0.1 --port 0 --duration-s 0.2 -o "$work/log_link.xdf"
  [ -L "$work/log_link.xdf" ] || fail "receive -o replaced the symlink"
  [ "$(head -c 4 "$work/log_target.xdf")" = "XDF:" ] || fail "receive -o did not write through the symlink"
  expect 0 '' receive --bind 127.0.0.1 --port 0 --duration-s 0.2 -o /dev/null
  [ -c /dev/null ] || fail "receive -o /dev/null replaced the device"
  mkfifo "$work/log_fifo"
  cat "$work/log_fifo" >"$work/from_log_fifo" &
  reader=$!
  expect 0 '' receive --bind 127.0.0.1 --port 0 --duration-s 0.2 -o "$work/log_fifo"
  wait "$reader"
  [ -p "$work/log_fifo" ] || fail "receive -o replaced the FIFO"
  "$cli" info "$work/from_log_fifo" >"$work/info.out" 2>&1 || fail "the log through the FIFO: $(cat "$work/info.out")"
  ;;
sessions)
  # 2. Two watch samples 1e5 s apart: 1e7 frames refused before any is made (was 2.9 GB, bad_alloc).
  expect 2 'two_samples_1e5.xdf: frames the samples. time span needs: [0-9]+ is more than the limit of 2000000' \
    replay "$adv/two_samples_1e5.xdf" --out "$work/two"
  [ -z "$(ls -A "$work/two" 2>/dev/null)" ] || fail "replay left outputs in $work/two"
  run_mutated() {  # MUTATION RC STDERR_REGEX
    local mutation=$1 rc=$2 pattern=$3
    "$mutate" "$bundled" "$work/$mutation.xdf" "$mutation" || { fail "mutate $mutation"; return; }
    expect "$rc" "$pattern" replay "$work/$mutation.xdf" --setup K --out "$work/out_$mutation"
    if [ "$rc" -eq 2 ] && [ -n "$(ls -A "$work/out_$mutation" 2>/dev/null)" ]; then
      fail "replay of $mutation left outputs: $(ls -A "$work/out_$mutation")"
    fi
  }
  # 1. Kinect positions of 1e308 or NaN in every frame (was SIGABRT in skeleton.hpp): refused at the chunk.
  run_mutated kinect_1e308 2 'kinect_1e308.xdf \(byte [0-9]+\): Kinect sample 0 of the chunk, SpineBase: position 1e\+308 m'
  run_mutated kinect_nan 2 'kinect_nan.xdf \(byte [0-9]+\): Kinect sample 0 of the chunk, SpineBase: position nan m'
  # 2. One Kinect sample 1e5 s later (one flipped exponent bit): refused by the frame cap.
  run_mutated kinect_late 2 'frames the samples. time span needs'
  # 1. A board at 1e308 m (was SIGABRT in metrics.hpp).
  run_mutated board_1e308 2 "event [0-9]+, field 'world_p_board': coordinate: position 1e\\+308 m"
  # 7. An event frame_ms of 0.001 (1e8 frames a second of session).
  run_mutated frame_ms_tiny 2 "event 1, field 'frame_ms': frame_ms: frame period 0.001 ms is not within"
  # 4. JSON fields of the wrong type: exit 2 naming the event and the field (was exit 1, nlohmann's text).
  for field in event dominant id pattern role; do
    run_mutated "number:$field" 2 "event [0-9]+ \\(at [-0-9.e]+ s\\), field '$field': not a string"
  done
  run_mutated string:world_p_board 2 "field 'world_p_board': not an array of 3 numbers"
  # 4. Invalid UTF-8 in an event and in a stream header's XML.
  run_mutated event_utf8 2 'event_utf8.xdf \(byte [0-9]+\): event [0-9]+ of the chunk: invalid UTF-8 at byte 24'
  run_mutated source_utf8 2 'source_utf8.xdf \(byte [0-9]+\): XML is not valid UTF-8'
  # A watch sample whose quaternion norm is 1.002 (not a rotation within 1e-3, float data): refused at
  # the chunk and the sample, naming the stream (was normalised silently).
  run_mutated watch_norm 2 'watch_norm.xdf \(byte [0-9]+\): watch sample [0-9]+ of the chunk \(192\.168\.0\.10[0-9]-[0-9]+\): quaternion norm 1\.00[12][0-9]* is not within 0\.001 of 1'
  # 5. A simulation truth without the offsets: no check for them, no undefined behaviour.
  run_mutated truth_partial 0 ''
  grep -q '"skew_ppm"' "$work/out_truth_partial/report.json" || fail "truth_partial: no clock check"
  grep -q 'bone_offset_error_deg' "$work/out_truth_partial/report.json" && fail "truth_partial: invented an offset check"
  # 8. Joints never Tracked: no Table I (was a plausible table from guessed positions).
  run_mutated untracked 0 ''
  grep -q '^Table I: not computed: the session.s Kinect body has no tracked joint' "$work/out" ||
    fail "untracked session: $(head -3 "$work/out")"
  grep -q '"table1": null' "$work/out_untracked/report.json" || fail "untracked: report.json has a table1"
  # Issue 20: a board of six shapes, two of its own: Table I for each by its id; own_square (the large
  # rectangle under another id, the same windows) gives the large rectangle's numbers.
  run_mutated own_shapes 0 ''
  rect=$(grep -E '^K +rectangle ' "$work/out" | awk '{print $3, $4, $5, $6, $7}')
  own=$(grep -E '^K +own_square ' "$work/out" | awk '{print $3, $4, $5, $6, $7}')
  [ -n "$rect" ] && [ "$rect" = "$own" ] || fail "own_shapes: rectangle '$rect', own_square '$own': $(head -8 "$work/out")"
  grep -Eq "^K +poster_ring +no trace points in the shape's windows" "$work/out" ||
    fail "own_shapes: no poster_ring row: $(head -8 "$work/out")"
  grep -q '"own_square"' "$work/out_own_shapes/report.json" || fail "own_shapes: report.json table1_shapes lacks own_square"
  ;;
*)
  echo "usage: hostile.sh CLI DATA_DIR BUNDLED_SESSION MUTATE_HELPER files|options|outputs|sessions" >&2
  exit 2
  ;;
esac
[ "$failures" -eq 0 ] || {
  echo "$failures failures" >&2
  exit 1
}
echo "ok: $group"
