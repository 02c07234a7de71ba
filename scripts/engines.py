"""The default search through each engine, side by side: recall and AP of
`saccade run --budget B` with the learned pair on tract (the default) and
on ONNX Runtime (`learned:backend=ort` for both models), on paper-outdoor
scene seeds FIRST..FIRST+N-1, each with search seeds 0..S-1, two runs at
a time. Prints each engine's mean and the paired difference (tract − ort)
with its standard error over scenes (each scene's runs averaged first);
docs/RESULTS.md, "The two engines".

The search seeds average out what a single run cannot: the search turns
differences of 1e-6 between the engines' outputs into different decisions
(`tests/backends.rs` bounds the outputs), so one run a scene measures
where each run's chain of thresholds happened to fall as much as the
engines.

Usage: python3 scripts/engines.py BIN FIRST N S [RUN FLAGS...]
e.g.   python3 scripts/engines.py target/release/saccade 0 11 8
       python3 scripts/engines.py target/release/saccade 0 11 8 --host-time none
"""
import concurrent.futures as cf
import json
import subprocess
import sys

bin_, first, n, s = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
extra = sys.argv[5:]
budget = '400'
ENGINES = {'tract': [], 'ort': ['--detector', 'learned:backend=ort', '--segmenter', 'learned:backend=ort']}


def one(job):
    engine, scene, seed = job
    out = subprocess.run([bin_, 'run', '--quiet', '--json', '--scene-seed', str(scene), '--seed', str(seed),
                          '--budget', budget] + ENGINES[engine] + extra, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit('%s scene %d seed %d: %s' % (engine, scene, seed, out.stderr.strip()))
    r = json.loads(out.stdout)
    assert r['detector_engine'] == engine and r['segmenter_engine'] == engine, r['detector_engine']
    return job, r['recall'], r['ap']


jobs = [(e, scene, seed) for scene in range(first, first + n) for seed in range(s) for e in ENGINES]
with cf.ThreadPoolExecutor(2) as ex:
    results = list(ex.map(one, jobs))
per = {}  # (engine, scene) -> [(recall, ap)]
for (e, scene, _), rec, ap in results:
    per.setdefault((e, scene), []).append((rec, ap))
mean = lambda v: sum(v) / len(v)
scenes = range(first, first + n)
print('scene seeds %d..%d, search seeds 0..%d, %s gazes%s: %d runs' % (
    first, first + n - 1, s - 1, budget, ' ' + ' '.join(extra) if extra else '', len(results)))
for k, name in [(0, 'recall'), (1, 'AP')]:
    m = {e: [mean([x[k] for x in per[(e, sc)]]) for sc in scenes] for e in ENGINES}
    d = [a - b for a, b in zip(m['tract'], m['ort'])]
    se = (sum((x - mean(d)) ** 2 for x in d) / (len(d) - 1) / len(d)) ** 0.5 if len(d) > 1 else float('nan')
    print('%-6s tract %.3f  ort %.3f  difference %+.3f ± %.3f' % (name, mean(m['tract']), mean(m['ort']), mean(d), se))
same = sum(per[('tract', sc)] == per[('ort', sc)] for sc in scenes)
print('scenes whose runs all ended alike on both engines: %d of %d' % (same, n))
