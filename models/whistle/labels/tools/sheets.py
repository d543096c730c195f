# Labelling helper used for labels/runswift2015.csv (scratch paths under /root/work-whistle; see README 'Labels').
import sys, glob, os
sys.path.insert(0, '/work/main/models/whistle')
import numpy as np, matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt
from features import read_wav, resample_to_48k, db_spectrum, BIN_HZ, HOP, SAMPLE_RATE
root = '/work/shared/data/whistle/runswift2015-robot-triggered'
files = sorted(os.path.relpath(p, root) for p in glob.glob(root + '/*/*.wav'))
open('/root/work-whistle/files.txt','w').write('\n'.join(files)+'\n')
per = 24
for s in range(0, len(files), per):
    fig, axs = plt.subplots(6, 4, figsize=(20, 18))
    for ax, (i, f) in zip(axs.flat, enumerate(files[s:s+per], start=s)):
        x, sr = read_wav(os.path.join(root, f))
        db = db_spectrum(resample_to_48k(x[:,0], sr))
        nb = int(6000/BIN_HZ)
        t = len(db)*HOP/SAMPLE_RATE
        ax.imshow(db[:, :nb].T, origin='lower', aspect='auto', extent=[0, t, 0, 6], vmin=db.max()-70, vmax=db.max(), cmap='magma')
        ax.set_title(f'#{i} {f}', fontsize=9); ax.set_yticks([0,1,2,3,4,5,6]); ax.set_xticks(np.arange(0,2.01,0.25)); ax.tick_params(labelsize=7); ax.grid(alpha=0.25)
    for ax in axs.flat[len(files[s:s+per]):]: ax.axis('off')
    fig.tight_layout(); fig.savefig(f'/root/work-whistle/sheets/sheet{s//per:02d}.png', dpi=55); plt.close(fig)
