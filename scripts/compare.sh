#!/usr/bin/env bash
# Recall and AP of each method at several gaze budgets, mean ± sd over
# paper-outdoor scene seeds FIRST..FIRST+SEEDS-1: the tables in
# docs/search.md and docs/RESULTS.md.
# Usage: bash scripts/compare.sh [SEEDS=11] [DETECTOR=learned [SEGMENTER=learned]]
# with, in the environment, FIRST (the first scene seed, 0), BUDGETS
# ("100 200 400 800"), METHODS ("ppm-ps ppm rpm mpf raster"), JOBS (runs at
# once, 2) and OUT (where the runs' JSON lines go, target/compare.jsonl).
# `FIRST=5000 SEEDS=64 bash scripts/compare.sh` measures the held-out seeds
# (docs/RESULTS.md, "Scene seeds").
set -euo pipefail
cd "$(dirname "$0")/.."
seeds=${1:-11}
detector=${2:-learned}
segmenter=${3:-learned}
first=${FIRST:-0}
budgets=${BUDGETS:-100 200 400 800}
methods=${METHODS:-ppm-ps ppm rpm mpf raster}
out=${OUT:-target/compare.jsonl}
cargo build --release --quiet
for m in $methods; do
  for b in $budgets; do
    for s in $(seq "$first" $((first + seeds - 1))); do
      echo "$m $b $s"
    done
  done
done | xargs -P "${JOBS:-2}" -L 1 sh -c \
  'echo "$3 $4 $(./target/release/saccade run --scene-seed "$5" --method "$3" --budget "$4" --detector "$1" --segmenter "$2" --quiet --json)"' \
  sh "$detector" "$segmenter" >"$out"
python3 - "$out" "$budgets" "$methods" <<'PY'
import collections, json, sys
rows = collections.defaultdict(list)
for line in open(sys.argv[1]):
    m, b, js = line.split(" ", 2)
    rows[(m, int(b))].append(json.loads(js))
budgets = [int(b) for b in sys.argv[2].split()]
methods = sys.argv[3].split()
mean = lambda v: sum(v) / len(v)
sd = lambda v: (sum((x - mean(v)) ** 2 for x in v) / len(v)) ** 0.5
cell = lambda v: "%.3f ± %.3f" % (mean(v), sd(v))
some = next(iter(rows.values()))[0]
print("detector %s on %s, segmenter %s on %s; %d runs" % (
    some["detector"], some["detector_engine"], some["segmenter"], some["segmenter_engine"],
    sum(len(v) for v in rows.values())))
print("| method | " + " | ".join("recall @%d | AP @%d" % (b, b) for b in budgets) + " |")
print("| --- |" + " --- | --- |" * len(budgets))
for m in methods:
    cells = []
    for b in budgets:
        rs = rows[(m, b)]
        cells += [cell([d["recall"] for d in rs]), cell([d["ap"] for d in rs])] if rs else ["—", "—"]
    print("| %s | %s |" % (m, " | ".join(cells)))
PY
