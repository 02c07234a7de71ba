#!/usr/bin/env bash
# Regenerates the shipped replays in replays/ (CI re-verifies them with
# `saccade replay --verify`). Run it when the search's behaviour changes on
# purpose, and say in the commit what changed and why.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bin saccade
# name, then the run's flags: the default pair on both presets, and the
# pixel-rule pair on one.
while read -r name flags; do
  # shellcheck disable=SC2086
  ./target/release/saccade run $flags --budget 200 --quiet \
    --record "replays/$name.mcap" --record-images none >/dev/null
  ./target/release/saccade replay "replays/$name.mcap" --verify --quiet | tail -1
  ls -l "replays/$name.mcap"
done <<'EOF'
paper-outdoor --preset paper-outdoor
paper-indoor --preset paper-indoor
paper-outdoor-builtin --preset paper-outdoor --detector builtin --segmenter builtin
EOF
