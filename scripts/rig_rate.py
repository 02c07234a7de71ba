"""Recall at 200 and 400 gazes, AP, rig gazes per second (over the
whole run, and from the first gaze on, after the wait for the first map)
and the median rig time to recall 0.5 and 0.9
of `saccade run --budget 400` on paper-outdoor scene seeds FIRST..FIRST+N-1,
two runs at a time: the figures of docs/timing.md.

Usage: python3 scripts/rig_rate.py BIN FIRST N [--search-seeds K] [RUN FLAGS...]
e.g.   python3 scripts/rig_rate.py target/release/saccade 0 11 --travel-aware

With --search-seeds K every scene runs K times, with `--seed 0..K-1`, and
the figures are over all K·N runs: a difference between two searches of
less than the spread between search seeds (about ±0.003 recall @400 on
the tuning scenes) is noise.
"""
import json, subprocess, sys, concurrent.futures as cf
bin_, first, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
extra = sys.argv[4:]
search_seeds = 1
if extra[:1] == ['--search-seeds']:
    if len(extra) < 2 or not extra[1].isdigit() or int(extra[1]) < 1:
        sys.exit('--search-seeds needs a count of at least 1\n' + __doc__)
    search_seeds, extra = int(extra[1]), extra[2:]
def one(job):
    seed, search = job
    flags = ['--seed', str(search)] if search_seeds > 1 else []
    out = subprocess.run([bin_, 'run', '--quiet', '--json', '--scene-seed', str(seed), '--budget', '400'] + flags + extra,
                         capture_output=True, text=True)
    r = json.loads(out.stdout)
    def at(b):
        used, rec = 0, r['panorama_recall']
        for row in r['per_stage']:
            used += row['particles']
            if used > b: break
            rec = row['recall'] if row['recall'] is not None else rec
        return rec
    wait = r['host_charged']['map_wait_s']
    def time_to(x):
        # As `saccade bench` reads it: the panorama's targets count once
        # its map took effect, then the end of the first stage to reach x.
        if r['panorama_recall'] >= x:
            return r['per_stage'][0]['host']['map_wait_ns'] * 1e-9
        return next((row['rig_time_s'] for row in r['per_stage']
                     if row['recall'] is not None and row['recall'] >= x), float('inf'))
    return dict(seed=seed, r200=at(200), r400=at(400), gps=r['particles_used']/r['rig_time_s'],
                gps_search=r['particles_used']/(r['rig_time_s']-wait), rig=r['rig_time_s'], ap=r['ap'],
                found=r['targets_found'], total=r['targets_total'], t50=time_to(0.5), t90=time_to(0.9))
with cf.ThreadPoolExecutor(2) as ex:
    rows = list(ex.map(one, [(s, k) for k in range(search_seeds) for s in range(first, first+n)]))
m = lambda k: sum(r[k] for r in rows)/len(rows)
med = lambda k: sorted(r[k] for r in rows)[len(rows)//2]
print('seeds %d..%d%s: recall@200 %.3f  recall@400 %.3f (%d/%d)  AP %.3f  rig gazes/s %.0f  after first map %.0f  rig %.3f s  median s to recall 0.5 %.3f, 0.9 %.3f' % (
    first, first+n-1, ' x %d search seeds' % search_seeds if search_seeds > 1 else '', m('r200'), m('r400'), sum(r['found'] for r in rows), sum(r['total'] for r in rows), m('ap'), m('gps'), m('gps_search'), m('rig'), med('t50'), med('t90')))
