#!/usr/bin/env bash
# The test command: builds every binary (the multi-process tests start them) and library, and runs every
# test of the workspace. Tests that need ../shared say SKIPPED when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
source scripts/env.sh
# --lib too: refsense-client's C++ test links librefsense_client.so / .a, which only a
# library build makes (a test build compiles the crate as an rlib).
cargo build --locked --workspace --bins --lib --features "$REFSENSE_FEATURES"
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --locked --workspace --features "$REFSENSE_FEATURES" --no-fail-fast
else
  cargo test --locked --workspace --features "$REFSENSE_FEATURES" --no-fail-fast
fi
