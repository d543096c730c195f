#!/usr/bin/env python3
"""Build testdata/ inputs and reference.json for the MoveNet ONNX model.

    python reference.py --onnx movenet-singlepose-lightning-v4.onnx \
        --frozen <movenet-lightning.frozen.pb from convert.py> \
        --video <pose2sim-0.10.49>/Pose2Sim/Demo_SinglePerson/videos/cam01.mp4 \
        [--tfjs-json tfjs_outputs.json]   # outputs of run_tfjs.mjs (TF.js runtime itself)

Letterbox (LETTERBOX below, also in README.md): source image W x H (RGB8) ->
  s = min(192/W, 192/H); nw = round(W*s), nh = round(H*s);
  resized = PIL.Image.resize((nw, nh), Image.BILINEAR)  (PIL's antialiased bilinear);
  pad_x = (192-nw)//2, pad_y = (192-nh)//2; canvas 192x192 filled with 0 (black),
  resized pasted with its top-left corner at (pad_x, pad_y).
  Model output (y, x) normalised to the 192x192 input maps back to source pixels as
  x_src = (x*192 - pad_x)/s, y_src = (y*192 - pad_y)/s.
The letterboxed input is stored as an RGB PNG (lossless) so Rust feeds identical bytes:
  input tensor = int32(png_rgb)[None]  (shape [1,192,192,3], values 0..255, no normalisation).
"""
import argparse
import hashlib
import json
import os

import numpy as np
from PIL import Image

SIZE = 192
HERE = os.path.dirname(os.path.abspath(__file__))
TESTDATA = os.path.join(HERE, "testdata")
COCO17 = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
          "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
          "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle"]
VIDEO_FRAMES = [10, 50, 90]      # frame indices of cam01.mp4 (60 fps, 100 frames, 1080x1920)
FRAME_SIZE = (360, 640)          # stored (downscaled) frame size W x H


def letterbox(img):
    w, h = img.size
    s = min(SIZE / w, SIZE / h)
    nw, nh = round(w * s), round(h * s)
    pad_x, pad_y = (SIZE - nw) // 2, (SIZE - nh) // 2
    canvas = Image.new("RGB", (SIZE, SIZE), (0, 0, 0))
    canvas.paste(img.resize((nw, nh), Image.BILINEAR), (pad_x, pad_y))
    return canvas, dict(scale=s, resized_w=nw, resized_h=nh, pad_x=pad_x, pad_y=pad_y)


def sha256(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--onnx", default=os.path.join(HERE, "movenet-singlepose-lightning-v4.onnx"))
    ap.add_argument("--frozen", required=True)
    ap.add_argument("--video", required=True)
    ap.add_argument("--tfjs-json", default=None)
    ap.add_argument("--write-inputs-only", action="store_true")
    ap.add_argument("--outdir", default=HERE, help="where testdata/ and reference.json go")
    a = ap.parse_args()
    global TESTDATA
    TESTDATA = os.path.join(a.outdir, "testdata")
    os.makedirs(TESTDATA, exist_ok=True)

    # ---- sources -> testdata/*.png
    import skimage
    sources = []
    astro_src = os.path.join(os.path.dirname(skimage.__file__), "data", "astronaut.png")
    astro = Image.open(astro_src).convert("RGB")
    astro.save(os.path.join(TESTDATA, "astronaut.png"))
    sources.append(("astronaut.png", astro,
                    f"scikit-image {skimage.__version__} skimage/data/astronaut.png (NASA, public domain)"))
    import imageio.v3 as iio
    frames = iio.imread(a.video, index=None)
    for k in VIDEO_FRAMES:
        im = Image.fromarray(frames[k]).convert("RGB").resize(FRAME_SIZE, Image.BILINEAR)
        name = f"pose2sim_cam01_f{k:03d}.png"
        im.save(os.path.join(TESTDATA, name))
        sources.append((name, im, f"pose2sim 0.10.49 Demo_SinglePerson/videos/cam01.mp4 frame {k} "
                                  f"(1080x1920 -> {FRAME_SIZE[0]}x{FRAME_SIZE[1]} PIL bilinear), BSD-3-Clause"))
    entries = []
    for name, im, origin in sources:
        # Re-read the stored PNG so the letterbox starts from exactly the committed bytes.
        im = Image.open(os.path.join(TESTDATA, name)).convert("RGB")
        lb, geo = letterbox(im)
        lb_name = name.replace(".png", "_lb192.png")
        lb.save(os.path.join(TESTDATA, lb_name))
        x = np.asarray(Image.open(os.path.join(TESTDATA, lb_name)).convert("RGB"), dtype=np.int32)[None]
        entries.append(dict(source=f"testdata/{name}", source_size=list(im.size), origin=origin,
                            input_png=f"testdata/{lb_name}", input_png_sha256=sha256(os.path.join(TESTDATA, lb_name)),
                            letterbox=geo, _x=x))
    if a.write_inputs_only:
        return

    # ---- ONNX Runtime
    import onnxruntime as ort
    sess = ort.InferenceSession(a.onnx, providers=["CPUExecutionProvider"])
    iname, oname = sess.get_inputs()[0].name, sess.get_outputs()[0].name
    # ---- TensorFlow running the (patched, frozen) TF.js graph
    import tensorflow as tf
    gd = tf.compat.v1.GraphDef()
    gd.ParseFromString(open(a.frozen, "rb").read())
    g = tf.Graph()
    with g.as_default():
        tf.import_graph_def(gd, name="")
    tfsess = tf.compat.v1.Session(graph=g)
    tfjs = json.load(open(a.tfjs_json)) if a.tfjs_json else {}

    for e in entries:
        x = e.pop("_x")
        y_ort = sess.run([oname], {iname: x})[0]
        y_tf = tfsess.run("Identity:0", {"input:0": x})
        e["output_ort"] = np.round(y_ort[0, 0].astype(np.float64), 7).tolist()
        e["output_tf"] = np.round(y_tf[0, 0].astype(np.float64), 7).tolist()
        e["max_abs_diff_ort_vs_tf"] = float(np.abs(y_ort - y_tf).max())
        if e["input_png"] in tfjs:
            y_js = np.asarray(tfjs[e["input_png"]], dtype=np.float32).reshape(1, 1, 17, 3)
            e["output_tfjs"] = np.round(y_js[0, 0].astype(np.float64), 7).tolist()
            e["max_abs_diff_ort_vs_tfjs"] = float(np.abs(y_ort - y_js).max())
            e["max_abs_diff_tf_vs_tfjs"] = float(np.abs(y_tf - y_js).max())
        print(e["input_png"], "max|ort-tf|=%.2e" % e["max_abs_diff_ort_vs_tf"],
              ("max|ort-tfjs|=%.2e" % e["max_abs_diff_ort_vs_tfjs"]) if "output_tfjs" in e else "",
              "mean score %.3f" % y_ort[0, 0, :, 2].mean())

    ref = dict(
        model="movenet-singlepose-lightning-v4.onnx",
        model_sha256=sha256(a.onnx),
        input=dict(name=iname, dtype="int32", shape=[1, SIZE, SIZE, 3],
                   layout="NHWC, RGB, 0..255 (PNG bytes cast to int32, no normalisation)"),
        output=dict(name=oname, dtype="float32", shape=[1, 1, 17, 3],
                    layout="[0,0,k,:] = (y, x, score), y/x normalised to the 192x192 input"),
        keypoints=COCO17,
        letterbox=("s=min(192/W,192/H); nw=round(W*s); nh=round(H*s); PIL bilinear resize; "
                   "pad_x=(192-nw)//2; pad_y=(192-nh)//2; zero (black) padding; "
                   "x_src=(x*192-pad_x)/s, y_src=(y*192-pad_y)/s"),
        tolerance_hint="tract vs output_ort: max abs diff <= 0.01 (ORT vs TF measured below)",
        runtimes=dict(onnxruntime=ort.__version__, tensorflow=tf.__version__,
                      tfjs=tfjs.get("_version", None)),
        images=entries,
    )
    json.dump(ref, open(os.path.join(a.outdir, "reference.json"), "w"), indent=1)
    print("wrote reference.json")


if __name__ == "__main__":
    main()
