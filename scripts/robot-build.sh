#!/usr/bin/env bash
# arm64 robot build (the HSL's Linux arm64 robots, e.g. Booster): every workspace binary for
# aarch64-unknown-linux-gnu. Output: $ROBOT_TARGET_DIR/aarch64-unknown-linux-gnu/release.
#
#   scripts/robot-build.sh           # build, then scripts/robot-check.sh (qemu-aarch64 vs native)
#   ROBOT_SKIP_CHECK=1 scripts/robot-build.sh
#
# Toolchain: rustup's aarch64 standard library when it is installed (`rustup target add
# aarch64-unknown-linux-gnu`); otherwise Debian's Rust (rustc-web, with the aarch64 standard
# library from libstd-rust-web-dev:arm64), driven by the same cargo, because a machine that
# reaches only package registries cannot add a rustup target. C parts and the link:
# gcc-aarch64-linux-gnu; ALSA: libasound2-dev:arm64 (multiarch). The V4L2 feature is left out
# (its bindgen needs the target's kernel headers and libclang set up for cross builds).
set -euo pipefail
cd "$(dirname "$0")/.."

TRIPLE=aarch64-unknown-linux-gnu
export CARGO_TARGET_DIR="${ROBOT_TARGET_DIR:-$HOME/.cache/refsense-arm64-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
unset CARGO_BUILD_BUILD_DIR

SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
use_rustup=0
rustup target list --installed 2>/dev/null | grep -qx "$TRIPLE" && use_rustup=1

# --- system packages ---------------------------------------------------------------------------
need=()
dpkg -s gcc-aarch64-linux-gnu >/dev/null 2>&1 || need+=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross)
dpkg -s libasound2-dev:arm64 >/dev/null 2>&1 || need+=(libasound2-dev:arm64)
command -v qemu-aarch64 >/dev/null 2>&1 || need+=(qemu-user)
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
if [ "$use_rustup" = 0 ]; then
  dpkg -s rustc-web >/dev/null 2>&1 || need+=(rustc-web)
  dpkg -s libstd-rust-web-dev:arm64 >/dev/null 2>&1 || need+=(libstd-rust-web-dev:arm64)
fi
if [ ${#need[@]} -gt 0 ]; then
  echo "robot-build: installing ${need[*]}" >&2
  dpkg --print-foreign-architectures | grep -qx arm64 || $SUDO dpkg --add-architecture arm64
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-remove "${need[@]}" >/dev/null
fi

if [ "$use_rustup" = 0 ]; then
  # Debian's rustc (/usr/bin/rustc, sysroot /usr): host std for build scripts and proc macros,
  # the arm64 std from the multiarch package.
  export RUSTC=/usr/bin/rustc
  [ -d /usr/lib/rustlib/$TRIPLE/lib ] || {
    echo "robot-build: /usr/lib/rustlib/$TRIPLE missing (libstd-rust-web-dev:arm64)" >&2
    exit 1
  }
fi
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc
export AR_aarch64_unknown_linux_gnu=aarch64-linux-gnu-ar
export PKG_CONFIG_ALLOW_CROSS=1
export PKG_CONFIG_LIBDIR=/usr/lib/aarch64-linux-gnu/pkgconfig:/usr/share/pkgconfig
export PKG_CONFIG_PATH=""

echo "robot-build: $(${RUSTC:-rustc} -V), cargo build --release --target $TRIPLE into $CARGO_TARGET_DIR" >&2
cargo build --release --locked --target "$TRIPLE" --workspace --bins
# The client library the team's robot software links (shared/client): .so and .a.
cargo build --release --locked --target "$TRIPLE" -p refsense-client --lib
echo "robot-build: binaries and librefsense_client.{so,a} in $CARGO_TARGET_DIR/$TRIPLE/release" >&2
file "$CARGO_TARGET_DIR/$TRIPLE/release/whistle-inference" >&2 || true

if [ "${ROBOT_SKIP_CHECK:-0}" != 1 ]; then
  scripts/robot-check.sh
fi
