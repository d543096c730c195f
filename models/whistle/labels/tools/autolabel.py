# Labelling helper used for labels/runswift2015.csv (scratch paths under /root/work-whistle; see README 'Labels').
import sys, os, json
sys.path.insert(0, '/work/main/models/whistle')
import numpy as np
from features import read_wav, resample_to_48k, db_spectrum, BIN_HZ, HOP, WINDOW, SAMPLE_RATE
root = '/work/shared/data/whistle/runswift2015-robot-triggered'
files = open('/root/work-whistle/files.txt').read().split()
lo, hi = int(2300/BIN_HZ), int(4500/BIN_HZ)
out = {}
def runs(mask):
    r=[]; i=0; n=len(mask)
    while i<n:
        if mask[i]:
            j=i
            while j<n and mask[j]: j+=1
            r.append([i,j-1]); i=j
        else: i+=1
    return r
for f in files:
    x, sr = read_wav(os.path.join(root, f))
    db = db_spectrum(resample_to_48k(x[:,0], sr))
    band = db[:, lo:hi+1]
    pk = band.argmax(1) + lo
    pv = band.max(1)
    prom = np.zeros(len(db))
    for k in range(len(db)):
        b = pk[k]; nb = np.r_[db[k, max(b-20,0):max(b-3,0)], db[k, b+4:b+21]]
        prom[k] = pv[k] - np.median(nb)
    floor = np.percentile(pv, 20)
    m = (prom > 18) & (pv > floor + 10)
    # close gaps <=2
    r = runs(m)
    merged=[]
    for a,b in r:
        if merged and a - merged[-1][1] <= 3: merged[-1][1]=b
        else: merged.append([a,b])
    merged=[[a,b] for a,b in merged if b-a+1>=4]
    ivs=[]; f0=[]
    for a,b in merged:
        s=(a*HOP)/SAMPLE_RATE + (WINDOW/2-HOP/2)/SAMPLE_RATE; e=(b*HOP)/SAMPLE_RATE+(WINDOW/2+HOP/2)/SAMPLE_RATE
        ivs.append([round(s,3), round(min(e, len(x)/sr),3)]); f0.append(float(np.median(pk[a:b+1])*BIN_HZ))
    # gear
    gb = db[:, int(1850/BIN_HZ):int(2300/BIN_HZ)]
    out[f] = dict(iv=ivs, f0=f0, nfr=len(db), dur=len(x)/sr)
json.dump(out, open('/root/work-whistle/auto.json','w'), indent=0)
for i,f in enumerate(files): print(i, f, out[f]['iv'], [round(v) for v in out[f]['f0']])
