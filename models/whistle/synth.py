"""Deterministic synthetic whistle / hard-negative generator (48 kHz).

Everything is driven by a numpy Generator seeded per clip (seed, index), so a
given (seed, index, assets) always yields the same audio and labels.

Assets (never committed; see README "Data recipe"):
  * real noise beds: segments of the TRAIN-split runswift2015 clips that hold
    no whistle (gear_only / none clips, and the part of whistle clips before
    the labelled whistle minus 0.15 s, with 'ignore' spans removed);
  * tuxfootball (Debian, GPL-2+) crowd recordings crowdcheer/crowdooh/crowdboo
    and the two music tracks, as noise beds;
  * espeak-ng utterances (made by `python synth.py prepare`), as speech,
    children (pitched/resampled up) and babble.

Sounds synthesised from physics:
  * pea whistle: carrier f0 2.3-4.2 kHz toggling between two pitches
    (step 40-250 Hz) at a 20-40 Hz trill rate with 20-70 % AM, slow drift,
    attack glide up 3-12 % over 20-80 ms, harmonics 20-40 dB down, breath
    noise around f0 and 2 f0;
  * pealess whistle: 2-3 detuned partials, same envelope/harmonics/breath;
  * hard negatives: human whistling (1-2.4 kHz, ~5 Hz vibrato, melody),
    constant beeps (incl. 2-4 kHz), robot gear whine 1.9-2.25 kHz with
    harmonics and footstep clicks, claps, music-like chords, speech/children/
    babble (espeak-ng), crowd beds.
  * channel: room reverb (exponential-decay noise IR), mic band 100 Hz-10 kHz,
    optional hard clipping.
"""

from __future__ import annotations

import glob
import os
import subprocess
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, fftconvolve, sosfilt

SR = 48_000
CLIP_S = 2.0

_SOS_MIC = butter(4, [100, 10_000], btype="bandpass", fs=SR, output="sos")


def _bp(lo, hi, order=2):
    return butter(order, [lo, hi], btype="bandpass", fs=SR, output="sos")


# --------------------------------------------------------------------------- assets

SPEECH_TEXTS = [
    "the ball is out, throw in for the blue team", "goal! what a shot from the striker",
    "referee, that was a foul", "come on robots, kick the ball",
    "half time is over, players get ready", "penalty kick for the red team",
    "one two three four five six seven", "wow look at that robot fall down",
    "yes yes yes go go go", "hello everyone and welcome to robocup",
    "can you hear me over there", "the keeper saves it again",
    "move to the left side, quickly", "this is the final match of the day",
    "oh no, the robot is walking the wrong way", "let's go team, let's go",
    "i think it is ready now", "set, playing, finished", "ha ha ha that was funny",
    "where is the ball now",
]
SPEECH_VOICES = ["en", "en+f2", "en+f3", "en+f4", "en+m3", "en+m7", "de", "de+f2", "fr+f3",
                 "es", "pt+f4", "en-us+f5", "zh", "ja"]


def prepare_speech(out_dir: str, seed: int = 7) -> None:
    """Render 60 espeak-ng utterances (deterministic voice/pitch/speed choice)."""
    import random

    os.makedirs(out_dir, exist_ok=True)
    rnd = random.Random(seed)
    n = 0
    for t in SPEECH_TEXTS:
        for _ in range(3):
            v = rnd.choice(SPEECH_VOICES)
            p = rnd.randint(20, 99)
            s = rnd.randint(120, 220)
            subprocess.run(["espeak-ng", "-v", v, "-p", str(p), "-s", str(s), "-w",
                            os.path.join(out_dir, f"s{n:03d}.wav"), t],
                           check=True, stderr=subprocess.DEVNULL)
            n += 1


def _load_48k(path: str) -> np.ndarray:
    import soundfile as sf
    from features import resample_to_48k

    x, sr = sf.read(path, dtype="float64", always_2d=True)
    x = x.mean(axis=1)
    return resample_to_48k(x, sr)


@dataclass
class Assets:
    nao_beds: list = field(default_factory=list)  # real NAO no-whistle segments
    crowd: list = field(default_factory=list)
    music: list = field(default_factory=list)
    speech: list = field(default_factory=list)

    @staticmethod
    def load(tux_sound_dir: str, speech_dir: str, nao_segments: list | None = None) -> "Assets":
        a = Assets()
        for n in ["crowdcheer.wav", "crowdooh.wav", "crowdboo.wav"]:
            p = os.path.join(tux_sound_dir, n)
            if os.path.exists(p):
                a.crowd.append(_load_48k(p))
        for n in ["ingame.ogg", "titlemusic.ogg"]:
            p = os.path.join(tux_sound_dir, n)
            if os.path.exists(p):
                try:
                    a.music.append(_load_48k(p))
                except Exception:  # libsndfile without vorbis
                    pass
        for p in sorted(glob.glob(os.path.join(speech_dir, "*.wav"))):
            a.speech.append(_load_48k(p))
        a.nao_beds = [s for s in (nao_segments or []) if len(s) >= 4096]
        return a


# --------------------------------------------------------------------------- helpers

def _norm(x):
    return x / (np.sqrt(np.mean(x**2)) + 1e-12)


def _crop_loop(rng, src, n):
    """Random n-sample excerpt of src, looping (with crossfade) if src is short."""
    if len(src) >= n:
        s = rng.integers(0, len(src) - n + 1)
        return src[s:s + n].copy()
    out = np.zeros(n)
    pos = 0
    fade = min(512, len(src) // 4)
    while pos < n:
        s = rng.integers(0, max(1, len(src) // 2))
        seg = src[s:].copy()
        if fade > 0:
            seg[:fade] *= np.linspace(0, 1, fade)
            seg[-fade:] *= np.linspace(1, 0, fade)
        m = min(len(seg), n - pos)
        out[pos:pos + m] += seg[:m]
        pos += max(m - fade, 1)
    return out


def _envelope(rng, n, attack_s=None, release_s=None):
    a = int(SR * (attack_s if attack_s is not None else rng.uniform(0.005, 0.04)))
    r = int(SR * (release_s if release_s is not None else rng.uniform(0.02, 0.08)))
    a = max(1, min(a, n // 3))
    r = max(1, min(r, n // 3))
    e = np.ones(n)
    e[:a] = np.linspace(0, 1, a) ** 1.5
    e[-r:] = np.linspace(1, 0, r) ** 2
    return e


def _smooth_noise(rng, n, rate_hz):
    """Low-pass random walk with about `rate_hz` bandwidth, unit std."""
    k = max(2, int(n * rate_hz / SR) + 2)
    pts = rng.standard_normal(k)
    return np.interp(np.linspace(0, k - 1, n), np.arange(k), pts)


def _osc(freq_hz):
    return np.cos(2 * np.pi * np.cumsum(freq_hz) / SR)


def reverb(rng, x, rt60=None, wet=None):
    rt60 = rt60 if rt60 is not None else rng.uniform(0.08, 0.6)
    wet = wet if wet is not None else rng.uniform(0.05, 0.5)
    n = int(SR * min(rt60, 0.6))
    t = np.arange(n) / SR
    ir = rng.standard_normal(n) * np.exp(-6.9 * t / rt60)
    ir[0] = 0
    ir /= np.sqrt(np.sum(ir**2)) + 1e-12
    y = fftconvolve(x, ir)[: len(x)]
    return (1 - wet) * x + wet * y * (np.sqrt(np.mean(x**2)) / (np.sqrt(np.mean(y**2)) + 1e-12))


# --------------------------------------------------------------------------- whistles

def whistle(rng, dur_s, f0=None, kind=None):
    """One referee whistle of dur_s seconds (unit RMS, before channel)."""
    n = int(dur_s * SR)
    f0 = f0 if f0 is not None else rng.uniform(2300, 4200)
    kind = kind or rng.choice(["pea", "pea", "pealess"])
    t = np.arange(n) / SR
    drift = 1 + rng.uniform(0.002, 0.02) * _smooth_noise(rng, n, 3)
    glide_s = rng.uniform(0.02, 0.08)
    glide = 1 - rng.uniform(0.03, 0.12) * np.exp(-t / (glide_s / 3))
    base = f0 * drift * glide
    if kind == "pea":
        rate = rng.uniform(20, 40) * (1 + 0.1 * _smooth_noise(rng, n, 2))
        phase = 2 * np.pi * np.cumsum(rate) / SR
        sq = np.tanh(rng.uniform(1.5, 6) * np.sin(phase))  # soft two-state toggle
        step = rng.uniform(40, 250)
        freq = base + 0.5 * step * sq
        am_depth = rng.uniform(0.2, 0.7)
        am = 1 - am_depth * 0.5 * (1 + np.sin(phase + rng.uniform(0, 2 * np.pi)))
        partials = [(1.0, 1.0)]
    else:
        freq = base
        am = 1 + rng.uniform(0, 0.15) * _smooth_noise(rng, n, 8)
        k = int(rng.integers(2, 4))
        partials = [(1.0, 1.0)] + [(1 + rng.uniform(-0.06, 0.06), rng.uniform(0.3, 1.0))
                                   for _ in range(k - 1)]
    y = np.zeros(n)
    for ratio, amp in partials:
        fr = freq * ratio
        y += amp * _osc(fr)
        for h in (2, 3):
            if h * fr.max() < 11_000:
                g = 10 ** (-rng.uniform(20, 40) / 20) if h == 2 else 10 ** (-rng.uniform(30, 50) / 20)
                y += amp * g * _osc(h * fr)
    y *= am
    # breath noise around f0 and 2 f0
    br = rng.standard_normal(n)
    b1 = sosfilt(_bp(f0 * 0.85, min(f0 * 1.15, 11_000)), br)
    b2 = sosfilt(_bp(min(f0 * 1.8, 10_000), min(f0 * 2.2, 11_500)), br)
    bl = 10 ** (-rng.uniform(12, 35) / 20)
    y = _norm(y) + bl * (_norm(b1) + 0.3 * _norm(b2))
    return _norm(y * _envelope(rng, n))


# --------------------------------------------------------------------------- negatives

def human_whistling(rng, dur_s):
    n = int(dur_s * SR)
    notes = int(rng.integers(1, 6))
    f = np.repeat(rng.uniform(1000, 2400, notes), int(np.ceil(n / notes)))[:n]
    f = np.convolve(f, np.ones(800) / 800, mode="same")
    f[:400] = f[400]
    f[-400:] = f[-401]
    t = np.arange(n) / SR
    vib = 1 + rng.uniform(0.01, 0.04) * np.sin(2 * np.pi * rng.uniform(4, 6.5) * t)
    y = _osc(f * vib) + 10 ** (-rng.uniform(25, 40) / 20) * _osc(2 * f * vib)
    y = _norm(y) + 10 ** (-rng.uniform(10, 25) / 20) * _norm(sosfilt(_bp(800, 3000), rng.standard_normal(n)))
    return _norm(y * _envelope(rng, n, 0.05, 0.08))


def beep(rng, dur_s):
    n = int(dur_s * SR)
    f = rng.choice([rng.uniform(400, 2000), rng.uniform(2000, 4000), rng.uniform(2000, 4000)])
    y = _osc(np.full(n, f))
    if rng.random() < 0.3:  # square-ish buzzer: odd harmonics
        y = np.tanh(3 * y)
    return _norm(y * _envelope(rng, n, 0.003, 0.005))


def gear_whine(rng, n):
    f0 = rng.uniform(1900, 2250)
    f = f0 * (1 + rng.uniform(0.002, 0.02) * _smooth_noise(rng, n, rng.uniform(0.5, 5)))
    y = _osc(f)
    for h in (2, 3):
        y += 10 ** (-rng.uniform(6, 25) / 20) * _osc(h * f + rng.uniform(0, 3))
    y += 10 ** (-rng.uniform(10, 20) / 20) * _osc(0.5 * f)  # sub-harmonic (gear mesh)
    am = 1 + rng.uniform(0.1, 0.6) * _smooth_noise(rng, n, rng.uniform(1, 10))
    y *= np.clip(am, 0.05, None)
    # on/off (walking starts and stops)
    if rng.random() < 0.5:
        s = int(rng.integers(0, n // 2))
        e = int(rng.integers(s + n // 4, n + 1))
        g = np.zeros(n)
        g[s:e] = _envelope(rng, e - s, 0.03, 0.05)
        y *= g
    return _norm(y)


def footsteps(rng, n):
    y = np.zeros(n)
    period = int(SR * rng.uniform(0.25, 0.6))
    pos = int(rng.integers(0, period))
    while pos < n:
        m = int(SR * rng.uniform(0.01, 0.04))
        m = min(m, n - pos)
        burst = rng.standard_normal(m) * np.exp(-np.arange(m) / (SR * rng.uniform(0.002, 0.01)))
        y[pos:pos + m] += burst * rng.uniform(0.5, 1.0)
        pos += period + int(rng.integers(-period // 10, period // 10 + 1))
    return _norm(sosfilt(_bp(200, 8000), y))


def claps(rng, n):
    y = np.zeros(n)
    k = int(rng.integers(1, 12))
    for _ in range(k):
        pos = int(rng.integers(0, n - 2000))
        m = int(SR * rng.uniform(0.01, 0.03))
        burst = rng.standard_normal(m) * np.exp(-np.arange(m) / (SR * rng.uniform(0.003, 0.012)))
        y[pos:pos + m] += burst
    return _norm(sosfilt(_bp(800, 6000), y))


def chord(rng, dur_s):
    n = int(dur_s * SR)
    root = rng.uniform(150, 900)
    chords = [[1, 5 / 4, 3 / 2], [1, 6 / 5, 3 / 2], [1, 5 / 4, 3 / 2, 15 / 8], [1, 4 / 3, 5 / 3]]
    ratios = chords[int(rng.integers(0, len(chords)))]
    y = np.zeros(n)
    for r in ratios:
        f = root * r
        for h in range(1, 9):
            if h * f < 10_000:
                y += (0.6 ** (h - 1)) * _osc(np.full(n, h * f * (1 + rng.uniform(-0.002, 0.002))))
    return _norm(y * _envelope(rng, n, 0.01, 0.1))


def speech(rng, assets, n, child=False):
    src = assets.speech[int(rng.integers(0, len(assets.speech)))]
    if child:  # resample-based shift up (f0 and formants) by 1.25-1.7
        r = rng.uniform(1.25, 1.7)
        idx = np.arange(0, len(src) - 1, r)
        src = np.interp(idx, np.arange(len(src)), src)
    y = _crop_loop(rng, src, n) if len(src) < n else src[:n]
    out = np.zeros(n)
    s = int(rng.integers(0, max(1, n - len(y) + 1)))
    out[s:s + len(y)] = y[: n - s]
    return _norm(out) if np.any(out) else out


def babble(rng, assets, n):
    y = np.zeros(n)
    for _ in range(int(rng.integers(3, 8))):
        src = assets.speech[int(rng.integers(0, len(assets.speech)))]
        if rng.random() < 0.4:
            r = rng.uniform(1.2, 1.6)
            src = np.interp(np.arange(0, len(src) - 1, r), np.arange(len(src)), src)
        y += rng.uniform(0.3, 1.0) * _norm(_crop_loop(rng, src, n))
    return _norm(y)


# --------------------------------------------------------------------------- clips

def _bed(rng, assets, n):
    y = np.zeros(n)
    kinds = []
    choices = ["pink"] + (["nao"] * 3 if assets.nao_beds else []) + (["crowd"] * 2 if assets.crowd else []) \
        + (["music"] if assets.music else [])
    for _ in range(int(rng.integers(1, 3))):
        k = choices[int(rng.integers(0, len(choices)))]
        kinds.append(str(k))
        if k == "pink":
            w = np.fft.rfft(rng.standard_normal(n))
            fr = np.maximum(np.fft.rfftfreq(n, 1 / SR), 20)
            w /= fr ** rng.uniform(0.3, 1.0)
            src = np.fft.irfft(w, n)
        elif k == "nao":
            src = _crop_loop(rng, assets.nao_beds[int(rng.integers(0, len(assets.nao_beds)))], n)
        elif k == "crowd":
            src = _crop_loop(rng, assets.crowd[int(rng.integers(0, len(assets.crowd)))], n)
        else:
            src = _crop_loop(rng, assets.music[int(rng.integers(0, len(assets.music)))], n)
        y += rng.uniform(0.3, 1.0) * _norm(src)
    return _norm(y), kinds


NEG_KINDS = ["speech", "child", "babble", "human_whistling", "beep", "gear", "claps", "chord", "footsteps"]


def make_clip(seed: int, index: int, assets: Assets, p_whistle: float = 0.5):
    """Returns (audio float64 [n] at 48 kHz, whistle intervals [(s,e)], meta dict)."""
    rng = np.random.default_rng([seed, index])
    n = int(CLIP_S * SR)
    bed, bed_kinds = _bed(rng, assets, n)
    bed_level = 10 ** (rng.uniform(-55, -20) / 20)
    y = bed * bed_level
    meta = {"bed": bed_kinds, "neg": [], "whistles": []}
    # hard negatives
    for _ in range(int(rng.integers(0, 4))):
        k = NEG_KINDS[int(rng.integers(0, len(NEG_KINDS)))]
        if k in ("speech", "child") and not assets.speech:
            continue
        if k == "babble" and not assets.speech:
            continue
        dur = rng.uniform(0.1, 1.5)
        if k == "speech":
            s = speech(rng, assets, n)
        elif k == "child":
            s = speech(rng, assets, n, child=True)
        elif k == "babble":
            s = babble(rng, assets, n)
        elif k == "gear":
            s = gear_whine(rng, n) + rng.uniform(0, 0.8) * footsteps(rng, n)
        elif k == "footsteps":
            s = footsteps(rng, n)
        elif k == "claps":
            s = claps(rng, n)
        else:
            gen = {"human_whistling": human_whistling, "beep": beep, "chord": chord}[k]
            seg = gen(rng, dur)
            s = np.zeros(n)
            p = int(rng.integers(0, n - len(seg) + 1))
            s[p:p + len(seg)] = seg
        snr = rng.uniform(-5, 25)
        s = reverb(rng, s) if rng.random() < 0.5 else s
        y += s * bed_level * 10 ** (snr / 20)
        meta["neg"].append(k)
    # whistles
    ivs = []
    wsum = np.zeros(n)
    if rng.random() < p_whistle:
        for _ in range(int(rng.integers(1, 3))):
            dur = rng.uniform(0.15, 1.6)
            st = rng.uniform(-0.2, CLIP_S - 0.1)
            w = whistle(rng, dur)
            w = reverb(rng, w) if rng.random() < 0.7 else w
            s0 = int(st * SR)
            a, b = max(0, s0), min(n, s0 + len(w))
            if b - a < int(0.06 * SR):
                continue
            seg = np.zeros(n)
            seg[a:b] = w[a - s0:b - s0]
            snr = rng.uniform(-12, 30)
            wsum += seg * bed_level * 10 ** (snr / 20)
            ivs.append((a / SR, b / SR))
            meta["whistles"].append(round(snr, 1))
    meta["frame_snr_db"] = local_snr_db(wsum, y) if ivs else None
    y = sosfilt(_SOS_MIC, y + wsum)
    # overall level and optional clipping
    peak = np.max(np.abs(y)) + 1e-12
    target = rng.uniform(0.05, 0.9)
    if rng.random() < 0.2:
        target = rng.uniform(1.2, 4.0)
    y = np.clip(y * target / peak, -1, 1)
    y = np.round(y * 32767) / 32768  # 16-bit quantisation like the NAO clips
    return y, sorted(ivs), meta


def local_snr_db(whistle_sig, rest):
    """Per-frame SNR of the whistle in its own spectral lines.

    For each frame: the bins where the whistle-only spectrum is within 10 dB of
    its frame maximum; SNR = whistle energy / other-sound energy in those bins.
    Used to drop synthetic whistle frames that are buried (not audible in the
    spectrum) from training instead of teaching the model to guess.
    """
    from features import frame_signal, hann_periodic

    win = hann_periodic()
    W = np.abs(np.fft.rfft(frame_signal(whistle_sig) * win, axis=1)) ** 2
    R = np.abs(np.fft.rfft(frame_signal(rest) * win, axis=1)) ** 2
    sel = W >= W.max(axis=1, keepdims=True) * 0.1
    ws = (W * sel).sum(axis=1)
    rs = (R * sel).sum(axis=1)
    return 10 * np.log10((ws + 1e-20) / (rs + 1e-20))


def frame_overlap(ivs, n_frames, offset_s=0.0):
    """Fraction of each frame window (1024 samples at 48 kHz) covered by intervals."""
    from features import HOP, WINDOW

    s = (np.arange(n_frames) * HOP) / SR + offset_s
    e = s + WINDOW / SR
    cov = np.zeros(n_frames)
    for a, b in ivs:
        cov += np.clip(np.minimum(e, b) - np.maximum(s, a), 0, None)
    return np.clip(cov / (WINDOW / SR), 0, 1)


def main():
    import argparse

    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("prepare", help="render espeak-ng speech assets")
    p.add_argument("--speech-dir", default="/root/work-whistle/speech")
    p = sub.add_parser("demo", help="write a few synthetic clips as WAV")
    p.add_argument("--out", default="/root/work-whistle/synth-demo")
    p.add_argument("--tux", default="/root/work-whistle/tux/usr/share/games/tuxfootball/sound")
    p.add_argument("--speech-dir", default="/root/work-whistle/speech")
    p.add_argument("-n", type=int, default=8)
    a = ap.parse_args()
    if a.cmd == "prepare":
        prepare_speech(a.speech_dir)
    else:
        import soundfile as sf

        assets = Assets.load(a.tux, a.speech_dir)
        os.makedirs(a.out, exist_ok=True)
        for i in range(a.n):
            y, ivs, meta = make_clip(1, i, assets)
            sf.write(os.path.join(a.out, f"clip{i:02d}.wav"), y, SR, subtype="PCM_16")
            print(i, ivs, meta)


if __name__ == "__main__":
    main()
