#!/usr/bin/env bash
# The test command: builds every binary (the multi-process tests start them) and runs every
# test of the workspace. Tests that need ../shared say SKIPPED when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
cargo build --locked --workspace --bins --features "$REFSENSE_FEATURES"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --locked --workspace --features "$REFSENSE_FEATURES" --no-fail-fast
else
  cargo test --locked --workspace --features "$REFSENSE_FEATURES" --no-fail-fast
fi
