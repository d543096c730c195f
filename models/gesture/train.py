#!/usr/bin/env python3
"""Train the referee gesture MLP (ready / kick_in_left / kick_in_right / none).

    python train.py --pck <unzipped pose-classification-kit 1.1.5 wheel> \
                    --movenet-frames data/pose2sim_movenet.json --out .

Everything is deterministic for a given SEED (numpy Generator + sklearn random_state).
See README.md for the recipe, FEATURES.md for the features.
"""
import argparse
import glob
import hashlib
import json
import math
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import features as F  # noqa: E402

SEED = 20261214
CLASSES = ["ready", "kick_in_left", "kick_in_right", "none"]
READY, KL, KR, NONE = 0, 1, 2, 3
READY_SOURCES = ["Yoga_UpwardSalute", "Yoga_Tree_left", "Yoga_Tree_right"]
REAL_KICK_SOURCES = ["Traffic_BackStop"]       # one arm horizontal, other down (back view)
STAND_SOURCES = ["Stand"]                      # -> synthetic kick-in: raise one arm horizontally
TPOSE_SOURCES = ["T", "Yoga_Warrior2_left", "Yoga_Warrior2_right"]  # -> synthetic: lower one arm
BLOCK = 25                                      # consecutive samples per split block
SPLIT = (0.70, 0.15, 0.15)                      # train / val / test (by block of source samples)
N_AUG = 6                                       # augmented copies per training sample
# BODY25 index for each COCO-17 joint
BODY25_FOR_COCO = [0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11]
PX_CENTRE, PX_SCALE = 96.0, 80.0                # dataset coords -> pseudo pixels (y down)


# --------------------------------------------------------------------------- data
def load_pck(root):
    """All BODY25 samples as COCO-17 [17,3] (x_px, y_px, score), y down."""
    out = []
    for path in sorted(glob.glob(os.path.join(root, "pose_classification_kit/datasets/Body/*_body.json"))):
        d = json.load(open(path))
        label = d["info"]["label"]
        for i, e in enumerate(d["data"]):
            x, y, a = (np.asarray(e[k], dtype=np.float64) for k in ("x", "y", "a"))
            kp = np.zeros((17, 3))
            for c, b in enumerate(BODY25_FOR_COCO):
                if a[b] > 0:  # a == 0 (x = y = 0): OpenPose did not find the joint
                    kp[c] = (PX_CENTRE + PX_SCALE * x[b], PX_CENTRE - PX_SCALE * y[b], a[b])
            out.append(dict(cls=label, idx=i, kp=kp))
    return out


def torso(kp):
    p = kp[:, 2] >= F.SCORE_MIN
    if p[F.LSHO] and p[F.RSHO] and (p[F.LHIP] or p[F.RHIP]):
        s = (kp[F.LSHO, :2] + kp[F.RSHO, :2]) / 2
        h = kp[[j for j in (F.LHIP, F.RHIP) if p[j]], :2].mean(0)
        return float(np.hypot(*(h - s)))
    return None


def rule_ready(f):
    return f[16] and f[17] and f[18] and f[6] > 0 and f[7] > 0


def rule_kick(f):
    """-> KL / KR / None. Arm k horizontal (wrist within +-0.45 L of shoulder height, >= 0.6 L
    sideways), the other wrist >= 0.5 L below its shoulder."""
    for k, o in ((0, 1), (1, 0)):
        if f[12 + k] and f[16 + k] and f[12 + o] and f[16 + o]:
            if abs(f[4 + k]) <= 0.45 and abs(f[8 + k]) >= 0.6 and f[4 + o] <= -0.5:
                return KL if f[8 + k] < 0 else KR
    return None


def set_arm(kp, side, elev_upper, elev_fore, sx, len_scale):
    """Put arm `side` (0 left, 1 right) of kp at the given segment directions, keeping the real
    segment lengths (times len_scale). Direction: (sx*cos e, -sin e) in image coords (y down)."""
    sho, elb, wri = (F.LSHO, F.LELB, F.LWRI) if side == 0 else (F.RSHO, F.RELB, F.RWRI)
    lu = np.hypot(*(kp[elb, :2] - kp[sho, :2])) * len_scale
    lf = np.hypot(*(kp[wri, :2] - kp[elb, :2])) * len_scale
    kp[elb, :2] = kp[sho, :2] + lu * np.array([sx * math.cos(elev_upper), -math.sin(elev_upper)])
    kp[wri, :2] = kp[elb, :2] + lf * np.array([sx * math.cos(elev_fore), -math.sin(elev_fore)])


def synth_kick(s, rng):
    """Synthetic kick-in from a real skeleton, or None. Returns (kp, label)."""
    kp = s["kp"].copy()
    f = F.features(kp)
    if not all(f[12:18]) or torso(kp) is None:
        return None
    side = int(rng.integers(2))
    other = 1 - side
    sho = F.LSHO if side == 0 else F.RSHO
    osho = F.RSHO if side == 0 else F.LSHO
    outward = 1.0 if kp[sho, 0] > kp[osho, 0] else -1.0
    d = math.radians
    if s["cls"] in STAND_SOURCES:
        if not (f[4] <= -0.5 and f[5] <= -0.5):
            return None
        eu = d(float(np.clip(rng.normal(0, 7), -20, 20)))
        ef = eu + d(float(np.clip(rng.normal(0, 7), -20, 20)))
        set_arm(kp, side, eu, ef, outward, rng.uniform(0.65, 1.0))
    else:  # T / Warrior2: lower the `other` arm, keep the real horizontal arm `side`
        k = side
        if not (abs(f[4 + k]) <= 0.45 and abs(f[8 + k]) >= 0.6):
            return None
        oout = -outward  # the other arm's outward direction
        eu = d(-90 + float(rng.uniform(0, 25)))
        ef = eu + d(float(np.clip(rng.normal(0, 8), -20, 20)))
        set_arm(kp, other, eu, ef, oout, rng.uniform(0.85, 1.0))
    lab = rule_kick(F.features(kp))
    return None if lab is None else (kp, lab)


def augment(kp, rng, width=192.0):
    """Random rotation/scale/anisotropy, joint jitter, joint dropout (MoveNet misses)."""
    kp = kp.copy()
    p = kp[:, 2] >= F.SCORE_MIN
    if p.sum() == 0:
        return kp
    c = kp[p, :2].mean(0)
    L = torso(kp) or 40.0
    a = math.radians(float(np.clip(rng.normal(0, 5), -12, 12)))
    sc = rng.uniform(0.85, 1.15)
    ax = rng.uniform(0.9, 1.1)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]) * sc
    xy = (kp[:, :2] - c) @ R.T
    xy[:, 0] *= ax
    xy += c + rng.normal(0, rng.uniform(0.01, 0.04) * L, size=xy.shape)
    kp[:, :2] = xy
    drop = rng.random(17) < 0.04
    if rng.random() < 0.15:
        drop[rng.choice([F.LELB, F.RELB, F.LWRI, F.RWRI])] = True
    if rng.random() < 0.10:
        drop[[F.LHIP, F.RHIP]] = True
    if rng.random() < 0.03:
        drop[[F.LSHO, F.RSHO]] = True
    if rng.random() < 0.10:
        drop[[F.NOSE, F.LEYE, F.REYE, F.LEAR, F.REAR]] = True
    kp[drop, 2] = rng.uniform(0, F.SCORE_MIN * 0.99, size=int(drop.sum()))
    return kp


def relabel(kp, lab):
    """After joint dropout the evidence may be gone: a `ready` that no longer has both wrists
    visibly above the head (needs wrists, head and a scale L), or a
    kick-in without both shoulders and both wrists, becomes `none` (abstain; precision first)."""
    f = F.features(kp)
    if lab == READY and not rule_ready(f):
        return NONE
    if lab in (KL, KR) and not (f[12] and f[13] and f[16] and f[17]):
        return NONE
    return lab


def mirror_label(lab):
    return {KL: KR, KR: KL}.get(lab, lab)


# --------------------------------------------------------------------------- model
def fit_mlp(X, y, seed, hidden=(32, 32), max_iter=80):
    from sklearn.neural_network import MLPClassifier
    mu, sd = X.mean(0), X.std(0)
    sd[sd < 1e-6] = 1.0
    clf = MLPClassifier(hidden_layer_sizes=hidden, activation="relu", solver="adam", alpha=1e-4,
                        batch_size=256, learning_rate_init=1e-3, max_iter=max_iter,
                        random_state=seed, tol=1e-5, n_iter_no_change=15)
    clf.fit((X - mu) / sd, y)
    # fold the standardisation into layer 1: ((x-mu)/sd) W + b = x (W/sd) + (b - (mu/sd) W)
    Ws = [w.astype(np.float64).copy() for w in clf.coefs_]
    bs = [b.astype(np.float64).copy() for b in clf.intercepts_]
    bs[0] = bs[0] - (mu / sd) @ Ws[0]
    Ws[0] = Ws[0] / sd[:, None]
    return dict(W=[w.astype(np.float32) for w in Ws], b=[b.astype(np.float32) for b in bs],
                classes=list(clf.classes_), n_iter=clf.n_iter_, loss=float(clf.loss_))


def mlp_forward(m, X):
    h = X.astype(np.float32)
    for i, (W, b) in enumerate(zip(m["W"], m["b"])):
        h = h @ W + b
        if i < len(m["W"]) - 1:
            h = np.maximum(h, 0)
    h = h - h.max(1, keepdims=True)
    e = np.exp(h)
    return e / e.sum(1, keepdims=True)


def export_onnx(m, path, n_features):
    import onnx
    from onnx import TensorProto, helper, numpy_helper
    nodes, inits = [], []
    cur = "features"
    n = len(m["W"])
    for i, (W, b) in enumerate(zip(m["W"], m["b"])):
        inits += [numpy_helper.from_array(W, f"W{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("MatMul", [cur, f"W{i}"], [f"mm{i}"], name=f"MatMul{i}"))
        nodes.append(helper.make_node("Add", [f"mm{i}", f"b{i}"], [f"z{i}"], name=f"Add{i}"))
        if i < n - 1:
            nodes.append(helper.make_node("Relu", [f"z{i}"], [f"h{i}"], name=f"Relu{i}"))
            cur = f"h{i}"
        else:
            cur = f"z{i}"
    nodes.append(helper.make_node("Softmax", [cur], ["probabilities"], axis=1, name="Softmax"))
    g = helper.make_graph(
        nodes, "refsense_gesture_mlp",
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, [1, n_features])],
        [helper.make_tensor_value_info("probabilities", TensorProto.FLOAT, [1, len(CLASSES)])],
        inits)
    model = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)],
                              producer_name="refsense-gesture-train", producer_version="1")
    model.ir_version = 7
    model.doc_string = "classes: " + ",".join(CLASSES) + "; features: see FEATURES.md"
    onnx.checker.check_model(model)
    onnx.save(model, path)


# --------------------------------------------------------------------------- metrics
def confusion(y, yhat, k=4):
    c = np.zeros((k, k), dtype=int)
    for a, b in zip(y, yhat):
        c[a, b] += 1
    return c


def report(y, yhat):
    c = confusion(y, yhat)
    per = {}
    for i, name in enumerate(CLASSES):
        tp = c[i, i]
        prec = tp / c[:, i].sum() if c[:, i].sum() else float("nan")
        rec = tp / c[i, :].sum() if c[i, :].sum() else float("nan")
        per[name] = dict(precision=round(float(prec), 4), recall=round(float(rec), 4),
                         support=int(c[i, :].sum()))
    return dict(per_class=per, confusion=c.tolist(), accuracy=round(float(np.trace(c) / c.sum()), 4),
                macro_f1=round(float(np.nanmean([2 * v["precision"] * v["recall"] /
                                                  (v["precision"] + v["recall"] + 1e-12)
                                                  for v in per.values()])), 4))


def decide(P, t_ready):
    """ready iff p_ready >= t_ready, else argmax over (kick_in_left, kick_in_right, none)."""
    out = 1 + np.argmax(P[:, 1:], 1)
    out[P[:, 0] >= t_ready] = READY
    return out


def pr_at(p_ready, is_ready, t):
    pred = p_ready >= t
    tp, fp = int((pred & is_ready).sum()), int((pred & ~is_ready).sum())
    return (tp / (tp + fp) if tp + fp else float("nan")), tp / max(1, int(is_ready.sum()))


CURVE_T = [0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995]


def choose_ready_threshold(p_ready, is_ready, min_prec=0.99, safe_recall=0.97):
    """Grid t in {0.50, 0.51, ..., 0.95} (above 0.95 the softmax is saturated and tiny numeric
    or input shifts flip decisions). Among the t with val precision >= min_prec take the HIGHEST
    one that still has val recall >= safe_recall (margin over the 0.95 target: a false ready
    costs the team); if none reaches safe_recall, the one with the highest recall."""
    ok = []
    for t in np.round(np.arange(50, 96) / 100.0, 2):
        prec, rec = pr_at(p_ready, is_ready, t)
        if prec == prec and prec >= min_prec:
            ok.append((float(t), prec, rec))
    safe = [o for o in ok if o[2] >= safe_recall]
    if safe:
        return max(safe, key=lambda o: o[0])
    return max(ok, key=lambda o: o[2]) if ok else None


def choose_ready_threshold_maxrecall(p_ready, is_ready, min_prec=0.99):
    best = None
    for t in np.unique(np.round(np.concatenate([p_ready, np.linspace(0.5, 0.999, 500)]), 4)):
        if t < 0.5:
            continue
        pred = p_ready >= t
        tp = int((pred & is_ready).sum())
        fp = int((pred & ~is_ready).sum())
        if tp + fp == 0:
            continue
        prec, rec = tp / (tp + fp), tp / max(1, int(is_ready.sum()))
        if prec >= min_prec and (best is None or rec > best[2] + 1e-12):
            best = (float(t), prec, rec)
    return best


def sha256(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


# --------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pck", required=True)
    ap.add_argument("--movenet-frames", default=None)
    ap.add_argument("--out", default=os.path.dirname(os.path.abspath(__file__)))
    ap.add_argument("--scratch", default="/root/work-gesture/scratch", help="debug dumps (not committed)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    os.makedirs(a.scratch, exist_ok=True)
    t0 = time.time()
    rng = np.random.default_rng(SEED)
    samples = load_pck(a.pck)
    print("loaded", len(samples), "skeletons")

    # split by blocks of consecutive source samples, per class
    for cls in sorted({s["cls"] for s in samples}):
        ss = [s for s in samples if s["cls"] == cls]
        nb = (len(ss) + BLOCK - 1) // BLOCK
        perm = rng.permutation(nb)
        ntr, nva = round(SPLIT[0] * nb), round(SPLIT[1] * nb)
        split_of_block = {}
        for r, b in enumerate(perm):
            split_of_block[b] = "train" if r < ntr else ("val" if r < ntr + nva else "test")
        for s in ss:
            s["split"] = split_of_block[s["idx"] // BLOCK]

    # labels (real) + synthetic kick-ins
    stats = {}
    items = []  # dict(kp, label, split, origin)
    for s in samples:
        f = F.features(s["kp"])
        st = stats.setdefault(s["cls"], dict(n=0, used=0, dropped=0, synth=0))
        st["n"] += 1
        if s["cls"] in READY_SOURCES:
            lab = READY if rule_ready(f) else None
        elif s["cls"] in REAL_KICK_SOURCES:
            lab = rule_kick(f)
        else:
            lab = NONE if (rule_kick(f) is None and not rule_ready(f)) else None
        if lab is None:
            st["dropped"] += 1
        else:
            st["used"] += 1
            items.append(dict(kp=s["kp"], label=lab, split=s["split"], origin=f"pck:{s['cls']}:{s['idx']}"))
        if s["cls"] in STAND_SOURCES + TPOSE_SOURCES:
            r = synth_kick(s, rng)
            if r is not None:
                st["synth"] += 1
                items.append(dict(kp=r[0], label=r[1], split=s["split"],
                                  origin=f"synth:{s['cls']}:{s['idx']}"))
    # real MoveNet skeletons (pose2sim): MultiPerson videos -> train/val negatives,
    # SinglePerson videos -> held-out real test
    mn_test = []
    if a.movenet_frames:
        mf = json.load(open(a.movenet_frames))["frames"]
        for fr in mf:
            kp = np.asarray(fr["keypoints"], dtype=np.float64)
            f = F.features(kp)
            rk, rr = rule_kick(f), rule_ready(f)
            it = dict(kp=kp, label=NONE, origin=f"pose2sim:{fr['video']}:{fr['frame']}",
                      rule_kick=None if rk is None else CLASSES[rk], rule_ready=bool(rr))
            if fr["video"].startswith("Demo_SinglePerson"):
                mn_test.append(it)
            elif rk is None and not rr:
                it["split"] = "train" if (fr["frame"] // BLOCK) % 5 != 4 else "val"
                items.append(it)
        print("pose2sim MoveNet frames: test", len(mn_test), "train/val negatives",
              sum(1 for i in items if i["origin"].startswith("pose2sim")))
    for k, v in sorted(stats.items()):
        print(f"  {k:24s} {v}")

    def subset(split):
        return [i for i in items if i["split"] == split]

    def featurise(its, n_aug, aug, mirror_all):
        X, y, org = [], [], []
        for it in its:
            variants = []
            for m in ([False, True] if mirror_all else [False]):
                kp = F.mirror(it["kp"], 192.0) if m else it["kp"]
                lab = mirror_label(it["label"]) if m else it["label"]
                if not aug:
                    variants.append((kp, lab, m))
                for _ in range(n_aug):
                    mm = rng.random() < 0.5
                    k2 = F.mirror(it["kp"], 192.0) if mm else it["kp"]
                    ka = augment(k2, rng)
                    variants.append((ka, relabel(ka, mirror_label(it["label"]) if mm else it["label"]), mm))
            for kp, lab, m in variants:
                X.append(F.features(kp))
                y.append(lab)
                org.append(it["origin"] + (":mirror" if m else ""))
        return np.asarray(X, np.float32), np.asarray(y), org

    tr, va, te = subset("train"), subset("val"), subset("test")
    print("items train/val/test", len(tr), len(va), len(te), "labels train",
          np.bincount([i["label"] for i in tr], minlength=4))
    # training set: clean + mirrored + N_AUG augmented copies; class balance by oversampling
    Xc, yc, _ = featurise(tr, 0, False, True)
    Xa, ya, _ = featurise(tr, N_AUG, True, False)
    Xtr, ytr = np.concatenate([Xc, Xa]), np.concatenate([yc, ya])
    counts = np.bincount(ytr, minlength=4)
    target = {READY: counts[NONE] // 2, KL: counts[NONE] // 2, KR: counts[NONE] // 2, NONE: counts[NONE]}
    idx = []
    for c in range(4):
        ic = np.flatnonzero(ytr == c)
        idx.append(ic)
        if target[c] > len(ic):
            idx.append(rng.choice(ic, target[c] - len(ic)))
    idx = rng.permutation(np.concatenate(idx))
    Xtr, ytr = Xtr[idx], ytr[idx]
    print("train matrix", Xtr.shape, np.bincount(ytr, minlength=4))
    # val / test: clean (+ mirrored) and one perturbed copy (jitter + dropout)
    Xv_c, yv_c, _ = featurise(va, 0, False, True)
    Xv_p, yv_p, _ = featurise(va, 1, True, False)
    Xt_c, yt_c, ot_c = featurise(te, 0, False, True)
    Xt_p, yt_p, _ = featurise(te, 1, True, False)
    Xv, yv = np.concatenate([Xv_c, Xv_p]), np.concatenate([yv_c, yv_p])
    Xmn = np.asarray([F.features(i["kp"]) for i in mn_test], np.float32).reshape(-1, F.N_FEATURES)

    results = {}
    models = {}
    for name, cols in (("angles4", F.ANGLE_ONLY), ("angles4+presence", F.ANGLE_ONLY + list(range(12, 20))),
                       ("full20", list(range(F.N_FEATURES)))):
        m = fit_mlp(Xtr[:, cols], ytr, SEED)
        assert m["classes"] == [0, 1, 2, 3]
        Pv = mlp_forward(m, Xv[:, cols])
        thr = choose_ready_threshold(Pv[:, 0], yv == READY)
        t_ready = thr[0] if thr else 0.999
        r = dict(n_iter=m["n_iter"], train_loss=round(m["loss"], 4),
                 ready_threshold=dict(value=round(t_ready, 4),
                                      val_precision=round(thr[1], 4) if thr else None,
                                      val_recall=round(thr[2], 4) if thr else None),
                 val_argmax=report(yv, np.argmax(Pv, 1)),
                 ready_pr_curve={split: {str(t): [round(v, 4) for v in pr_at(P[:, 0], yy == READY, t)]
                                         for t in CURVE_T}
                                 for split, P, yy in (("val", Pv, yv),
                                                      ("test_clean", mlp_forward(m, Xt_c[:, cols]), yt_c),
                                                      ("test_perturbed", mlp_forward(m, Xt_p[:, cols]), yt_p))},
                 test_clean=report(yt_c, decide(mlp_forward(m, Xt_c[:, cols]), t_ready)),
                 test_perturbed=report(yt_p, decide(mlp_forward(m, Xt_p[:, cols]), t_ready)))
        # which source classes the clean-test errors come from
        pt = decide(mlp_forward(m, Xt_c[:, cols]), t_ready)
        errs = {}
        for o, yy, pp in zip(ot_c, yt_c, pt):
            if yy != pp:
                key = f"{o.split(':')[0]}:{o.split(':')[1]} {CLASSES[yy]}->{CLASSES[pp]}"
                errs[key] = errs.get(key, 0) + 1
        r["test_clean_errors_by_source"] = dict(sorted(errs.items(), key=lambda kv: -kv[1]))
        if len(Xmn):
            pm = decide(mlp_forward(m, Xmn[:, cols]), t_ready)
            # proxy labels from the geometric rules (no human labels exist for these frames)
            proxy = np.array([READY if i["rule_ready"] else (CLASSES.index(i["rule_kick"]) if i["rule_kick"]
                                                              else NONE) for i in mn_test])
            runs, cur, prev_vid = [], 0, None
            for i, q in zip(mn_test, pm):
                vid = i["origin"].rsplit(":", 1)[0]
                cur = cur + 1 if (q == READY and vid == prev_vid and cur > 0) or (q == READY and cur == 0) else 0
                if q != READY:
                    cur = 0
                prev_vid = vid
                runs.append(cur)
            r["pose2sim_movenet_test"] = dict(
                n=len(pm), predicted={CLASSES[c]: int((pm == c).sum()) for c in range(4)},
                vs_geometric_rule_labels=report(proxy, pm),
                ready_frames=[i["origin"] for i, q in zip(mn_test, pm) if q == READY],
                longest_ready_run_frames=int(max(runs) if runs else 0))
        results[name] = r
        models[name] = (m, cols, t_ready)
        if len(Xmn):
            Pm = mlp_forward(m, Xmn[:, cols])
            json.dump([dict(origin=i["origin"], rule_kick=i["rule_kick"], rule_ready=i["rule_ready"],
                            p=[round(float(v), 4) for v in q]) for i, q in zip(mn_test, Pm)],
                      open(os.path.join(a.scratch, f"pose2sim_pred_{name}.json"), "w"))
        print(name, json.dumps({k: v for k, v in r.items() if k in ("ready_threshold", "n_iter")}),
              "test_clean acc", r["test_clean"]["accuracy"], "macroF1", r["test_clean"]["macro_f1"],
              "ready P/R", r["test_clean"]["per_class"]["ready"], "| perturbed macroF1",
              r["test_perturbed"]["macro_f1"], r.get("pose2sim_movenet_test", {}).get("predicted"), flush=True)

    # ---- export the full model
    m, cols, t_ready = models["full20"]
    onnx_path = os.path.join(a.out, "gesture-mlp.onnx")
    export_onnx(m, onnx_path, F.N_FEATURES)
    import onnxruntime as ort
    sess = ort.InferenceSession(onnx_path, providers=["CPUExecutionProvider"])
    P_np = mlp_forward(m, Xt_c)
    P_ort = np.concatenate([sess.run(None, {"features": x[None]})[0] for x in Xt_c])
    max_np_ort = float(np.abs(P_np - P_ort).max())
    print("numpy vs ORT max abs diff", max_np_ort)

    # ---- reference.json for Rust tests
    rr = np.random.default_rng(SEED + 1)
    ref_vec = []
    pick = []
    for c in range(4):  # 10 test feature vectors: clean and perturbed, all classes
        pick += [("clean", int(i)) for i in rr.choice(np.flatnonzero(yt_c == c), 2, replace=False)]
    pick += [("perturbed", int(i)) for i in rr.choice(len(Xt_p), 2, replace=False)]
    for kind, i in pick:
        x = (Xt_c if kind == "clean" else Xt_p)[i]
        yl = (yt_c if kind == "clean" else yt_p)[i]
        p = sess.run(None, {"features": x[None]})[0][0]
        ref_vec.append(dict(kind=kind, label=CLASSES[int(yl)], features=[float(v) for v in x],
                            probabilities=[float(v) for v in p]))
    # plus up to 6 vectors with non-saturated outputs: the least confident perturbed test rows
    # and blends of two test vectors of different classes (so the 1e-5 check is not trivial)
    Pp = mlp_forward(m, Xt_p)
    for i in np.argsort(Pp.max(1))[:3]:
        x = Xt_p[int(i)]
        p = sess.run(None, {"features": x[None]})[0][0]
        ref_vec.append(dict(kind="perturbed_least_confident", label=CLASSES[int(yt_p[int(i)])],
                            features=[float(v) for v in x], probabilities=[float(v) for v in p]))
    for c1, c2, w in ((READY, NONE, 0.5), (KL, NONE, 0.6), (KR, KL, 0.5)):
        x1 = Xt_c[int(np.flatnonzero(yt_c == c1)[0])]
        x2 = Xt_c[int(np.flatnonzero(yt_c == c2)[0])]
        x = (w * x1 + (1 - w) * x2).astype(np.float32)
        p = sess.run(None, {"features": x[None]})[0][0]
        ref_vec.append(dict(kind=f"blend {w}*{CLASSES[c1]} + {1 - w:.1f}*{CLASSES[c2]}", label=None,
                            features=[float(v) for v in x], probabilities=[float(v) for v in p]))
    ref_skel = []
    te_items = [i for i in te]
    for c in range(4):
        cand = [i for i in te_items if i["label"] == c]
        for j in rr.choice(len(cand), 2, replace=False):
            ref_skel.append(cand[int(j)])
    # a perturbed one (missing joints), MoveNet real frames, and hand-made edge cases
    ref_skel.append(dict(kp=augment(te_items[0]["kp"], rr), label=te_items[0]["label"],
                         origin=te_items[0]["origin"] + ":augmented"))
    if mn_test:
        for j in (10, 290):
            ref_skel.append(dict(kp=mn_test[j]["kp"], label=None, origin=mn_test[j]["origin"]))
    base = ref_skel[0]["kp"].copy()
    e1 = base.copy(); e1[[F.LHIP, F.RHIP], 2] = 0.0            # no hips: shoulder-width scale
    e2 = base.copy(); e2[[F.NOSE], 2] = 0.1                     # no nose: head from eyes
    e3 = base.copy(); e3[:, 2] = 0.0                             # nothing present
    for k, e in (("no_hips", e1), ("no_nose", e2), ("all_missing", e3)):
        ref_skel.append(dict(kp=e, label=None, origin=ref_skel[0]["origin"] + ":" + k))
    skel_out = []
    for it in ref_skel:
        kp = np.round(np.asarray(it["kp"], dtype=np.float64), 4)
        fv = F.features(kp)
        p = sess.run(None, {"features": fv[None]})[0][0]
        skel_out.append(dict(origin=it["origin"], label=None if it["label"] is None else CLASSES[int(it["label"])],
                             keypoints=kp.tolist(), features=[float(v) for v in fv],
                             probabilities=[float(v) for v in p]))
    ref = dict(model="gesture-mlp.onnx", model_sha256=sha256(onnx_path), classes=CLASSES,
               feature_names=F.FEATURE_NAMES, input=dict(name="features", dtype="float32", shape=[1, F.N_FEATURES]),
               output=dict(name="probabilities", dtype="float32", shape=[1, 4]),
               ready_threshold=round(t_ready, 4),
               tolerance=dict(probabilities=1e-5, features=1e-5),
               keypoint_format="[x_px, y_px, score] x 17, COCO-17 order, y down",
               feature_vectors=ref_vec, skeletons=skel_out)
    json.dump(ref, open(os.path.join(a.out, "reference.json"), "w"), indent=1)

    metrics = dict(
        seed=SEED, classes=CLASSES, decision_rule=f"ready iff p_ready >= {round(t_ready, 4)}; "
        "else argmax(p_kick_in_left, p_kick_in_right, p_none)",
        data=dict(per_source_class=stats,
                  items={s: dict(zip(CLASSES, np.bincount([i["label"] for i in subset(s)], minlength=4).tolist()))
                         for s in ("train", "val", "test")},
                  train_matrix=dict(zip(CLASSES, np.bincount(ytr, minlength=4).tolist())),
                  val_rows=len(yv), test_clean_rows=len(yt_c), test_perturbed_rows=len(yt_p),
                  pose2sim_test_frames=len(mn_test)),
        models=results, numpy_vs_ort_max_abs_diff=max_np_ort, onnx_sha256=sha256(onnx_path),
        seconds=round(time.time() - t0, 1))
    json.dump(metrics, open(os.path.join(a.out, "metrics.json"), "w"), indent=1)
    print("done in %.0fs" % (time.time() - t0))


if __name__ == "__main__":
    main()
