#!/usr/bin/env bash
# The whole test suite, from a fresh clone: installs what the tests need,
# builds, and runs every test of the workspace. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."

# Nothing outside Cargo is needed yet; later suites (ONNX Runtime, Aravis)
# install their packages here.

cargo build --release --workspace --all-targets
log=$(mktemp)
status=0
cargo test --release --workspace 2>&1 | tee "$log" || status=$?
# One closing line with the totals of every test binary.
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$log"
rm -f "$log"
exit "$status"
