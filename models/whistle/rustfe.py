"""Features of real clips through the Rust feature code (`audio-feature extract`).

The robot's live path and `whistle-inference detect` compute features with the
Rust `refsense_dsp` STFT (rubato resampler for non-48 kHz input). Training and
evaluation on REAL clips use exactly that code: every real clip (and every
augmented variant of a real clip, written as a float WAV at the clip's own
sample rate) is passed to `audio-feature extract`, and the little-endian f32
output (frames x channels x 513) is cached under $RUST_FEATURE_CACHE, keyed by
the sha256 of the WAV bytes and of the binary.

Synthetic clips are generated at 48 kHz, where features.py equals the Rust
output within 1e-4 (check_features.py asserts this), so they keep the numpy mirror.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import tempfile

import numpy as np

BIN = os.environ.get("AUDIO_FEATURE_BIN", "/root/.cache/refsense-target/debug/audio-feature")
CACHE = os.environ.get("RUST_FEATURE_CACHE", "/root/work-whistle/rustfe")
BINS = 513
_bin_hash = None


def bin_sha256() -> str:
    global _bin_hash
    if _bin_hash is None:
        _bin_hash = hashlib.sha256(open(BIN, "rb").read()).hexdigest()
    return _bin_hash


def extract(path: str) -> np.ndarray:
    """Rust features of a WAV: f32 [frames, channels, 513] (cached)."""
    data = open(path, "rb").read()
    key = hashlib.sha256(data + bin_sha256().encode()).hexdigest()[:32]
    out = os.path.join(CACHE, key + ".f32")
    meta = os.path.join(CACHE, key + ".json")
    if not (os.path.exists(out) and os.path.exists(meta)):
        os.makedirs(CACHE, exist_ok=True)
        tmp = out + f".tmp{os.getpid()}"
        r = subprocess.run([BIN, "extract", path, "--out", tmp], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"audio-feature extract {path}: {r.stderr.strip()}")
        info = json.loads(r.stdout.strip().splitlines()[-1])
        os.replace(tmp, out)
        json.dump(info, open(meta, "w"))
    info = json.load(open(meta))
    x = np.fromfile(out, dtype="<f4").reshape(int(info["frames"]), int(info["channels"]), BINS)
    return x


def extract_array(x: np.ndarray, sr: int) -> np.ndarray:
    """Rust features of a float signal [samples] or [samples, ch] at rate sr (via a float32 WAV)."""
    import soundfile as sf

    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "a.wav")
        sf.write(p, np.asarray(x, dtype=np.float32), int(sr), subtype="FLOAT")
        return extract(p)
