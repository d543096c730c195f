"""Build the training data and train the whistle CKCNNs (CPU, 1 thread).

    python train.py build                 # cache arrays in $WHISTLE_CACHE
    python train.py fit --model small     # -> $WHISTLE_CACHE/small.pt
    python train.py fit --model reference

Frame-level BCE on logits, AdamW, cosine LR, fixed seeds, fixed epoch counts.
Validation here is the SYNTHETIC validation set only; real validation clips
are never loaded by this script (see evaluate.py).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
CACHE = os.environ.get("WHISTLE_CACHE", "/root/work-whistle/cache")

N_SYNTH_TRAIN = 1200
N_SYNTH_VAL = 200
N_REAL_AUG = 4
SEED_SYNTH_TRAIN = 1
SEED_SYNTH_VAL = 2
SEED_REAL_AUG = 3

DEFAULTS = {  # model -> (epochs, lr, batch, frames per epoch)
    "small": (6, 3e-3, 256, 200_000),
    "reference": (2, 2e-3, 64, 48_000),
}


def build():
    import data as D
    import synth as S

    os.makedirs(CACHE, exist_ok=True)
    rows = D.load_labels()
    t0 = time.time()
    segs = D.nao_noise_segments(rows)
    assets = S.Assets.load(D.TUX, D.SPEECH, segs)
    print(f"assets: {len(assets.nao_beds)} NAO beds, {len(assets.crowd)} crowd, {len(assets.music)} music, "
          f"{len(assets.speech)} speech", flush=True)
    X, Y, W, M, G = D.build_real(rows, "train", N_REAL_AUG, assets, SEED_REAL_AUG)
    np.savez(os.path.join(CACHE, "real_train.npz"), X=X, Y=Y, W=W, M=M, G=G)
    print(f"real train: {len(X)} frames, {int(Y.sum())} pos ({time.time()-t0:.0f}s)", flush=True)
    X, Y, W, G = D.build_synth(N_SYNTH_VAL, SEED_SYNTH_VAL, assets)
    np.savez(os.path.join(CACHE, "synth_val.npz"), X=X, Y=Y, W=W, G=G)
    print(f"synth val: {len(X)} frames, {int(Y.sum())} pos ({time.time()-t0:.0f}s)", flush=True)
    X, Y, W, G = D.build_synth(N_SYNTH_TRAIN, SEED_SYNTH_TRAIN, assets)
    np.savez(os.path.join(CACHE, "synth_train.npz"), X=X, Y=Y, W=W, G=G)
    print(f"synth train: {len(X)} frames, {int(Y.sum())} pos ({time.time()-t0:.0f}s)", flush=True)


def load_train():
    a = np.load(os.path.join(CACHE, "synth_train.npz"))
    b = np.load(os.path.join(CACHE, "real_train.npz"))
    X = np.concatenate([a["X"], b["X"]])
    Y = np.concatenate([a["Y"], b["Y"]])
    W = np.concatenate([a["W"], b["W"]])
    keep = W > 0
    return X[keep], Y[keep]


@torch.no_grad()
def predict(model, X, bs=2048):
    model.eval()
    out = []
    for i in range(0, len(X), bs):
        out.append(torch.sigmoid(model(torch.from_numpy(X[i:i + bs]))).squeeze(1).numpy())
    return np.concatenate(out) if out else np.zeros(0)


def fit(name: str, seed: int, epochs: int | None, out: str | None):
    import model as Mdl

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    np.random.seed(seed)
    ep, lr, bs, per_epoch = DEFAULTS[name]
    epochs = epochs or ep
    X, Y = load_train()
    v = np.load(os.path.join(CACHE, "synth_val.npz"))
    vk = v["W"] > 0
    Xv, Yv = v["X"][vk], v["Y"][vk]
    print(f"{name}: train {len(X)} frames ({int(Y.sum())} pos), synth val {len(Xv)}", flush=True)
    model = Mdl.BUILDERS[name]()
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * (per_epoch // bs)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.1)
    lossf = torch.nn.BCEWithLogitsLoss()
    rng = np.random.default_rng(seed)
    Xt, Yt = torch.from_numpy(X), torch.from_numpy(Y)
    log = []
    t0 = time.time()
    for e in range(epochs):
        model.train()
        idx = rng.permutation(len(X))[: per_epoch // bs * bs].reshape(-1, bs)
        tot = 0.0
        for b in idx:
            bt = torch.from_numpy(b)
            xb, yb = Xt[bt], Yt[bt]
            loss = lossf(model(xb).squeeze(1), yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += loss.item()
        pv = predict(model, Xv)
        pred = pv >= 0.5
        tp = int((pred & (Yv > 0)).sum()); fp = int((pred & (Yv == 0)).sum()); fn = int((~pred & (Yv > 0)).sum())
        rec = {"epoch": e + 1, "train_loss": tot / len(idx), "synth_val_acc": float((pred == (Yv > 0)).mean()),
               "synth_val_precision": tp / max(tp + fp, 1), "synth_val_recall": tp / max(tp + fn, 1),
               "elapsed_s": round(time.time() - t0, 1)}
        log.append(rec)
        print(json.dumps(rec), flush=True)
    out = out or os.path.join(CACHE, f"{name}.pt")
    torch.save({"name": name, "state": model.state_dict(), "config": model.config(), "seed": seed,
                "epochs": epochs, "lr": lr, "batch": bs, "frames_per_epoch": per_epoch, "log": log}, out)
    print("saved", out)


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("build")
    p = sub.add_parser("fit")
    p.add_argument("--model", choices=["small", "reference"], required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int)
    p.add_argument("--out")
    a = ap.parse_args()
    if a.cmd == "build":
        build()
    else:
        fit(a.model, a.seed, a.epochs, a.out)


if __name__ == "__main__":
    main()
