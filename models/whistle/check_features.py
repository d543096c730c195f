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


def check_synth(binary, n):
    """Synthetic clips are generated at 48 kHz and featurised by features.py during `train.py build`.
    Re-generate the first n (seed-determined) clips, write them as float WAVs, run the Rust extractor
    and compare with the CACHED training arrays ($WHISTLE_CACHE/synth_train.npz) within 1e-4."""
    import soundfile as sf

    import data as D
    import synth as S
    from train import CACHE, SEED_SYNTH_TRAIN

    z = np.load(os.path.join(CACHE, "synth_train.npz"))
    assets = S.Assets.load(D.TUX, D.SPEECH, D.nao_noise_segments(D.load_labels()))
    good = True
    for i in range(n):
        x, _, _ = S.make_clip(SEED_SYNTH_TRAIN, i, assets)
        with tempfile.TemporaryDirectory() as d:
            w, out = os.path.join(d, "s.wav"), os.path.join(d, "s.f32")
            sf.write(w, x.astype(np.float32), FE.SAMPLE_RATE, subtype="FLOAT")
            subprocess.run([binary, "extract", w, "--out", out], check=True, capture_output=True)
            rust = np.fromfile(out, dtype="<f4").reshape(-1, FE.BINS)
        cached = z["X"][z["G"] == i]
        err = float(np.abs(cached - rust).max()) if len(cached) == len(rust) else float("inf")
        g = err < 1e-4
        good &= g
        print(f"synth_train clip {i}: frames cached={len(cached)} rust={len(rust)} max|diff|={err:.2e} {'OK' if g else 'MISMATCH'}")
    return good


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=DEFAULT_BIN)
    ap.add_argument("--synth", type=int, default=0,
                    help="also check the first N synthetic TRAIN clips: cached training arrays vs Rust")
    ap.add_argument("wavs", nargs="*")
    a = ap.parse_args()
    ok = True
    if a.synth:
        ok &= check_synth(a.bin, a.synth)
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
