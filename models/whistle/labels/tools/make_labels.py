# Labelling helper used for labels/runswift2015.csv (scratch paths under /root/work-whistle; see README 'Labels').
import json, csv
files = open('/root/work-whistle/files.txt').read().split()
auto = json.load(open('/root/work-whistle/auto.json'))
gear = set([1,2,4] + list(range(126,147)))
none = set([82,83,84,89,90,91,92,93,94,95])
unclear = {96: 'narrow-ish 3.6-3.8 kHz band over whole clip inside broadband noise; source unknown',
           98: 'quiet steady 2.8 kHz tone 0.55-2.0 s, no trill/AM; possibly distant whistle or electronic tone'}
override = {5: (1.381, 2.011), 61: (1.627, 2.011), 97: (1.65, 2.011), 114: (1.45, 2.011)}
ignore = {6: [(0.35, 1.74)], 30: [(0.69, 1.06)], 35: [(0.0, 0.17)], 61: [(0.28, 1.62)], 122: [(0.3, 1.74)], 49: [(1.25, 1.72)]}
notes = {5: 'loud pealess/multi-partial whistle 3.4-4.3 kHz', 97: 'multi-partial whistle 2.4-3.2 kHz, auto onset too late: set by eye',
         114: 'fuzzy multi-partial band 2.3-2.8 kHz (pealess whistle); voice arcs at 1.1 s', 139: 'gear whine plus a voice swoop at 1.75-2.0 s; no whistle line',
         6: 'steady 2.8 kHz tone 0.35-1.74 s ignored (unclear source)', 30: 'steady 3.05 kHz tone 0.69-1.06 ignored', 35: 'tail of a 3 kHz tone at clip start ignored',
         61: 'steady 2.5 kHz tone 0.28-1.62 ignored; whistle 3.6-4 kHz', 122: 'steady 2.85 kHz tone 0.3-1.74 ignored', 49: 'whistle onset 1.3-1.6 s ignored (weak start)'}
rows = []
for i, f in enumerate(files):
    a = auto[f]
    if i in gear:
        lab, iv, f0, note = 'gear_only', [], '', notes.get(i, 'only gear whine ~1.9-2.25 kHz band (+harmonics)')
    elif i in none:
        lab, iv, f0, note = 'none', [], '', 'broadband wandering noise band 3-4.5 kHz (+ ~1.8 kHz-spaced partials), no narrow whistle line'
    elif i in unclear:
        lab, iv, f0, note = 'unclear', [], '', unclear[i]
    else:
        lab = 'whistle'
        k = [j for j, (s, e) in enumerate(a['iv']) if e >= 1.95][-1]
        s, e = a['iv'][k]; f0 = round(a['f0'][k])
        if i in override: s, e = override[i]
        iv = [(s, e)]; note = notes.get(i, 'whistle at end of clip (trigger)')
    rows.append(dict(file=f, label=lab, intervals=';'.join(f'{s:.3f}-{e:.3f}' for s, e in iv), f0_hz=f0,
                     ignore=';'.join(f'{s:.3f}-{e:.3f}' for s, e in ignore.get(i, [])), note=note))
with open('/work/main/models/whistle/labels/runswift2015.csv', 'w', newline='') as fh:
    w = csv.DictWriter(fh, fieldnames=list(rows[0])); w.writeheader(); w.writerows(rows)
from collections import Counter; print(Counter(r['label'] for r in rows))
