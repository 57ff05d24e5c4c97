#!/usr/bin/env bash
# Ink measures on simulated sessions (docs/ink.md):
#   bash scripts/measure-ink.sh PRESENTPOSTURES_PROGRAM WORK_DIR SEED...
# For each setting (1, 2) and seed: simulate, replay --ink, then one row per
# setup: pen-down precision and recall per frame against the simulator's
# drawing windows, strokes found vs drawn, and the shape fit and coverage
# of the ink alone (mean, cm) for the large rectangle and circle.
set -euo pipefail
program=$1
work=$2
shift 2
mkdir -p "$work"
printf "%-7s %-5s %-6s %9s %7s %8s %8s %9s %9s %9s %9s\n" setting seed setup precision recall strokes drawn \
  rect_fit rect_cov circ_fit circ_cov
for setting in 1 2; do
  for seed in "$@"; do
    dir="$work/s${setting}_seed${seed}"
    mkdir -p "$dir"
    "$program" simulate --seed "$seed" --setting "$setting" -o "$dir/session.xdf" --truth "$dir/truth.csv" >/dev/null
    "$program" replay "$dir/session.xdf" --ink --out "$dir/out" >/dev/null
    node -e '
      const r = JSON.parse(require("fs").readFileSync(process.argv[1], "utf8"));
      for (const [setup, ink] of Object.entries(r.ink.by_setup)) {
        const s = ink.shapes || {};
        const f = (shape, key) => s[shape] ? s[shape][key].toFixed(2) : "-";
        console.log([process.argv[2].padEnd(7), process.argv[3].padEnd(5), setup.padEnd(6),
          ink.pen_down_precision.toFixed(3).padStart(9), ink.pen_down_recall.toFixed(3).padStart(7),
          String(ink.strokes).padStart(8), String(ink.true_strokes).padStart(8),
          f("large_rectangle", "fit_mean_cm").padStart(9), f("large_rectangle", "coverage_mean_cm").padStart(9),
          f("large_circle", "fit_mean_cm").padStart(9), f("large_circle", "coverage_mean_cm").padStart(9)].join(" "));
      }' "$dir/out/report.json" "$setting" "$seed"
  done
done
