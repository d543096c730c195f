#!/usr/bin/env bash
# The soak: the full pipeline under `supervisor run` at real-time pace on looped replay input
# for N minutes (default 30), sampled every minute; prints the tables, then asserts no loss, no
# restart and flat RSS, fds and shared memory per process (exit 1 naming each violation). CI runs
# the same checks for 2 minutes (tests/tests/soak_short.rs).
#   scripts/soak.sh [MINUTES] [extra soak args, e.g. --fps 10 --json soak.jsonl]
# The binaries are copied first, so builds in the shared target directory during the run
# cannot swap them under a restart.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
minutes="${1:-30}"
shift || true
cargo build --locked --workspace --bins --features "$REFSENSE_FEATURES"
bin="$(mktemp -d)"
trap 'rm -rf "$bin"' EXIT
for b in supervisor capture audio-feature whistle-inference pose-inference team-comms soak; do
  cp "target/debug/$b" "$bin/"
done
echo "soak: $minutes minutes (exits 1 on loss, a restart or growth: see the checks it prints), load before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
"$bin/soak" --minutes "$minutes" "$@"
