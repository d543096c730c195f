#!/usr/bin/env bash
# Where a gesture frame's instructions go on the NAO's SSE path: `pose-inference detect` of the
# NAO build (scripts/nao-build.sh) under qemu-x86_64 with a Silvermont-like CPU, on 1 image and
# on 2 copies of it; qemu's exec trace (as nao-check.sh --cost) with each translation block's
# symbol. Per frame = the difference (start-up and model loading cancel), per symbol, largest
# first. ~10-20 minutes.
#
#   scripts/nao-profile.sh [image]        # default: the letterboxed reference frame
#   REFSENSE_POINTWISE=tract scripts/nao-profile.sh   # with tract's f32 1x1 convs
# Environment: NAO_TARGET_DIR (as nao-build.sh), NAO_QEMU_CPU (default Westmere,+movbe,+rdrand),
# PROFILE_TOP (rows, default 25).
set -euo pipefail
cd "$(dirname "$0")/.."

B="${NAO_TARGET_DIR:-$HOME/.cache/refsense-nao-target}/x86_64-unknown-linux-gnu/release"
QCPU="${NAO_QEMU_CPU:-Westmere,+movbe,+rdrand}"
IMG="${1:-models/movenet/testdata/pose2sim_cam01_f010_lb192.png}"
[ -x "$B/pose-inference" ] || { echo "nao-profile: $B/pose-inference missing: run scripts/nao-build.sh" >&2; exit 1; }
[ -f "$IMG" ] || { echo "nao-profile: $IMG: no such image" >&2; exit 1; }
command -v qemu-x86_64 >/dev/null || { echo "nao-profile: qemu-x86_64 missing (scripts/nao-check.sh installs qemu-user)" >&2; exit 1; }
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

per_symbol() { # out images...: "count symbol" lines, and "TOTAL count"
  local out=$1
  shift
  qemu-x86_64 -cpu "$QCPU" -d in_asm,exec,nochain "$B/pose-inference" \
    --movenet models/movenet/movenet-singlepose-lightning-v4.onnx \
    --gesture-model models/gesture/gesture-mlp.onnx detect "$@" 2>&1 >/dev/null | mawk '
    /^IN:/ { tb = 1; pc = ""; sym = $2; next }
    tb && /^0x[0-9a-f]+:/ { if (pc == "") { pc = substr($1, 1, length($1) - 1); sub(/^0x0*/, "", pc); k = 0 } k++; next }
    tb && !/^0x/ { if (pc != "") { size[pc] = k; symof[pc] = sym }; tb = 0 }
    /^Trace / { p = $4; sub(/^\[[0-9a-f]+\//, "", p); sub(/\/.*/, "", p); sub(/^0*/, "", p); total += size[p]; per[symof[p]] += size[p] }
    END { printf "TOTAL %.0f\n", total; for (s in per) printf "%.0f %s\n", per[s], s }' >"$out"
}

echo "== pose-inference detect under qemu -cpu $QCPU, REFSENSE_POINTWISE=${REFSENSE_POINTWISE:-auto}: $IMG x1, x2" >&2
per_symbol "$WORK/one" "$IMG"
per_symbol "$WORK/two" "$IMG" "$IMG"
python3 - "$WORK/one" "$WORK/two" "${PROFILE_TOP:-25}" <<'PY'
import re, sys
def load(path):
    counts = {}
    for line in open(path):
        n, _, sym = line.rstrip("\n").partition(" ")
        if n == "TOTAL":
            counts["TOTAL"] = int(sym)
        else:
            counts[sym] = counts.get(sym, 0) + int(n)
    return counts
one, two, top = load(sys.argv[1]), load(sys.argv[2]), int(sys.argv[3])
frame = {s: two.get(s, 0) - one.get(s, 0) for s in set(one) | set(two)}
print(f"instructions per gesture frame: {frame.pop('TOTAL'):,}")
def short(sym):  # a legacy-mangled Rust symbol's path without its hash; "(no symbol)": libc, ld.so
    if not sym.startswith("_ZN"):
        return sym or "(no symbol)"
    parts, i = [], 3
    while i < len(sym) and sym[i].isdigit():
        j = i
        while sym[j].isdigit():
            j += 1
        n = int(sym[i:j])
        parts.append(sym[j:j + n])
        i = j + n
    if parts and re.fullmatch(r"h[0-9a-f]{16}", parts[-1]):
        parts.pop()
    names = "::".join(parts)
    for code, ch in (("$LT$", "<"), ("$GT$", ">"), ("$u20$", " "), ("$u7b$", "{"), ("$u7d$", "}"),
                     ("$C$", ","), ("$RF$", "&"), ("$LP$", "("), ("$RP$", ")"), ("..", "::")):
        names = names.replace(code, ch)
    return names
for sym, n in sorted(frame.items(), key=lambda kv: -kv[1])[:top]:
    print(f"{n / 1e6:9.2f} M  {short(sym)[:110]}")
PY
