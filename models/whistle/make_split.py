"""Deterministic train/val split of the labelled real clips (labels/split.csv).

Stratified by (robot, label) so gear_only and none clips land in both halves.
Every group is shuffled with a fixed seed and alternately assigned, starting
with 'val' in a seed-dependent group order; 'unclear' clips are 'excluded'.
"""
import csv
import os
import random
from collections import defaultdict

HERE = os.path.dirname(os.path.abspath(__file__))
SEED = 20150721


def main():
    rows = list(csv.DictReader(open(os.path.join(HERE, "labels", "runswift2015.csv"))))
    groups = defaultdict(list)
    for r in rows:
        groups[(r["file"].split("/")[0], r["label"])].append(r["file"])
    rng = random.Random(SEED)
    split = {}
    toggle = 0
    for key in sorted(groups):
        files = sorted(groups[key])
        rng.shuffle(files)
        for f in files:
            if key[1] == "unclear":
                split[f] = "excluded"
                continue
            split[f] = "val" if toggle % 2 == 0 else "train"
            toggle += 1
    with open(os.path.join(HERE, "labels", "split.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "split", "label"])
        for r in rows:
            w.writerow([r["file"], split[r["file"]], r["label"]])


if __name__ == "__main__":
    main()
