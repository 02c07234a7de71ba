"""Where AP goes: reads the JSON lines of

    cargo run --release --example diagnose -- dump learned 64 100 > /tmp/dump.jsonl
    python3 scripts/ap_costs.py /tmp/dump.jsonl

and sorts every output target that is not a truth's first match (in
output-score order) into a duplicate of a truth already matched (by the
truth's speed: a moving car leaves a trail of targets) or an unmatched one
(by its looks and by what lies under it: a truth's edge, a distractor, an
occluder or nothing). For each kind it prints how many there are, how many
rank above the scene's lowest-scored hit, and how much the mean AP per
scene would gain without them.
"""

import sys
from collections import Counter

import numpy as np

from ranking_study import average_precision, first_matches, load

FAST_DPS = 8.0


def false_positive_kind(o, speeds):
    """Why an output that is no truth's first match counts against AP."""
    if o["matches"]:
        v = speeds[max(o["matches"], key=lambda m: m[1])[0]]
        return "duplicate: " + ("fast" if v >= FAST_DPS else "slow" if v > 0 else "still") + " truth"
    looks = "0 looks" if o["obs"] == 0 else "1 look" if o["obs"] == 1 else "2+ looks"
    if o["near"] < 2.0:
        under = "a truth's edge"
    elif o["distractor"][0] < 1.5:
        under = "a distractor"
    elif o["occluder"] < 1.5:
        under = "an occluder"
    else:
        under = "background"
    return f"unmatched, {looks}, on {under}"


def main(path):
    truths, outputs, scenes = load(path)
    score = lambda o: o["score"]
    kinds = {}
    for s, outs in outputs.items():
        kinds[s] = [None] * len(outs)
        for i, k in first_matches(outs, score):
            kinds[s][i] = "hit" if k is not None else false_positive_kind(outs[i], scenes[s]["speeds"])
    seeds = sorted(truths)
    base = np.mean([average_precision(truths[s], outputs[s], score) for s in seeds])
    print(f"{len(seeds)} scenes, mean AP {base:.4f}")
    count, above = Counter(), Counter()
    for s in seeds:
        hits = [o["score"] for o, k in zip(outputs[s], kinds[s]) if k == "hit"]
        low = min(hits, default=0.0)
        for o, k in zip(outputs[s], kinds[s]):
            count[k] += 1
            above[k] += o["score"] >= low
    print(f"{'kind':<44} {'n':>5} {'above':>6} {'AP without':>10}")
    for k in sorted(count):
        if k == "hit":
            continue
        ap = np.mean(
            [
                average_precision(
                    truths[s],
                    [o for o, kk in zip(outputs[s], kinds[s]) if kk != k],
                    score,
                )
                for s in seeds
            ]
        )
        print(f"{k:<44} {count[k]:>5} {above[k]:>6} {ap - base:>+10.4f}")


if __name__ == "__main__":
    main(sys.argv[1])
