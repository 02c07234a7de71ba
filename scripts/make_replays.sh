#!/usr/bin/env bash
# Regenerates the shipped replays in replays/ (CI re-verifies them with
# `saccade replay --verify`). Run it when the search's behaviour changes on
# purpose, and say in the commit what changed and why.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --bin saccade
for preset in paper-outdoor paper-indoor; do
  ./target/release/saccade run --preset "$preset" --budget 200 --quiet \
    --record "replays/$preset.mcap" --record-images none >/dev/null
  ./target/release/saccade replay "replays/$preset.mcap" --verify --quiet | tail -1
  ls -l "replays/$preset.mcap"
done
