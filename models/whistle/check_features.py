"""Compare features.py with the Rust `audio-feature extract` (FEATURES.md contract).

    python check_features.py [--bin PATH] WAV...

For each WAV: runs `audio-feature extract WAV --out tmp.f32` (layout frames x channels x 513,
little-endian f32) and compares with features.py per channel. Native 48 kHz files must agree
within 1e-4; resampled files (44.1 kHz, 48128 Hz) use different resamplers (rubato sinc vs
scipy polyphase) and are only reported.
"""
import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

import features as FE

DEFAULT_BIN = "/root/.cache/refsense-target/debug/audio-feature"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=DEFAULT_BIN)
    ap.add_argument("wavs", nargs="+")
    a = ap.parse_args()
    ok = True
    for w in a.wavs:
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "x.f32")
            r = subprocess.run([a.bin, "extract", w, "--out", out], capture_output=True, text=True)
            if r.returncode != 0:
                print(f"{w}: audio-feature failed: {r.stderr.strip()}")
                ok = False
                continue
            rust = np.fromfile(out, dtype="<f4")
        data, sr = FE.read_wav(w)
        ch = data.shape[1]
        rust = rust.reshape(-1, ch, FE.BINS)
        for c in range(ch):
            py = FE.features(data[:, c], sr)
            n = min(len(py), len(rust))
            err = float(np.abs(py[:n] - rust[:n, c]).max()) if n else float("nan")
            strict = sr == FE.SAMPLE_RATE
            good = (len(py) == len(rust)) and err < 1e-4
            if strict and not good:
                ok = False
            print(f"{w} ch{c} sr={sr}: frames py={len(py)} rust={len(rust)} max|diff|={err:.2e} "
                  f"{'OK' if good else ('MISMATCH' if strict else 'resampled: info only')}")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
