#!/usr/bin/env bash
# The demo: the whole pipeline as separate processes under the supervisor, on an embedded,
# generated 4-microphone scene; prints each stage's output and latency, then exits.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
cargo build --locked --workspace --bins --features "$REFSENSE_FEATURES"
exec target/debug/supervisor demo
