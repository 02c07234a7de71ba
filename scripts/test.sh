#!/usr/bin/env bash
# The whole test suite, from a fresh clone: installs what the tests need,
# builds, and runs every test of the workspace. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."

# Nothing outside Cargo is needed yet; later suites (ONNX Runtime, Aravis)
# install their packages here.

cargo build --release --workspace --all-targets
cargo test --release --workspace
