#!/usr/bin/env python3
"""Keypoints of `pose-inference detect` with a simulated quantisation against tract's f32 kernels,
on every real image in models/movenet/testdata (the 27 of tests/detect_cli.rs).

usage: compare.py BINARY VAR VALUE [VALUE ...]
  BINARY  a pose-inference built from a checkout with sim.patch applied
  VAR     REFSENSE_SIM8 | REFSENSE_SIM8C | REFSENSE_BOUND6 (see README.md)
  VALUE   that variable's value for one run ("" = none: the int16 kernels as shipped)
Prints per run: the mean keypoint distance at 192x192 over all 17 keypoints, over the joints the
classifier uses (score >= 0.25 in tract's answer), the worst of those, and how many images changed
gesture or region.
"""
import glob, json, math, os, subprocess, sys

# run from a checkout's top level (models/movenet/testdata), or from beside this file
TESTDATA = next(p for p in ("models/movenet/testdata",
                            os.path.join(os.path.dirname(__file__), "..", "testdata"))
                if os.path.isdir(p))
IMAGES = sorted(
    p for d in ("", "kick_in_cam02") for p in glob.glob(os.path.join(TESTDATA, d, "*"))
    if p.endswith((".png", ".jpg")))


def detect(binary, pointwise, extra_env=None):
    env = dict(os.environ, REFSENSE_POINTWISE=pointwise, **(extra_env or {}))
    out = subprocess.run([binary, "detect", *IMAGES], env=env, capture_output=True, text=True,
                         check=True).stdout
    return [json.loads(line) for line in out.splitlines()]


def keypoint_px(a, b, k):
    side = max(a["roi"][2], a["roi"][3])
    (ax, ay, _), (bx, by, _) = a["keypoints"][k], b["keypoints"][k]
    return math.hypot(ax - bx, ay - by) * 192.0 / side


def score(ours, ref):
    s = n = used = used_n = 0
    worst = 0.0
    changed = 0
    for a, b in zip(ours, ref):
        changed += a["gesture"] != b["gesture"] or a["roi"] != b["roi"]
        for k in range(17):
            d = keypoint_px(a, b, k)
            s, n = s + d, n + 1
            if b["keypoints"][k][2] >= 0.25:
                used, used_n, worst = used + d, used_n + 1, max(worst, d)
    return s / n, used / used_n, worst, changed


def main():
    binary, var, values = sys.argv[1], sys.argv[2], sys.argv[3:]
    assert len(IMAGES) >= 25, IMAGES
    ref = detect(binary, "tract")
    for value in values:
        mean, used, worst, changed = score(
            detect(binary, "refsense", {var: value} if value else None), ref)
        print(f"{var}={value!r}: {len(IMAGES)} images, mean {mean:.3f} px, used joints "
              f"{used:.3f} px (worst {worst:.2f}), {changed} changed gesture or region", flush=True)


if __name__ == "__main__":
    main()
