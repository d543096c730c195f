# Shared by scripts/nao-check.sh (x86-64 without AVX) and scripts/robot-check.sh (arm64): the
# same `whistle-inference detect` and `pose-inference detect` runs natively and under qemu, their
# JSON compared, and guest instructions per whistle and gesture frame counted.
#
# The caller sets: QEMU (array: the emulator and its options), NATIVE_BIN (binaries run
# natively), EMU_BIN (binaries run under qemu), WORK (scratch dir), and runs from the repo root.

# A 4-channel 48 kHz scene (noise, a 3.2 kHz whistle 0.5-1.1 s), stdlib only.
make_wav() { # seconds path
  python3 - "$1" "$2" <<'PY'
import math, random, struct, sys, wave
secs, path = float(sys.argv[1]), sys.argv[2]
rate, ch = 48000, 4
rng = random.Random(7)
frames = bytearray()
for i in range(int(secs * rate)):
    t = i / rate
    w = 0.25 * math.sin(2 * math.pi * (3200 * t + 40 * math.sin(2 * math.pi * 6 * t))) if 0.5 <= t < 1.1 else 0.0
    for c in range(ch):
        frames += struct.pack("<h", int(max(-1, min(1, w + 0.02 * rng.gauss(0, 1))) * 32767))
with wave.open(path, "wb") as f:
    f.setnchannels(ch); f.setsampwidth(2); f.setframerate(rate); f.writeframes(bytes(frames))
PY
}

[ -f "$WORK/whistle-2s.wav" ] || make_wav 2 "$WORK/whistle-2s.wav"
[ -f "$WORK/whistle-4s.wav" ] || make_wav 4 "$WORK/whistle-4s.wav"

# The commands, without the binary's directory.
WH=(whistle-inference --model models/whistle/whistle-ckcnn-tiny.onnx detect --verbose)
PO=(pose-inference --movenet models/movenet/movenet-singlepose-lightning-v4.onnx
  --gesture-model models/gesture/gesture-mlp.onnx detect)
IMAGES=(models/movenet/testdata/astronaut.png models/movenet/testdata/pose2sim_cam01_f010.png
  models/movenet/testdata/pose2sim_cam01_f050.png models/movenet/testdata/pose2sim_cam01_f090.png)
WAVS=("$WORK/whistle-2s.wav")
for f in ../shared/data/whistle/runswift2015-robot-triggered/*/whistle_2015_07_20_070457.wav; do
  [ -f "$f" ] && WAVS+=("$f") && break # one real NAO clip when ../shared is there
done

run_pair() { # name tool args...: NATIVE_BIN/tool natively, EMU_BIN/tool under qemu
  local name=$1 tool=$2
  shift 2
  local t0 t1 t2
  t0=$(date +%s.%N)
  "$NATIVE_BIN/$tool" "$@" >"$WORK/$name.native.json" 2>"$WORK/$name.native.err"
  t1=$(date +%s.%N)
  "${QEMU[@]}" "$EMU_BIN/$tool" "$@" >"$WORK/$name.qemu.json" 2>"$WORK/$name.qemu.err"
  t2=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" -v c="$t2" -v n="$name" -v q="${QEMU[*]}" \
    'BEGIN { printf "%s: native %.2f s, %s %.2f s, both exit 0\n", n, b - a, q, c - b }'
}

run_detect_pairs() {
  run_pair whistle "${WH[@]}" "${WAVS[@]}"
  # Both pose runs take the same 1x1-conv kernels: PAIR_POINTWISE (nao-check: refsense's
  # int16 ones, what the NAO picks; natively `auto` would pick tract's f32 FMA kernels).
  REFSENSE_POINTWISE="${PAIR_POINTWISE:-auto}" run_pair pose "${PO[@]}" "${IMAGES[@]}"
  python3 - "$WORK" "${PAIR_POINTWISE:-auto}" <<'PY'
import json, math, sys
work, pointwise = sys.argv[1], sys.argv[2]
def lines(p):
    return [json.loads(l) for l in open(p) if l.strip()]
def walk(a, b, path, diffs):
    """Compares two JSON values: equal structure, strings and booleans; numbers -> diffs."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), f"{path}: keys differ"
        for k in a: walk(a[k], b[k], f"{path}.{k}", diffs)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b)): walk(x, y, f"{path}[{i}]", diffs)
    elif isinstance(a, bool) or isinstance(a, str) or a is None:
        assert a == b, f"{path}: {a!r} vs {b!r}"
    else:
        diffs.append((abs(a - b), path, a, b))
# The int16 1x1 convs round their inputs to integers: the last-bit differences between the
# native build's FMA kernels elsewhere in MoveNet and the NAO's SSE ones move an input across a
# rounding boundary now and then, so keypoints agree to hundredths of a pixel, not to 1e-3, and
# a near-tie of two heatmap cells can move one further. Checked then: the same words and
# decisions, scores and probabilities within 0.05, keypoints on average within 0.25 px of
# MoveNet's 192x192 input in every image (a broken kernel is off by tens of pixels).
int16 = pointwise == "refsense"
for name, tol in (("whistle", 1e-4), ("pose", 1e-3)):
    n, q = lines(f"{work}/{name}.native.json"), lines(f"{work}/{name}.qemu.json")
    assert len(n) == len(q) > 0, f"{name}: {len(n)} vs {len(q)} lines"
    diffs = []
    for a, b in zip(n, q):
        walk(a, b, a.get("file", a.get("image", "?")), diffs)
    worst = max(diffs) if diffs else (0, "-", 0, 0)
    exact = sum(d[0] == 0 for d in diffs)
    print(f"{name}: {len(n)} results, same structure, words and decisions; {len(diffs)} numbers, "
          f"{exact} bit-identical, max |native - qemu| = {worst[0]:.3g} at {worst[1]}")
    if name == "pose" and int16:
        for a, b in zip(n, q):
            scale = 192 / max(a["roi"][2], a["roi"][3])
            px = [math.dist(u[:2], v[:2]) * scale for u, v in zip(a["keypoints"], b["keypoints"])]
            score = max(abs(u[2] - v[2]) for u, v in zip(a["keypoints"], b["keypoints"]))
            mean = sum(px) / len(px)
            print(f"    {a['file']}: keypoints {mean:.3f} px apart on average at 192x192, "
                  f"{max(px):.3f} px at most; scores within {score:.3f}")
            assert mean <= 0.25 and score <= 0.05, f"{a['file']}: int16 paths differ"
            assert abs(a["probability"] - b["probability"]) <= 0.05, f"{a['file']}: probability"
    else:
        assert worst[0] <= tol * max(1.0, abs(worst[2])), f"{name}: difference above {tol}"
    for r in n:
        short = {k: v for k, v in r.items() if k not in ("keypoints",)}
        print("   ", json.dumps(short)[:220])
PY
}

# qemu logs each translation block when it is translated (-d in_asm: its guest instructions)
# and every time it runs (-d exec, with nochain so chained blocks are logged too). Executed
# instructions = sum over runs of the block's instruction count. Per frame = the difference
# between two inputs that differ only in their number of frames, divided by that difference
# (start-up and model loading cancel out).
count_insns() { # tool args... -> guest instructions executed by EMU_BIN/tool
  local tool=$1
  shift
  "${QEMU[@]}" -d in_asm,exec,nochain "$EMU_BIN/$tool" "$@" 2>&1 >/dev/null | mawk '
    /^IN:/ { tb = 1; pc = ""; next }
    tb && /^0x[0-9a-f]+:/ { if (pc == "") { pc = substr($1, 1, length($1) - 1); sub(/^0x0*/, "", pc); k = 0 } k++; next }
    tb && !/^0x/ { if (pc != "") size[pc] = k; tb = 0 }
    /^Trace / { p = $4; sub(/^\[[0-9a-f]+\//, "", p); sub(/\/.*/, "", p); sub(/^0*/, "", p); total += size[p] }
    END { printf "%.0f\n", total }'
}

cost_report() { # label
  echo
  echo "== guest instructions under $1 (qemu exec trace)"
  local w2 w4 p1 p3 t1 t3 LB=models/movenet/testdata/pose2sim_cam01_f010_lb192.png
  w2=$(count_insns "${WH[@]}" "$WORK/whistle-2s.wav")
  w4=$(count_insns "${WH[@]}" "$WORK/whistle-4s.wav")
  p1=$(count_insns "${PO[@]}" "$LB")
  p3=$(count_insns "${PO[@]}" "$LB" "$LB" "$LB")
  # the same build with tract's matrix kernels for the 1x1 convs, for the side-by-side figure
  t1=$(REFSENSE_POINTWISE=tract count_insns "${PO[@]}" "$LB")
  t3=$(REFSENSE_POINTWISE=tract count_insns "${PO[@]}" "$LB" "$LB" "$LB")
  python3 - "$w2" "$w4" "$p1" "$p3" "$t1" "$t3" <<'PY'
import sys
w2, w4, p1, p3, t1, t3 = map(int, sys.argv[1:])
frames = 2.0 * 48000 / 512          # 2 s more audio = 187.5 more feature frames (hop 512)
wf = (w4 - w2) / frames
gf = (p3 - p1) / 2
print(f"whistle detect, 2 s: {w2:,} / 4 s: {w4:,} -> {wf:,.0f} instructions per 4-channel frame "
      f"(WAV read + STFT of 4 channels + CKCNN on 4 channels + fusion)")
print(f"pose detect, 1 image: {p1:,} / 3 images: {p3:,} -> {gf:,.0f} instructions per gesture frame "
      f"(192x192 PNG decode + letterbox + MoveNet + features + MLP)")
tf = (t3 - t1) / 2
print(f"  the same with tract's kernels for the 1x1 convs (REFSENSE_POINTWISE=tract): 1 image {t1:,} / "
      f"3 images {t3:,} -> {tf:,.0f} per gesture frame; refsense's 1x1 convs take {gf / tf:.3f} of that")
PY
  # NAO_COST_VARIANTS: more settings to count the same way, side by side (space-separated
  # VAR=value, e.g. "REFSENSE_PAIRS=off")
  local v v1 v3
  for v in ${NAO_COST_VARIANTS:-}; do
    v1=$(export "$v"; count_insns "${PO[@]}" "$LB")
    v3=$(export "$v"; count_insns "${PO[@]}" "$LB" "$LB" "$LB")
    echo "  the same with $v: 1 image $v1 / 3 images $v3 -> $(( (v3 - v1) / 2 )) per gesture frame"
  done
}
