#!/usr/bin/env bash
# End to end on loopback (127.0.0.1 only, kernel-chosen ports, own temp dir):
#   `send` (the two watches) and `send-kinect` (the bodies) of the bundled
#   session into `live --record --vmc --out`, liblo's oscdump as the VMC
#   receiver. The wrist watch stream stops for 5 s and comes back (restarted:
#   its timestamps start over). Checks: live stops cleanly and reports once a
#   second; the VMC output never stops (largest gap between bundle times),
#   every bundle has the 19 bones with unit quaternions, and the decoded
#   right hand (forward kinematics over the local transforms, mirrored back)
#   is the live wrist trace of the same frame; the recording replays with
#   `replay`, whose trace is compared with the live one: replay.hpp is not yet
#   the online pipeline (three passes, final clock fit, the Kinect times through
#   its clock fit), so the traces are not equal; bounds over more than 1000
#   common frames: mean 2 cm, 99th percentile 3 cm, worst 10 cm (measured: mean
#   1.2 cm, worst 2.0 cm idle, 4.4 cm under load; docs/live-io.md).
#   live_loopback.sh CLI OSCDUMP SESSION.xdf
set -euo pipefail
cli=$1
oscdump=$2
session=$3
# shellcheck source=child_processes.sh
source "$(dirname "${BASH_SOURCE[0]}")/child_processes.sh"

# The UDP port a process has bound (from /proc: its socket inode in /proc/net/udp).
udp_port_of() {
  local pid=$1 link inode hex
  for fd in /proc/"$pid"/fd/*; do
    link=$(readlink "$fd" 2>/dev/null) || continue
    case "$link" in
    socket:\[*\])
      inode=${link#socket:[}
      inode=${inode%]}
      hex=$(awk -v i="$inode" '$10 == i { split($2, a, ":"); print a[2] }' /proc/net/udp)
      if [ -n "$hex" ]; then
        echo $((16#$hex))
        return 0
      fi
      ;;
    esac
  done
  return 1
}

# oscdump on a port the kernel chooses ("0"); bound (and so queuing) once /proc shows it.
start_child "$oscdump" -L 0 >"$work/vmc.txt" 2>"$work/oscdump.err"
oscdump_pid=$child_pid
vmc_port=
for _ in $(seq 600); do
  vmc_port=$(udp_port_of "$oscdump_pid") && break
  sleep 0.1
done
[ -n "$vmc_port" ] || fail "oscdump did not bind a port"

# live.err exists before live starts (live only appends to it): polling it never races the child's
# own redirection (sed on a missing file fails, and set -e ends the test).
: >"$work/live.err"
"$cli" live --bind 127.0.0.1 --watch-port 0 --kinect-port 0 --vmc "127.0.0.1:$vmc_port" --record "$work/live.xdf" \
  --out "$work/live" --countdown-s 1 --pose-s 1 2>>"$work/live.err" &
live_pid=$!
pids+=("$live_pid")
watch_port= kinect_port=
for _ in $(seq 600); do  # 60 s: generous on a loaded machine
  watch_port=$(sed -n 's/.*udp receiver on 127\.0\.0\.1:\([0-9][0-9]*\).*/\1/p' "$work/live.err")
  kinect_port=$(sed -n 's/.*KinectV2-OSC receiver on 127\.0\.0\.1:\([0-9][0-9]*\).*/\1/p' "$work/live.err")
  [ -n "$watch_port" ] && [ -n "$kinect_port" ] && break
  kill -0 "$live_pid" 2>/dev/null || fail "live exited before reporting its ports"
  sleep 0.1
done
[ -n "$watch_port" ] && [ -n "$kinect_port" ] || fail "live did not report its ports"

start_child "$cli" send-kinect "$session" --format xdf --to "127.0.0.1:$kinect_port" 2>"$work/send_kinect.err"
kinect_pid=$child_pid
start_child "$cli" send "$session" --to "127.0.0.1:$watch_port" 2>"$work/send1.err"
watch_pid=$child_pid
sleep 8
kill -TERM "$watch_pid"
wait "$watch_pid" || fail "send (watches) did not stop cleanly on SIGTERM"
grep -q "stopped by signal" "$work/send1.err" || fail "send did not report the signal"
sleep 5 # both watches silent; the Kinect goes on
start_child "$cli" send "$session" --to "127.0.0.1:$watch_port" 2>"$work/send2.err"
watch_pid=$child_pid
sleep 6
kill -TERM "$watch_pid" "$kinect_pid" 2>/dev/null || true
wait "$watch_pid" || fail "send (second run) did not stop cleanly"
wait "$kinect_pid" || fail "send-kinect did not stop cleanly"
sleep 0.5
kill -INT "$live_pid"
wait "$live_pid" || fail "live exited with $?"
sleep 0.5
kill -TERM "$oscdump_pid" 2>/dev/null || true
wait "$oscdump_pid" 2>/dev/null || true

grep -q '^presentpostures: stopped after' "$work/live.err" || fail "live printed no summary"
grep -q "^presentpostures: wrote $work/live.xdf" "$work/live.err" || fail "live did not close the recording"
grep -q '  frames: .* latency p50 ' "$work/live.err" || fail "no latency percentiles once a second"
grep -q '  kinect: .* bodies/s' "$work/live.err" || fail "no Kinect rates once a second"
grep -q '127.0.0.1-0: .* packets/s' "$work/live.err" || fail "no watch rates once a second"
grep -q '  calibration: ' "$work/live.err" || fail "no calibration state once a second"
grep -q 'calibration: next, the ALIGNMENT pose' "$work/live.err" || fail "the alignment pose was not announced"
grep -q 'calibration: 127.0.0.1-.* pose: \(accepted\|REFUSED\)' "$work/live.err" || fail "no calibration result"

# VMC bundles: 19 bones each, unit quaternions, times without a gap.
awk '$2 == "/VMC/Ext/Bone/Pos" { ++bones; names[$4] = 1
       n = $8 * $8 + $9 * $9 + $10 * $10 + $11 * $11; if (n < 0.99998 || n > 1.00002) { print "not unit: " $0; bad = 1 } }
     $2 == "/VMC/Ext/T" { ++bundles; if (bundles > 1 && $4 - last > gap) gap = $4 - last; last = $4 }
     END { k = 0; for (b in names) ++k
           printf "vmc: %d bundles, %d bone messages, %d bone names, largest gap %.3f s\n", bundles, bones, k, gap
           if (bundles < 1000 || bones != 19 * bundles || k != 19 || gap > 0.25) bad = 1
           exit bad }' "$work/vmc.txt" >"$work/vmc_summary.txt" || fail "VMC output: $(cat "$work/vmc_summary.txt")"
cat "$work/vmc_summary.txt"

# The decoded right hand (base of RightHand: the wrist) against the live fused trace at the same frame.
awk -F, 'NR == FNR { if (FNR == 2) t0 = $1; if (FNR > 1 && $2 != "nan") trace[sprintf("%.1f", $1 - t0)] = $2 " " $3 " " $4; next }
  function qmul(a, b, r) { r["w"] = a["w"]*b["w"] - a["x"]*b["x"] - a["y"]*b["y"] - a["z"]*b["z"]
                           r["x"] = a["w"]*b["x"] + a["x"]*b["w"] + a["y"]*b["z"] - a["z"]*b["y"]
                           r["y"] = a["w"]*b["y"] - a["x"]*b["z"] + a["y"]*b["w"] + a["z"]*b["x"]
                           r["z"] = a["w"]*b["z"] + a["x"]*b["y"] - a["y"]*b["x"] + a["z"]*b["w"] }
  function rot(q, v, r,   tx, ty, tz) {  # r = q v q^-1
    tx = 2 * (q["y"] * v["z"] - q["z"] * v["y"]); ty = 2 * (q["z"] * v["x"] - q["x"] * v["z"]); tz = 2 * (q["x"] * v["y"] - q["y"] * v["x"])
    r["x"] = v["x"] + q["w"] * tx + q["y"] * tz - q["z"] * ty
    r["y"] = v["y"] + q["w"] * ty + q["z"] * tx - q["x"] * tz
    r["z"] = v["z"] + q["w"] * tz + q["x"] * ty - q["y"] * tx }
  { split($0, f, " ") }
  f[2] == "/VMC/Ext/Bone/Pos" { name = f[4]; gsub(/"/, "", name); P[name] = f[5] " " f[6] " " f[7]; Q[name] = f[8] " " f[9] " " f[10] " " f[11] }
  f[2] == "/VMC/Ext/T" {
    split("Hips Spine Chest RightShoulder RightUpperArm RightLowerArm RightHand", chain, " ")
    R["w"] = 1; R["x"] = 0; R["y"] = 0; R["z"] = 0; B["x"] = 0; B["y"] = 0; B["z"] = 0
    for (i = 1; i <= 7; ++i) {
      split(P[chain[i]], p, " "); split(Q[chain[i]], q, " ")
      v["x"] = p[1]; v["y"] = p[2]; v["z"] = p[3]; rot(R, v, o); B["x"] += o["x"]; B["y"] += o["y"]; B["z"] += o["z"]
      l["x"] = q[1]; l["y"] = q[2]; l["z"] = q[3]; l["w"] = q[4]; qmul(R, l, n); R["w"] = n["w"]; R["x"] = n["x"]; R["y"] = n["y"]; R["z"] = n["z"] }
    key = sprintf("%.1f", f[4] * 1000)
    if (key in trace) { split(trace[key], w, " "); ++matched
      d = sqrt((B["x"] - w[1])^2 + (B["y"] - w[2])^2 + (-B["z"] - w[3])^2); if (d > worst) worst = d }
    ++bundles }
  END { printf "vmc vs live trace: %d of %d bundles matched, worst wrist difference %.2e m\n", matched, bundles, worst
        exit !(matched > 0.5 * bundles && worst < 2e-4) }' "$work/live/trace_fused.csv" "$work/vmc.txt" \
  >"$work/pose_summary.txt" || fail "decoded VMC pose: $(cat "$work/pose_summary.txt")"
cat "$work/pose_summary.txt"

# The recording replays; its fused trace against the live one at the same frame times.
"$cli" replay "$work/live.xdf" --setup fused --out "$work/replay" >"$work/replay.out" 2>"$work/replay.err" ||
  fail "replay of the live recording failed"
# Bounds: mean 2 cm and 99th percentile 3 cm, worst 10 cm. On a loaded machine live emits up to a
# quarter of its frames at the deadline (530 of 1892 with load 7 on 2 cores), and one such frame
# differed by 4.4 cm while the mean stayed 1.2 cm: a single-frame bound of 3 cm failed 1 run in 20.
awk -F, 'NR == FNR { if (FNR > 1 && $2 != "nan") live[$1] = $2 " " $3 " " $4; next }
  FNR > 1 && $2 != "nan" && ($1 in live) { split(live[$1], w, " "); ++n
    d = sqrt(($2 - w[1])^2 + ($3 - w[2])^2 + ($4 - w[3])^2); print d >"/dev/stderr"; sum += d; if (d > worst) worst = d; if (d == 0) ++equal }
  END { if (n == 0) { print "replay vs live: no common frames"; exit 1 }
        printf "%d %d %.6f %.6f\n", n, equal, sum / n, worst }' \
  "$work/live/trace_fused.csv" "$work/replay/trace_fused.csv" >"$work/replay_stats.txt" 2>"$work/replay_d.txt" ||
  fail "replay trace: $(cat "$work/replay_stats.txt")"
read -r n equal mean worst <"$work/replay_stats.txt"
p99=$(sort -g "$work/replay_d.txt" | awk -v n="$n" 'NR == int(0.99 * n + 0.999) { print; exit }')
printf "replay vs live (fused wrist): %d common frames, %d equal, mean %.4f m, p99 %.4f m, worst %.4f m\n" \
  "$n" "$equal" "$mean" "$p99" "$worst" >"$work/replay_summary.txt"
awk -v n="$n" -v mean="$mean" -v p99="$p99" -v worst="$worst" \
  'BEGIN { exit !(n > 1000 && mean < 0.02 && p99 < 0.03 && worst < 0.10) }' ||
  fail "replay trace: $(cat "$work/replay_summary.txt")"
cat "$work/replay_summary.txt"
echo "PASS"
