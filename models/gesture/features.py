"""Gesture feature vector from one COCO-17 skeleton. Exact definition: FEATURES.md.

Input: kp float array [17, 3] = (x, y, score) in any isotropic image coordinate system with
x to the right and y DOWN (e.g. source-image pixels, or MoveNet's normalised x, y times the
same factor). Output: float32 [20]. Pure numpy, float64 internally, written so it can be
transcribed line by line to Rust.
"""
import math

import numpy as np

# COCO-17 indices (MoveNet order)
NOSE, LEYE, REYE, LEAR, REAR = 0, 1, 2, 3, 4
LSHO, RSHO, LELB, RELB, LWRI, RWRI, LHIP, RHIP = 5, 6, 7, 8, 9, 10, 11, 12

SCORE_MIN = 0.25          # joint present iff score >= SCORE_MIN (and finite)
SHOULDER_TO_TORSO = 1.7   # torso length fallback = 1.7 * shoulder width when no hip is present
MIN_SCALE = 1e-6          # a torso length <= MIN_SCALE counts as "no scale"

FEATURE_NAMES = [
    "ang_lhip_lsho_lelb", "ang_rhip_rsho_relb", "ang_lsho_lelb_lwri", "ang_rsho_relb_rwri",
    "lwri_above_lsho", "rwri_above_rsho", "lwri_above_head", "rwri_above_head",
    "lwri_dx_lsho", "rwri_dx_rsho", "lelb_above_lsho", "relb_above_rsho",
    "p_lsho", "p_rsho", "p_lelb", "p_relb", "p_lwri", "p_rwri", "p_head", "p_hip",
]
N_FEATURES = len(FEATURE_NAMES)  # 20
ANGLE_ONLY = [0, 1, 2, 3]        # the paper's 4 angles (ablation)


def wrap_pi(t):
    """Wrap to (-pi, pi]. Input is a difference of two atan2 values, so in (-2pi, 2pi]."""
    if t > math.pi:
        t -= 2.0 * math.pi
    elif t <= -math.pi:
        t += 2.0 * math.pi
    return t


def joint_angle(a, b, c):
    """theta = atan2(C-B) - atan2(A-B), wrapped to (-pi, pi], divided by pi -> (-1, 1]."""
    t = math.atan2(c[1] - b[1], c[0] - b[0]) - math.atan2(a[1] - b[1], a[0] - b[0])
    return wrap_pi(t) / math.pi


def features(kp):
    kp = np.asarray(kp, dtype=np.float64)
    p = [bool(np.isfinite(kp[j]).all() and kp[j, 2] >= SCORE_MIN) for j in range(17)]
    xy = kp[:, :2]
    f = [0.0] * N_FEATURES

    # 0-3: the paper's joint angles
    for i, (a, b, c) in enumerate([(LHIP, LSHO, LELB), (RHIP, RSHO, RELB),
                                   (LSHO, LELB, LWRI), (RSHO, RELB, RWRI)]):
        if p[a] and p[b] and p[c]:
            f[i] = joint_angle(xy[a], xy[b], xy[c])

    # head point: nose, else mean of present eyes, else mean of present ears
    head = None
    if p[NOSE]:
        head = xy[NOSE]
    else:
        for group in ((LEYE, REYE), (LEAR, REAR)):
            pts = [xy[j] for j in group if p[j]]
            if pts:
                head = sum(pts) / len(pts)
                break
    hips = [xy[j] for j in (LHIP, RHIP) if p[j]]

    # scale L: shoulder-mid to hip-mid (mean of present hips); fallback 1.7 * shoulder width
    L = 0.0
    if p[LSHO] and p[RSHO]:
        smid = (xy[LSHO] + xy[RSHO]) / 2.0
        if hips:
            hmid = sum(hips) / len(hips)
            L = math.hypot(hmid[0] - smid[0], hmid[1] - smid[1])
        else:
            L = SHOULDER_TO_TORSO * math.hypot(xy[LSHO][0] - xy[RSHO][0], xy[LSHO][1] - xy[RSHO][1])
    elif hips and (p[LSHO] or p[RSHO]):
        s = xy[LSHO] if p[LSHO] else xy[RSHO]
        hmid = sum(hips) / len(hips)
        L = math.hypot(hmid[0] - s[0], hmid[1] - s[1])

    if L > MIN_SCALE:
        for k, (sho, elb, wri) in enumerate([(LSHO, LELB, LWRI), (RSHO, RELB, RWRI)]):
            if p[sho] and p[wri]:
                f[4 + k] = (xy[sho][1] - xy[wri][1]) / L     # wrist above shoulder (+ = higher)
                f[8 + k] = (xy[wri][0] - xy[sho][0]) / L     # wrist right of shoulder in image
            if head is not None and p[wri]:
                f[6 + k] = (head[1] - xy[wri][1]) / L         # wrist above head (+ = higher)
            if p[sho] and p[elb]:
                f[10 + k] = (xy[sho][1] - xy[elb][1]) / L    # elbow above shoulder

    for k, j in enumerate((LSHO, RSHO, LELB, RELB, LWRI, RWRI)):
        f[12 + k] = 1.0 if p[j] else 0.0
    f[18] = 1.0 if head is not None else 0.0
    f[19] = 1.0 if hips else 0.0
    return np.asarray(f, dtype=np.float32)


def mirror(kp, width=0.0):
    """Horizontal mirror of a skeleton: x -> width - x and swap left/right joints."""
    kp = np.array(kp, dtype=np.float64, copy=True)
    kp[:, 0] = width - kp[:, 0]
    perm = [0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15]
    return kp[perm]
