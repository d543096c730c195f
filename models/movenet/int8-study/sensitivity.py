#!/usr/bin/env python3
"""One 1x1 conv at a time in simulated 8 bits (REFSENSE_SIM8C with REFSENSE_SIM8_SEL), the rest in
the shipped int16: the mean keypoint distance to tract's f32 over the 27 real images.

usage: sensitivity.py BINARY SIM8C_VALUE   (e.g. 63,255,2: weights +-63, activations 255 levels,
                                             one scale per tensor, as SSSE3's pmaddubsw needs)
"""
import os, subprocess, sys

sys.path.insert(0, os.path.dirname(__file__))
from compare import detect, score  # noqa: E402

CONVS = 46  # refsense Pointwise calls per MoveNet frame (REFSENSE_SIM8_LOG=1 lists them)


def main():
    binary, value = sys.argv[1], sys.argv[2]
    ref = detect(binary, "tract")
    for i in range(CONVS):
        env = {"REFSENSE_SIM8C": value, "REFSENSE_SIM8_SEL": f"{CONVS},{i}"}
        mean, _, _, _ = score(detect(binary, "refsense", env), ref)
        print(f"{i} {mean:.3f}", flush=True)


if __name__ == "__main__":
    main()
