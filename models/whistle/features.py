"""Numpy mirror of the whistle feature contract (FEATURES.md).

48 kHz, periodic Hann window N=1024, hop 512, no padding, 513 rfft bins,
dB re full scale (mag * 2/512, floor 1e-10), per-frame max-relative 80 dB
range clamped to [0, 1].

Resampling of non-48 kHz input uses scipy's polyphase resampler; the Rust side
uses a rubato sinc resampler, so features of resampled audio agree closely
but not bit-exactly (features of native 48 kHz audio agree to float rounding).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

SAMPLE_RATE = 48_000
WINDOW = 1024
HOP = 512
BINS = WINDOW // 2 + 1  # 513
BIN_HZ = SAMPLE_RATE / WINDOW  # 46.875
DB_RANGE = 80.0


def hann_periodic(n: int = WINDOW) -> np.ndarray:
    k = np.arange(n, dtype=np.float64)
    return 0.5 - 0.5 * np.cos(2.0 * np.pi * k / n)


_WIN = hann_periodic()


def resample_to_48k(x: np.ndarray, sr: int) -> np.ndarray:
    """Resample a 1-D float signal from `sr` to 48 kHz (polyphase, Kaiser)."""
    if sr == SAMPLE_RATE:
        return x.astype(np.float64, copy=False)
    from scipy.signal import resample_poly

    frac = Fraction(SAMPLE_RATE, int(sr)).limit_denominator(10_000)
    return resample_poly(x.astype(np.float64), frac.numerator, frac.denominator)


def n_frames(n_samples: int) -> int:
    return 0 if n_samples < WINDOW else 1 + (n_samples - WINDOW) // HOP


def frame_signal(x: np.ndarray) -> np.ndarray:
    """[n_frames, 1024] view of x: frame k covers samples [k*HOP, k*HOP+WINDOW)."""
    n = n_frames(len(x))
    if n == 0:
        return np.zeros((0, WINDOW), dtype=x.dtype)
    idx = np.arange(WINDOW)[None, :] + HOP * np.arange(n)[:, None]
    return x[idx]


def db_spectrum(x: np.ndarray) -> np.ndarray:
    """dBFS magnitude spectrum per frame, [n_frames, 513] float64."""
    frames = frame_signal(np.asarray(x, dtype=np.float64))
    spec = np.fft.rfft(frames * _WIN[None, :], axis=1)
    mag = np.sqrt(spec.real**2 + spec.imag**2)
    return 20.0 * np.log10(np.maximum(mag * (2.0 / 512.0), 1e-10))


def normalise_db(db: np.ndarray) -> np.ndarray:
    m = db.max(axis=-1, keepdims=True)
    return np.clip((db - m + DB_RANGE) / DB_RANGE, 0.0, 1.0)


def features(x: np.ndarray, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Model input features for a mono signal: f32 [n_frames, 513]."""
    x = resample_to_48k(np.asarray(x), sr)
    return normalise_db(db_spectrum(x)).astype(np.float32)


def frame_times(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(start_s, end_s) of each frame at 48 kHz."""
    k = np.arange(n)
    start = k * HOP / SAMPLE_RATE
    return start, start + WINDOW / SAMPLE_RATE


def read_wav(path: str) -> tuple[np.ndarray, int]:
    """Read a WAV as float in [-1, 1], shape [samples, channels]."""
    import soundfile as sf

    data, sr = sf.read(path, dtype="float64", always_2d=True)
    return data, int(sr)


def file_features(path: str, channel: int = 0) -> np.ndarray:
    data, sr = read_wav(path)
    return features(data[:, channel], sr)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description="compute whistle features of a WAV")
    ap.add_argument("wav")
    ap.add_argument("--channel", type=int, default=0)
    ap.add_argument("--out", help="write raw little-endian f32 [n,513]")
    a = ap.parse_args()
    f = file_features(a.wav, a.channel)
    print(f"{a.wav}: {f.shape[0]} frames x {f.shape[1]} bins")
    if a.out:
        f.astype("<f4").tofile(a.out)
