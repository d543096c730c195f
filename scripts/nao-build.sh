#!/usr/bin/env bash
# NAO V6 build: every workspace binary for the robot's Atom E3845 (Silvermont: SSE4.2, no AVX)
# and its older glibc, with cargo-zigbuild (zig as the cross linker, from PyPI's `ziglang`).
# Installs its own tools under ~/.cache/refsense-nao. Output: $NAO_TARGET_DIR/<triple>/release.
#
#   scripts/nao-build.sh            # build, then scripts/nao-check.sh (glibc symbol table)
#   NAO_GLIBC=2.27 scripts/nao-build.sh
#
# glibc: the lowest version the binaries link against is what matters; the robot only needs a
# glibc at or above it. 2.17 (Rust's own floor) is below every NAO OS 2.8 image (see docs/nao.md).
set -euo pipefail
cd "$(dirname "$0")/.."

GLIBC="${NAO_GLIBC:-2.17}"
TRIPLE="x86_64-unknown-linux-gnu"
TOOLS="${NAO_TOOLS_DIR:-$HOME/.cache/refsense-nao}"
export CARGO_TARGET_DIR="${NAO_TARGET_DIR:-$HOME/.cache/refsense-nao-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"

# --- system packages: ALSA (link), libclang (bindgen of the V4L2 bindings), pkg-config --------
need=()
# The host architecture's package: with another architecture's copy installed too (the arm64
# build's multiarch ALSA), a bare `dpkg -s libasound2-dev` is ambiguous and fails.
ARCH="$(dpkg --print-architecture)"
dpkg -s "libasound2-dev:$ARCH" >/dev/null 2>&1 || need+=(libasound2-dev)
dpkg -s libclang-dev >/dev/null 2>&1 || need+=(libclang-dev)
command -v pkg-config >/dev/null 2>&1 || need+=(pkg-config)
command -v python3 >/dev/null 2>&1 || need+=(python3 python3-venv)
if [ ${#need[@]} -gt 0 ]; then
  echo "nao-build: installing ${need[*]}" >&2
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}" >/dev/null
fi

# --- zig (PyPI ziglang, in a venv) and cargo-zigbuild (crates.io) -------------------------------
mkdir -p "$TOOLS"
if [ ! -x "$TOOLS/zig-venv/bin/python" ]; then
  python3 -m venv "$TOOLS/zig-venv"
fi
"$TOOLS/zig-venv/bin/python" -c 'import ziglang' 2>/dev/null ||
  "$TOOLS/zig-venv/bin/pip" install -q ziglang
ZIG_DIR="$("$TOOLS/zig-venv/bin/python" -c 'import ziglang, os; print(os.path.dirname(ziglang.__file__))')"
export PATH="$ZIG_DIR:$HOME/.cargo/bin:$PATH"
command -v cargo-zigbuild >/dev/null 2>&1 || cargo install cargo-zigbuild --locked

# --- libasound for the link ---------------------------------------------------------------------
# alsa-sys links libasound.so.2 dynamically; at run time the robot's own libasound is used. The
# link only needs its symbol names and versions (ALSA_0.9 ...). Linking Debian's libasound.so.2
# directly fails: lld checks that a shared library's own references resolve
# (--no-allow-shlib-undefined) and Debian's libasound needs GLIBC_2.34 symbols that zig's glibc
# $GLIBC stubs lack; and pkg-config's -L/usr/lib/x86_64-linux-gnu could let the host's libc in.
# So: a stub libasound.so.2 with the same exported symbols and versions as Debian's, built by
# zig against glibc $GLIBC, alone in its directory, found through a private alsa.pc.
SHIM="$TOOLS/alsa-link-$GLIBC"
HOST_ASOUND=/usr/lib/x86_64-linux-gnu/libasound.so.2
[ -e "$HOST_ASOUND" ] || { echo "nao-build: $HOST_ASOUND not found (libasound2-dev)" >&2; exit 1; }
if [ ! -e "$SHIM/lib/libasound.so.2" ] || [ "$HOST_ASOUND" -nt "$SHIM/lib/libasound.so.2" ]; then
  mkdir -p "$SHIM/lib" "$SHIM/src"
  # Default-version exports only (name@@VERSION): what a new link binds to.
  # Columns of `symbols`: type size name version.
  nm -D -S --defined-only --with-symbol-versions "$HOST_ASOUND" |
    awk 'NF == 4 && $4 ~ /@@/ { split($4, a, "@@"); print $3, $2, a[1], a[2] }' >"$SHIM/src/symbols"
  awk '$1 == "T" || $1 == "W" || $1 == "i" { printf "void %s(void) {}\n", $3; next }
       { printf "char %s[0x%s];\n", $3, $2 }' "$SHIM/src/symbols" >"$SHIM/src/asound-stub.c"
  awk '{ v[$4] = v[$4] "  " $3 ";\n" } END { for (k in v) printf "%s {\n global:\n%s};\n", k, v[k] }' \
    "$SHIM/src/symbols" >"$SHIM/src/asound.map"
  zig cc -target "x86_64-linux-gnu.$GLIBC" -shared -fPIC -fno-builtin -w \
    -Wl,-soname,libasound.so.2 -Wl,--version-script="$SHIM/src/asound.map" \
    -o "$SHIM/lib/libasound.so.2" "$SHIM/src/asound-stub.c"
  ln -sf libasound.so.2 "$SHIM/lib/libasound.so"
fi
mkdir -p "$SHIM/pkgconfig"
cat >"$SHIM/pkgconfig/alsa.pc" <<EOF
libdir=$SHIM/lib
includedir=/usr/include
Name: alsa
Description: link-only stub of libasound.so.2 for the NAO build (symbols of Debian's libasound2)
Version: $(pkg-config --modversion alsa 2>/dev/null || echo 1.2)
Libs: -L\${libdir} -lasound
Cflags: -I\${includedir}
EOF
export PKG_CONFIG_LIBDIR="$SHIM/pkgconfig"
export PKG_CONFIG_PATH=""
export PKG_CONFIG_ALLOW_CROSS=1

# --- build --------------------------------------------------------------------------------------
# silvermont = SSE4.2 + POPCNT + MOVBE + RDRAND + PCLMUL, no AVX/FMA. tract's AVX/FMA kernels
# stay in the binary behind runtime CPUID checks; scripts/nao-check.sh runs under qemu without
# AVX to show they are never taken.
export RUSTFLAGS="-C target-cpu=silvermont"
echo "nao-build: cargo zigbuild --release --target $TRIPLE.$GLIBC (zig $(zig version)), into $CARGO_TARGET_DIR" >&2
cargo zigbuild --release --locked --target "$TRIPLE.$GLIBC" --workspace --bins \
  --features capture/v4l2
# The client library the team's robot software links (shared/client): .so and .a.
cargo zigbuild --release --locked --target "$TRIPLE.$GLIBC" -p refsense-client --lib
echo "nao-build: binaries and librefsense_client.{so,a} in $CARGO_TARGET_DIR/$TRIPLE/release" >&2

if [ "${NAO_SKIP_CHECK:-0}" != 1 ]; then
  scripts/nao-check.sh --glibc-only
fi
