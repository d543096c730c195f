#!/usr/bin/env bash
# Checks the arm64 build of scripts/robot-build.sh without a robot:
#   1. every binary is an aarch64 ELF, with the libraries it needs;
#   2. `whistle-inference detect` and `pose-inference detect` under qemu-aarch64 give the same
#      JSON as this machine's x86-64 build (tract takes its NEON kernels there, refsense's own
#      kernels their portable path);
#   3. with --cost: guest instructions per whistle and per gesture frame under that CPU.
#
#   scripts/robot-check.sh [--cost]
# Environment: ROBOT_TARGET_DIR (as robot-build.sh), ROBOT_QEMU_CPU (default cortex-a76, the
# core class of the Jetson Orin boards such robots carry), X86_BIN (the native binaries,
# default target/debug, built when missing).
set -euo pipefail
cd "$(dirname "$0")/.."

COST=0
for a in "$@"; do
  case "$a" in
    --cost) COST=1 ;;
    *) echo "usage: $0 [--cost]" >&2; exit 2 ;;
  esac
done

TRIPLE=aarch64-unknown-linux-gnu
TARGET_DIR="${ROBOT_TARGET_DIR:-$HOME/.cache/refsense-arm64-target}"
B="$TARGET_DIR/$TRIPLE/release"
QCPU="${ROBOT_QEMU_CPU:-cortex-a76}"
WORK="${ROBOT_CHECK_DIR:-$HOME/.cache/refsense-arm64/check}"
BINS=(supervisor capture audio-feature whistle-inference pose-inference team-comms observe)
mkdir -p "$WORK"
for b in "${BINS[@]}"; do
  [ -x "$B/$b" ] || { echo "robot-check: $B/$b missing: run scripts/robot-build.sh" >&2; exit 1; }
done
if [ -z "${X86_BIN:-}" ]; then
  X86_BIN=target/debug
  # shellcheck source=env.sh
  source scripts/env.sh
  # The same build as scripts/demo.sh and scripts/test.sh (same features, so nothing rebuilds).
  cargo build --locked --workspace --bins --features "$REFSENSE_FEATURES" >&2
fi

echo "== binaries (file, readelf -d)"
for b in "${BINS[@]}"; do
  f="$B/$b"
  kind=$(file -b "$f" | cut -d, -f1-2)
  needed=$(readelf -d "$f" | awk '/NEEDED/ { gsub(/[][]/, "", $5); printf "%s ", $5 }')
  size=$(awk -v s="$(stat -c %s "$f")" 'BEGIN { printf "%.1f", s / 1048576 }')
  printf '%-18s %6s MiB  %s  %s\n' "$b" "$size" "$kind" "$needed"
  file -b "$f" | grep -q "ARM aarch64" || { echo "robot-check: $b is not aarch64" >&2; exit 1; }
done

QEMU=(qemu-aarch64 -cpu "$QCPU" -L /usr/aarch64-linux-gnu)
echo
echo "== $(qemu-aarch64 --version | head -1), -cpu $QCPU, native = $X86_BIN (x86-64)"
NATIVE_BIN="$X86_BIN"
EMU_BIN="$B"
# shellcheck source=lib/emulated-runs.sh
source scripts/lib/emulated-runs.sh
run_detect_pairs

[ "$COST" = 1 ] || exit 0
cost_report "qemu-aarch64 -cpu $QCPU"
