#!/usr/bin/env bash
# Recall of every method at several gaze budgets, mean ± sd over scene
# seeds 0..N-1 of paper-outdoor: the table in docs/search.md.
# Usage: bash scripts/compare.sh [SEEDS=11] [DETECTOR=builtin [SEGMENTER=builtin]]
# (`bash scripts/compare.sh 11 onnx learned`: every method with the
# learned pair).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-11}
detector=${2:-builtin}
segmenter=${3:-builtin}
cargo build --release --quiet
for m in ppm-ps ppm rpm mpf raster; do
  for b in 100 200 400 800; do
    for s in $(seq 0 $((seeds - 1))); do
      echo "$m $b $(./target/release/saccade run --scene-seed "$s" --method "$m" --budget "$b" --detector "$detector" --segmenter "$segmenter" --quiet --json)"
    done
  done
done | python3 -c '
import collections, json, sys
rows = collections.defaultdict(list)
for line in sys.stdin:
    m, b, js = line.split(" ", 2)
    rows[(m, int(b))].append(json.loads(js))
mean = lambda v: sum(v) / len(v)
sd = lambda v: (sum((x - mean(v)) ** 2 for x in v) / len(v)) ** 0.5
budgets = [100, 200, 400, 800]
print("| method | " + " | ".join("recall @%d" % b for b in budgets) + " | AP @400 | rig s @400 |")
print("| --- |" + " --- |" * (len(budgets) + 2))
for m in ["ppm-ps", "ppm", "rpm", "mpf", "raster"]:
    cells = ["%.2f ± %.2f" % (mean([d["recall"] for d in rows[(m, b)]]), sd([d["recall"] for d in rows[(m, b)]])) for b in budgets]
    r400 = rows[(m, 400)]
    print("| %s | %s | %.2f | %.2f |" % (m, " | ".join(cells), mean([d["ap"] for d in r400]), mean([d["rig_time_s"] for d in r400])))
'
