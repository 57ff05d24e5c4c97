#!/usr/bin/env bash
# The live ink on loopback (127.0.0.1 only, kernel-chosen ports, own temp dir; docs/ink.md "Live"):
#   a simulated 30 s session (seed 21, setting 1) goes by `send` (the watches) and `send-kinect`
#   (the bodies) into `live --board SESSION --ink --record --out`. While it runs, python3's
#   xml.etree (an XML parser independent of the pugixml writer) parses DIR/ink.inkml and
#   DIR/ink.svg every 20 ms: each read must be a whole document (the files are replaced by
#   rename, never written in place), InkML traces with the channels X Y T, times rising, and
#   the stroke count never falls. Checks: the files exist from the start, strokes appear in them
#   while the senders still run, at the end their stroke count is live's own ("ink: N strokes"),
#   and `replay --ink --pen-offset-m 0.06` (live's offset) of the recording finds the same count
#   within a tolerance: replay.hpp is not the online pipeline (its trace differs from live's by
#   ~1 cm, docs/live-io.md), so a stroke end near a threshold can fall differently; bound:
#   |live - replay| <= 2 + 10 % of replay's (measured: docs/ink.md "Live").
#   live_ink.sh CLI PYTHON3
set -euo pipefail
cli=$1
python=$2
# shellcheck source=child_processes.sh
source "$(dirname "${BASH_SOURCE[0]}")/child_processes.sh"

"$cli" simulate --seed 21 --setting 1 --duration-s 30 -o "$work/session.xdf" --truth "$work/truth.csv" \
  >"$work/simulate.out" 2>"$work/simulate.err" || fail "simulate failed"

"$cli" live --bind 127.0.0.1 --watch-port 0 --kinect-port 0 --board "$work/session.xdf" --ink --pen-offset-m 0.06 \
  --record "$work/live.xdf" --out "$work/live" --countdown-s 1 --pose-s 1 2>"$work/live.err" &
live_pid=$!
pids+=("$live_pid")
watch_port= kinect_port=
for _ in $(seq 600); do
  watch_port=$(sed -n 's/.*udp receiver on 127\.0\.0\.1:\([0-9][0-9]*\).*/\1/p' "$work/live.err")
  kinect_port=$(sed -n 's/.*KinectV2-OSC receiver on 127\.0\.0\.1:\([0-9][0-9]*\).*/\1/p' "$work/live.err")
  # The files are written (no strokes yet) before live announces them.
  [ -n "$watch_port" ] && [ -n "$kinect_port" ] && grep -q "^presentpostures: ink to " "$work/live.err" && break
  kill -0 "$live_pid" 2>/dev/null || fail "live exited early"
  sleep 0.1
done
[ -n "$watch_port" ] && [ -n "$kinect_port" ] || fail "live did not report its ports"
grep -q "^presentpostures: ink to $work/live/ink.inkml" "$work/live.err" || fail "live did not announce the ink"
[ -f "$work/live/ink.inkml" ] && [ -f "$work/live/ink.svg" ] || fail "no ink files before the first stroke"

# The reader: parses both files every 20 ms until $work/stop exists; one line per change of the
# stroke count ("t_s strokes"); exits 1 on a file that does not parse or is not the ink expected.
cat >"$work/reader.py" <<'EOF'
import os, sys, time
import xml.etree.ElementTree as ET
directory, stop = sys.argv[1], sys.argv[2]
ns = {"i": "http://www.w3.org/2003/InkML", "s": "http://www.w3.org/2000/svg"}

def inkml_strokes(path):
    root = ET.parse(path).getroot()
    assert root.tag == "{http://www.w3.org/2003/InkML}ink", root.tag
    channels = [c.get("name") for c in root.findall("i:definitions/i:context/i:traceFormat/i:channel", ns)]
    assert channels == ["X", "Y", "T"], channels
    traces = root.findall("i:trace", ns)
    for trace in traces:
        points = [p.split() for p in trace.text.split(",")]
        assert all(len(p) == 3 for p in points), "a point without 3 channels"
        times = [float(p[2]) for p in points]
        assert all(b > a for a, b in zip(times, times[1:])), "times not rising"
    return len(traces)

def svg_ok(path):
    root = ET.parse(path).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg", root.tag

reads, last, start = 0, -1, time.monotonic()
while True:
    done = os.path.exists(stop)
    try:
        n = inkml_strokes(os.path.join(directory, "ink.inkml"))
        svg_ok(os.path.join(directory, "ink.svg"))
    except Exception as e:
        print("read %d failed: %r" % (reads, e), flush=True)
        sys.exit(1)
    reads += 1
    if n < last:
        print("stroke count fell from %d to %d" % (last, n), flush=True)
        sys.exit(1)
    if n != last:
        print("%.2f %d" % (time.monotonic() - start, n), flush=True)
        last = n
    if done:
        print("reads %d" % reads, flush=True)
        sys.exit(0)
    time.sleep(0.02)
EOF
start_child "$python" "$work/reader.py" "$work/live" "$work/stop" >"$work/reader.txt" 2>"$work/reader.err"
reader_pid=$child_pid

start_child "$cli" send-kinect "$work/session.xdf" --format xdf --to "127.0.0.1:$kinect_port" 2>"$work/send_kinect.err"
kinect_pid=$child_pid
start_child "$cli" send "$work/session.xdf" --to "127.0.0.1:$watch_port" 2>"$work/send.err"
watch_pid=$child_pid
count_traces() {
  "$python" -c '
import sys, xml.etree.ElementTree as ET
print(len(ET.parse(sys.argv[1]).getroot().findall("{http://www.w3.org/2003/InkML}trace")))' "$1"
}
# Strokes in the files while the senders still run (the count read between two checks that both live).
mid=0
while kill -0 "$watch_pid" 2>/dev/null && kill -0 "$kinect_pid" 2>/dev/null; do
  n=$(count_traces "$work/live/ink.inkml") || fail "ink.inkml did not parse mid-run"
  kill -0 "$watch_pid" 2>/dev/null && kill -0 "$kinect_pid" 2>/dev/null && mid=$n
  sleep 1
done
wait "$watch_pid" || fail "send failed"
wait "$kinect_pid" || fail "send-kinect failed"
[ "$mid" -gt 0 ] || fail "no stroke in the ink files while the session ran: $(cat "$work/reader.txt")"
sleep 1
kill -INT "$live_pid"
wait "$live_pid" || fail "live exited with $?"
touch "$work/stop"
wait "$reader_pid" || fail "the reader: $(tail -3 "$work/reader.txt")"

live_count=$(sed -n 's/^  ink: \([0-9][0-9]*\) strokes$/\1/p' "$work/live.err" | tail -1)
[ -n "$live_count" ] || fail "live printed no ink count"
final=$(awk 'NF == 2 && $1 != "reads" { n = $2 } END { print n + 0 }' "$work/reader.txt")
[ "$final" -eq "$live_count" ] || fail "ink.inkml has $final strokes at the end, live says $live_count"
[ "$live_count" -ge 2 ] || fail "only $live_count live strokes"
[ "$mid" -le "$live_count" ] || fail "more strokes mid-run ($mid) than at the end"

"$cli" replay "$work/live.xdf" --ink --ink-setup fused --pen-offset-m 0.06 --out "$work/replay" >"$work/replay.out" 2>"$work/replay.err" ||
  fail "replay --ink of the live recording failed"
replay_count=$(count_traces "$work/replay/ink.inkml")
offset=$("$python" -c '
import json, sys
ink = json.load(open(sys.argv[1]))["ink"]
print("pen offset %.3f m (%s)" % (ink["pen_offset_m"], ink["pen_offset"]))' "$work/replay/report.json")
diff=$((live_count > replay_count ? live_count - replay_count : replay_count - live_count))
echo "live ink: $mid strokes in the files while the senders ran, $live_count at the end" \
  "($(sed -n 's/^reads //p' "$work/reader.txt") whole reads of both files);" \
  "replay --ink of the recording: $replay_count strokes, $offset"
[ $((10 * diff)) -le $((20 + replay_count)) ] || fail "live $live_count strokes, replay $replay_count"
echo "PASS"
