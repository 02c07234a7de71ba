#!/usr/bin/env bash
# A continuous run with its resident memory sampled (docs/hardening.md):
#   bash scripts/soak.sh [MINUTES] [EVERY_S] [saccade run flags…]
# e.g. `bash scripts/soak.sh 30 10 --detector builtin --segmenter builtin`.
# Writes target/soak.csv (seconds, RSS KiB, stages done) and prints the RSS
# after warm-up (the first tenth of the run and 4 000 stages), at the end,
# and the largest,
# and the growth per hour fitted after warm-up. Not part of CI.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-30}
every=${2:-10}
shift 2 2>/dev/null || shift $#
bin=./target/release/saccade
[ -x "$bin" ] || cargo build --release
csv=target/soak.csv
log=$(mktemp)
"$bin" run --continuous "$@" 2>"$log" >/dev/null &
pid=$!
trap 'kill -INT $pid 2>/dev/null || true' EXIT
echo "seconds,rss_kib,stages" >"$csv"
start=$(date +%s)
end=$((start + minutes * 60))
while [ "$(date +%s)" -lt "$end" ] && kill -0 "$pid" 2>/dev/null; do
  rss=$(awk '/^VmRSS:/ { print $2 }' "/proc/$pid/status")
  stages=$(grep -c '^stage' "$log" || true)
  echo "$(($(date +%s) - start)),$rss,$stages" >>"$csv"
  sleep "$every"
done
kill -INT "$pid"
wait "$pid" || true
trap - EXIT
tail -n 1 "$log"
python3 - "$csv" <<'EOF'
import csv, sys
rows = [(int(r["seconds"]), int(r["rss_kib"]), int(r["stages"])) for r in csv.DictReader(open(sys.argv[1]))]
# Warm-up: the first tenth of the run, and until the bounded logs of a
# continuous run are full (2 x ROWS_KEPT = 4 000 stage rows, src/run/mod.rs;
# 2 x HISTORY_LIMIT gazes fill sooner), since their room is touched as it
# is written.
warm = [r for r in rows if r[0] >= rows[-1][0] / 10 and r[2] >= 4000] or rows
n = len(warm)
mt = sum(r[0] for r in warm) / n
mr = sum(r[1] for r in warm) / n
var = sum((r[0] - mt) ** 2 for r in warm)
slope = sum((r[0] - mt) * (r[1] - mr) for r in warm) / var if var else 0.0
print(f"samples {len(rows)} over {rows[-1][0] / 60:.1f} min, {rows[-1][2]} stages")
print(f"RSS after warm-up {warm[0][1] / 1024:.1f} MiB, at the end {rows[-1][1] / 1024:.1f} MiB, "
      f"largest {max(r[1] for r in rows) / 1024:.1f} MiB")
print(f"growth after warm-up {slope * 3600 / 1024:+.2f} MiB per hour (least squares)")
EOF
rm -f "$log"
