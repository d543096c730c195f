#!/usr/bin/env python3
"""Run the converted MoveNet ONNX (onnxruntime) on every frame of the pose2sim 0.10.49 demo
videos and store the COCO-17 skeletons (source-image pixels) as real MoveNet data.

    python movenet_skeletons.py --pose2sim <unzipped pose2sim wheel> --out data/pose2sim_movenet.json

Two passes per frame, like the robot's ROI crop: (1) the whole frame letterboxed to 192x192
(see ../movenet/README.md), (2) a square crop around pass-1 keypoints with score >= 0.2
(centre = bbox centre, side = 1.5 * max(bbox w, bbox h), at least 96 px; zero outside the
frame) resized to 192x192 with PIL bilinear; pass-2 keypoints are mapped back to frame pixels.
"""
import argparse
import json
import os

import numpy as np
from PIL import Image

HERE = os.path.dirname(os.path.abspath(__file__))
SIZE = 192
VIDEOS = [f"Demo_SinglePerson/videos/cam0{i}.mp4" for i in (1, 2, 3, 4)] + \
         [f"Demo_MultiPerson/videos/cam0{i}.mp4" for i in (1, 2, 3, 4)]


def letterbox(img):
    w, h = img.size
    s = min(SIZE / w, SIZE / h)
    nw, nh = round(w * s), round(h * s)
    px, py = (SIZE - nw) // 2, (SIZE - nh) // 2
    c = Image.new("RGB", (SIZE, SIZE), (0, 0, 0))
    c.paste(img.resize((nw, nh), Image.BILINEAR), (px, py))
    return c, s, px, py


def run(sess, img):
    x = np.asarray(img, dtype=np.int32)[None]
    return sess.run(None, {sess.get_inputs()[0].name: x})[0][0, 0].astype(np.float64)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pose2sim", required=True)
    ap.add_argument("--onnx", default=os.path.join(HERE, "..", "movenet", "movenet-singlepose-lightning-v4.onnx"))
    ap.add_argument("--out", default=os.path.join(HERE, "data", "pose2sim_movenet.json"))
    a = ap.parse_args()
    import imageio.v3 as iio
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(a.onnx, so, providers=["CPUExecutionProvider"])
    out = []
    for v in VIDEOS:
        frames = iio.imread(os.path.join(a.pose2sim, "Pose2Sim", v), index=None)
        for k, fr in enumerate(frames):
            img = Image.fromarray(fr).convert("RGB")
            W, H = img.size
            lb, s, px, py = letterbox(img)
            o = run(sess, lb)
            xs = (o[:, 1] * SIZE - px) / s
            ys = (o[:, 0] * SIZE - py) / s
            m = o[:, 2] >= 0.2
            if m.sum() < 3:
                m = np.ones(17, bool)
            cx, cy = (xs[m].min() + xs[m].max()) / 2, (ys[m].min() + ys[m].max()) / 2
            side = max(96.0, 1.5 * max(xs[m].max() - xs[m].min(), ys[m].max() - ys[m].min()))
            x0, y0 = cx - side / 2, cy - side / 2
            crop = img.crop((round(x0), round(y0), round(x0) + round(side), round(y0) + round(side)))
            crop = crop.resize((SIZE, SIZE), Image.BILINEAR)
            o2 = run(sess, crop)
            f = round(side) / SIZE
            kp = np.stack([o2[:, 1] * SIZE * f + round(x0), o2[:, 0] * SIZE * f + round(y0), o2[:, 2]], 1)
            out.append(dict(video=v, frame=k, width=W, height=H,
                            keypoints=np.round(kp, 3).tolist()))
        print(v, len(frames), "frames", flush=True)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    json.dump(dict(source="pose2sim 0.10.49 (BSD-3-Clause, perfanalytics) demo videos; "
                          "skeletons from movenet-singlepose-lightning-v4.onnx via onnxruntime "
                          f"{ort.__version__}; keypoints [x_px, y_px, score] x 17 COCO-17, frame pixels",
                   frames=out), open(a.out, "w"))
    print("wrote", a.out, len(out))


if __name__ == "__main__":
    main()
