#!/usr/bin/env bash
# Every detector with and without the PPM, in the shape of the paper's
# Table II: recall and AP at 200 and 400 gazes and host gazes per second,
# mean over scene seeds 0..N-1 of paper-outdoor. "With PPM" is ppm-ps,
# "without" the MPF baseline (uniform global sampling). `DETECTOR+SEGMENTER`
# pairs a detector with a segmenter (`builtin+builtin`, the pixel-rule
# pair), the default segmenter (`learned`) otherwise; a detector may carry
# arguments (`learned:mirror=on`, `learned:backend=ort+learned:backend=ort`).
# Recall and AP have three decimals, so that 0.945 does not read as 0.95.
# Usage: bash scripts/detector_table.sh [SEEDS=11 [DETECTOR[+SEGMENTER]...]]
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-11}
dets=("${@:2}")
[ ${#dets[@]} -gt 0 ] || dets=(learned builtin builtin+builtin)
cargo build --release --quiet
for d in "${dets[@]}"; do
  det=${d%%+*}
  seg=learned
  [[ $d == *+* ]] && seg=${d#*+}
  for m in ppm-ps mpf; do
    for b in 200 400; do
      for s in $(seq 0 $((seeds - 1))); do
        echo "$d $m $b $(./target/release/saccade run --scene-seed "$s" --method "$m" --budget "$b" --detector "$det" --segmenter "$seg" --quiet --json)"
      done
    done
  done
done | python3 -c '
import collections, json, sys
order = sys.argv[1:]
rows = collections.defaultdict(list)
for line in sys.stdin:
    d, m, b, js = line.split(" ", 3)
    rows[(d, m, int(b))].append(json.loads(js))
mean = lambda v: sum(v) / len(v)
print("| detector | PPM | recall @200 | AP @200 | recall @400 | AP @400 | host gazes/s @400 | detector ms/frame |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for d in order:
    for m, ppm in [("ppm-ps", "yes (ppm-ps)"), ("mpf", "no (mpf)")]:
        r2, r4 = rows[(d, m, 200)], rows[(d, m, 400)]
        gps = mean([x["particles_used"] / x["compute_time_s"] for x in r4])
        ms = 1e3 * mean([x["detector_per_frame_time_s"] for x in r4])
        print("| %s | %s | %.3f | %.3f | %.3f | %.3f | %.0f | %.2f |" % (
            d, ppm, mean([x["recall"] for x in r2]), mean([x["ap"] for x in r2]),
            mean([x["recall"] for x in r4]), mean([x["ap"] for x in r4]), gps, ms))
' "${dets[@]}"
