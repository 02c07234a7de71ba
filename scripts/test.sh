#!/usr/bin/env bash
# The whole test suite, from a fresh clone: installs what the tests need,
# builds, and runs every test of the workspace. `.ci/run` calls this.
set -euo pipefail
cd "$(dirname "$0")/.."

# The official Python MCAP reader, to read our recordings as others will;
# `websockets`, for the live view's test viewer (scripts/live_client.py),
# and Foxglove's SDK, whose reference server checks that viewer;
# ONNX Runtime for the tests of `backend=ort` and of the two engines'
# agreement (the default run needs none; the wheel ships libonnxruntime.so,
# which saccade loads at run time and finds through python3).
python3 -m pip install --quiet --disable-pip-version-check \
  "mcap==1.6.0" "mcap-protobuf-support==0.6.0" "protobuf==7.37.0" "jsonschema==4.26.0" "websockets==17.4" "foxglove-sdk==0.30.3" \
  "onnxruntime==1.31.1"

# GenICam cameras through Aravis (the `aravis` feature): the library and
# its tools; the tests run GigE Vision fake cameras on loopback, one per
# address, so the wide camera gets a second loopback address.
sudo=""
[ "$(id -u)" = 0 ] || sudo=sudo
if ! pkg-config --exists aravis-0.8 2>/dev/null; then
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq libaravis-dev aravis-tools-cli libusb-1.0-0-dev pkg-config >/dev/null
fi
# A real viewer for the viewer test (tests/viewer/): Chromium, and Node
# for Playwright and Foxglove Studio 1.48.0's web bundle (npm, pinned by
# tests/viewer/package-lock.json). Only what is missing: a machine whose
# Node.js comes from NodeSource has npm inside it, and Debian's npm
# package conflicts with that nodejs.
viewer_pkgs=()
command -v chromium >/dev/null || viewer_pkgs+=(chromium fonts-liberation)
command -v npm >/dev/null || viewer_pkgs+=(nodejs npm)
if [ ${#viewer_pkgs[@]} -gt 0 ]; then
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq --no-install-recommends "${viewer_pkgs[@]}" >/dev/null
fi
npm ci --prefix tests/viewer --no-audit --no-fund --silent
if ! grep -q "127.0.0.2/" <<<"$(ip -4 addr show dev lo)"; then
  $sudo ip addr add 127.0.0.2/8 dev lo || {
    echo "cannot add 127.0.0.2 to lo (needs root or CAP_NET_ADMIN); the GenICam tests run a fake camera there" >&2
    exit 1
  }
fi

features="--features saccade/aravis"
cargo build --release --workspace --all-targets $features
log=$(mktemp)
status=0
cargo test --release --workspace --no-fail-fast $features 2>&1 | tee "$log" || status=$?
# A recording read back by the official Python reader, every message decoded.
rec=$(mktemp --suffix=.mcap)
if ./target/release/saccade run --budget 120 --quiet --record "$rec" >/dev/null &&
  python3 scripts/read_recording.py "$rec"; then
  echo "test result: ok. 1 passed; 0 failed (python mcap reader)" | tee -a "$log"
else
  echo "test result: FAILED. 0 passed; 1 failed (python mcap reader)" | tee -a "$log"
  status=1
fi
# The shipped replays, read the same way.
for replay in replays/*.mcap; do
  if python3 scripts/read_recording.py "$replay" >/dev/null; then
    echo "test result: ok. 1 passed; 0 failed (python mcap reader, $replay)" | tee -a "$log"
  else
    echo "test result: FAILED. 0 passed; 1 failed (python mcap reader, $replay)" | tee -a "$log"
    status=1
  fi
done
# A real viewer's reader, not ours: Foxglove Studio 1.48.0 in headless
# Chromium opens the fresh recording and the shipped replays (made without
# search frames) with no problem on any channel; and it still refuses the
# earlier version's recording, which it was seen to refuse (the check of
# the check).
viewer() {
  local what=$1
  shift
  if node tests/viewer/foxglove-check.js "$@"; then
    echo "test result: ok. 1 passed; 0 failed (foxglove studio 1.48: $what)" | tee -a "$log"
  else
    echo "test result: FAILED. 0 passed; 1 failed (foxglove studio 1.48: $what)" | tee -a "$log"
    status=1
  fi
}
viewer "a fresh recording" "$rec"
viewer "the shipped replays" --allow-empty /search/image,/search/annotations replays/*.mcap
viewer "an earlier version's recording is refused" --expect-problem "Chunks without message indexes" \
  replays/earlier/paper-outdoor-builtin.mcap
rm -f "$rec"
# The same viewer, live: it connects to `saccade run --continuous --live`
# with the layout made on files, and every panel gets its messages.
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
./target/release/saccade run --continuous --live "$port" --live-images all --quiet >/dev/null &
live=$!
for _ in $(seq 200); do
  (exec 3<>"/dev/tcp/127.0.0.1/$port") 2>/dev/null && break
  sleep 0.1
done
viewer "a live run, with the layout made on files" "ws://127.0.0.1:$port"
kill -INT "$live"
if ! wait "$live"; then
  echo "test result: FAILED. 0 passed; 1 failed (a live run ends on SIGINT with a viewer attached)" | tee -a "$log"
  status=1
fi
# The live view's test viewer against Foxglove's own reference server.
if python3 scripts/check_live_client.py; then
  echo "test result: ok. 1 passed; 0 failed (live test viewer against foxglove-sdk's server)" | tee -a "$log"
else
  echo "test result: FAILED. 0 passed; 1 failed (live test viewer against foxglove-sdk's server)" | tee -a "$log"
  status=1
fi
# The layout's rules: no import cycle at any level of the module tree (the
# checker first checked on trees that hold each kind), no file over 600
# lines.
if python3 scripts/check_modules.py --self-test >/dev/null && python3 scripts/check_modules.py >/dev/null; then
  echo "test result: ok. 1 passed; 0 failed (module layout)" | tee -a "$log"
else
  python3 scripts/check_modules.py --self-test | grep -v ": ok" >&2 || true
  python3 scripts/check_modules.py | grep -E "CYCLE|TOO LONG" >&2 || true
  echo "test result: FAILED. 0 passed; 1 failed (module layout)" | tee -a "$log"
  status=1
fi
# Every "DESIGN §N" in the code names a section of docs/design.md.
if python3 scripts/check_design.py >/dev/null; then
  echo "test result: ok. 1 passed; 0 failed (design references)" | tee -a "$log"
else
  python3 scripts/check_design.py >/dev/null || true
  echo "test result: FAILED. 0 passed; 1 failed (design references)" | tee -a "$log"
  status=1
fi
# The lints, as checks: code rustfmt would change, or a clippy warning,
# fails the run.
if cargo fmt --all --check >/dev/null; then
  echo "test result: ok. 1 passed; 0 failed (cargo fmt --check)" | tee -a "$log"
else
  cargo fmt --all --check --quiet 2>&1 | head -20 >&2 || true
  echo "test result: FAILED. 0 passed; 1 failed (cargo fmt --check)" | tee -a "$log"
  status=1
fi
if cargo clippy --release --workspace --all-targets $features --quiet -- -D warnings; then
  echo "test result: ok. 1 passed; 0 failed (cargo clippy -D warnings)" | tee -a "$log"
else
  echo "test result: FAILED. 0 passed; 1 failed (cargo clippy -D warnings)" | tee -a "$log"
  status=1
fi
# The MCAP conformance files on disk are byte for byte the upstream ones.
if python3 scripts/build_conformance.py --check >/dev/null; then
  echo "test result: ok. 1 passed; 0 failed (conformance files)" | tee -a "$log"
else
  echo "test result: FAILED. 0 passed; 1 failed (conformance files)" | tee -a "$log"
  status=1
fi
# One closing line with the totals of every test binary.
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "tests: %d passed, %d failed\n", p, f }' "$log"
rm -f "$log"
exit "$status"
