#!/usr/bin/env bash
# Checks the NAO build of scripts/nao-build.sh without a robot:
#   1. per binary: the highest GLIBC_ and ALSA_ symbol version it needs, its libraries;
#      where VEX (AVX) instructions sit (only behind tract's runtime CPUID dispatch);
#   2. qemu-x86_64 with a Silvermont-like CPU (Westmere + MOVBE + RDRAND: SSE4.2, no AVX/FMA)
#      traps AVX, and runs `whistle-inference detect` and `pose-inference detect` with the same
#      output as natively (this machine: AVX2 + FMA kernels; pose with the NAO's int16 1x1 convs
#      on both sides: the same words and decisions, keypoints within 0.25 px on average);
#   3. with --cost: guest instructions per whistle frame and per gesture frame under that CPU
#      (qemu's exec trace: every executed translation block x its instruction count).
#
#   scripts/nao-check.sh [--glibc-only] [--cost]
# Environment: NAO_TARGET_DIR (as nao-build.sh), NAO_GLIBC_MAX (default 2.27: fail above it),
# NAO_QEMU_CPU (default Westmere,+movbe,+rdrand), NAO_COST_VARIANTS (with --cost: settings counted
# side by side too, e.g. "REFSENSE_PAIRS=off").
set -euo pipefail
cd "$(dirname "$0")/.."

GLIBC_ONLY=0
COST=0
for a in "$@"; do
  case "$a" in
    --glibc-only) GLIBC_ONLY=1 ;;
    --cost) COST=1 ;;
    *) echo "usage: $0 [--glibc-only] [--cost]" >&2; exit 2 ;;
  esac
done

TARGET_DIR="${NAO_TARGET_DIR:-$HOME/.cache/refsense-nao-target}"
B="$TARGET_DIR/x86_64-unknown-linux-gnu/release"
GLIBC_MAX="${NAO_GLIBC_MAX:-2.27}"
QCPU="${NAO_QEMU_CPU:-Westmere,+movbe,+rdrand}"
WORK="${NAO_CHECK_DIR:-$HOME/.cache/refsense-nao/check}"
BINS=(supervisor capture audio-feature whistle-inference pose-inference team-comms)
# What goes to the robot: the binaries and the client library (shared/client).
ELF=("${BINS[@]}" librefsense_client.so)
mkdir -p "$WORK"

for b in "${ELF[@]}"; do
  [ -x "$B/$b" ] || { echo "nao-check: $B/$b missing: run scripts/nao-build.sh" >&2; exit 1; }
done

# --- 1. symbol versions, libraries, where AVX code is -------------------------------------------
echo "== glibc / ALSA symbol versions (objdump -T), libraries (readelf -d), NAO limit GLIBC_$GLIBC_MAX"
printf '%-22s %8s  %-11s %-13s %s\n' binary MiB "max GLIBC" "max ALSA" "NEEDED"
fail=0
for b in "${ELF[@]}"; do
  f="$B/$b"
  glibc=$(objdump -T "$f" | grep -o 'GLIBC_[0-9][0-9.]*' | sed 's/GLIBC_//' | sort -uV | tail -1)
  alsa=$(objdump -T "$f" | { grep -o 'ALSA_[0-9][0-9a-z.]*' || true; } | sed 's/ALSA_//' | sort -uV | tail -1)
  needed=$(readelf -d "$f" | awk '/NEEDED/ { gsub(/[][]/, "", $5); printf "%s ", $5 }')
  size=$(awk -v s="$(stat -c %s "$f")" 'BEGIN { printf "%.1f", s / 1048576 }')
  printf '%-22s %8s  %-11s %-13s %s\n' "$b" "$size" "$glibc" "${alsa:--}" "$needed"
  if [ "$(printf '%s\n%s\n' "$glibc" "$GLIBC_MAX" | sort -V | tail -1)" != "$GLIBC_MAX" ]; then
    echo "nao-check: $b needs GLIBC_$glibc > $GLIBC_MAX" >&2
    fail=1
  fi
done
echo "interpreter: $(readelf -l "$B/supervisor" | sed -n 's/.*interpreter: \(.*\)]/\1/p')"
[ "$fail" = 0 ] || exit 1

echo
echo "== functions with VEX/AVX instructions (objdump -d), by crate"
for b in whistle-inference pose-inference capture; do
  objdump -d -C --no-show-raw-insn "$B/$b" |
    awk -v bin="$b" '
      /^[0-9a-f]+ <.*>:$/ { fn = substr($0, index($0, "<") + 1); sub(/>:$/, "", fn); next }
      $2 ~ /^v[a-z0-9]+$/ && $2 != "verr" && $2 != "verw" {
        n++; crate = fn; sub(/^</, "", crate); sub(/::.*/, "", crate); sub(/^_*/, "", crate)
        if (crate ~ /_[0-9]+_[0-9]+_[0-9]+$/) crate = "tract-linalg-asm"
        if (!(fn in seen)) { seen[fn] = 1; fns[crate]++ }
        insns[crate]++
      }
      END {
        printf "%-18s %d VEX instructions in", bin, n
        for (c in fns) printf " %s (%d fn, %d insn)", c, fns[c], insns[c]
        printf "\n"
      }'
done

[ "$GLIBC_ONLY" = 1 ] && exit 0

# --- 2. no-AVX runs under qemu ------------------------------------------------------------------
command -v qemu-x86_64 >/dev/null 2>&1 || {
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq qemu-user >/dev/null
}
QEMU=(qemu-x86_64 -cpu "$QCPU")
echo
echo "== $(qemu-x86_64 --version | head -1), -cpu $QCPU"

# qemu must really refuse AVX for this to prove anything: an AVX instruction has to trap.
TOOLS="${NAO_TOOLS_DIR:-$HOME/.cache/refsense-nao}"
ZIG_DIR="$("$TOOLS/zig-venv/bin/python" -c 'import ziglang, os; print(os.path.dirname(ziglang.__file__))')"
cat >"$WORK/avx.c" <<'EOF'
int main(void) { __asm__ volatile("vxorps %%ymm0, %%ymm0, %%ymm0" ::: "xmm0"); return 0; }
EOF
"$ZIG_DIR/zig" cc -target x86_64-linux-gnu.2.17 -O1 -o "$WORK/avx" "$WORK/avx.c"
set +e
"${QEMU[@]}" "$WORK/avx" 2>/dev/null
trap_rc=$?
qemu-x86_64 -cpu max "$WORK/avx"
max_rc=$?
set -e
echo "one AVX instruction: exit $trap_rc under -cpu $QCPU (132 = SIGILL), exit $max_rc under -cpu max"
[ "$trap_rc" = 132 ] || { echo "nao-check: qemu did not trap AVX" >&2; exit 1; }
"${QEMU[@]}" /bin/true 2>&1 | grep -i warning || true

# The client library on that CPU: a C program built for glibc 2.17 against its header and .so.
cat >"$WORK/abi.c" <<'EOF'
#include <stdio.h>
#include "refsense_client.h"
int main(void) {
  uint32_t v = refsense_client_abi_version();
  printf("librefsense_client.so: ABI %u (header %u)\n", v, REFSENSE_CLIENT_ABI_VERSION);
  return v == REFSENSE_CLIENT_ABI_VERSION ? 0 : 1;
}
EOF
"$ZIG_DIR/zig" cc -target x86_64-linux-gnu.2.17 -O1 -Wall -Werror -I shared/client/include \
  -o "$WORK/abi" "$WORK/abi.c" -L"$B" -lrefsense_client
LD_LIBRARY_PATH="$B" "${QEMU[@]}" "$WORK/abi" || { echo "nao-check: the client library failed under qemu" >&2; exit 1; }

NATIVE_BIN="$B"
EMU_BIN="$B"
# the NAO's 1x1 convs (refsense's int16 kernels, picked there for want of FMA) natively too
PAIR_POINTWISE=refsense
# shellcheck source=lib/emulated-runs.sh
source scripts/lib/emulated-runs.sh
run_detect_pairs

[ "$COST" = 1 ] || exit 0

# --- 3. instructions per frame under the no-AVX CPU ---------------------------------------------
cost_report "-cpu $QCPU"
