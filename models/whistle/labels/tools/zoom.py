# Labelling helper used for labels/runswift2015.csv (scratch paths under /root/work-whistle; see README 'Labels').
import sys, os, json
sys.path.insert(0, '/work/main/models/whistle')
import numpy as np, matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt
from features import read_wav, resample_to_48k, db_spectrum, BIN_HZ, HOP, SAMPLE_RATE
root = '/work/shared/data/whistle/runswift2015-robot-triggered'
files = open('/root/work-whistle/files.txt').read().split()
auto = json.load(open('/root/work-whistle/auto.json'))
idx = [int(a) for a in sys.argv[2:]]
fig, axs = plt.subplots(3, 4, figsize=(20, 12))
for ax, i in zip(axs.flat, idx):
    f = files[i]
    x, sr = read_wav(os.path.join(root, f))
    db = db_spectrum(resample_to_48k(x[:,0], sr))
    nb = int(8000/BIN_HZ); t = len(db)*HOP/SAMPLE_RATE
    ax.imshow(db[:, :nb].T, origin='lower', aspect='auto', extent=[0, t, 0, 8], vmin=db.max()-60, vmax=db.max(), cmap='magma')
    for s,e in auto[f]['iv']: ax.plot([s,e],[7.7,7.7],'c-',lw=4)
    ax.set_title(f'#{i} {f} peak={np.abs(x).max():.2f}', fontsize=10); ax.set_xticks(np.arange(0,2.01,0.1)); ax.tick_params(labelsize=7); ax.grid(alpha=0.3)
for ax in axs.flat[len(idx):]: ax.axis('off')
fig.tight_layout(); fig.savefig(sys.argv[1], dpi=60)
