"""Can a ranking of the output targets do better than
`Target::output_score()`? Reads the JSON lines of

    cargo run --release --example diagnose -- dump learned 16 100 > /tmp/dump.jsonl
    python3 scripts/ranking_study.py /tmp/dump.jsonl

and prints the mean AP per scene (VOC all-point, as `saccade::eval`) of the
output score beside a logistic ranker over what a target carries (log
confidence, log σ now and when first found, log box area, |log aspect|,
looks, found in the panorama). The ranker learns which output is each
truth's best match; it is fitted on half the scenes and scored on the
other half, both ways round.
"""

import json
import math
import sys
from collections import defaultdict

import numpy as np


def load(path):
    """Truths per scene, outputs per scene, and each scene's own line."""
    truths, outputs, scenes = {}, defaultdict(list), {}
    for line in open(path):
        d = json.loads(line)
        if "truths" in d:
            truths[d["seed"]] = d["truths"]
            scenes[d["seed"]] = d
        else:
            outputs[d["seed"]].append(d)
    return truths, outputs, scenes


def first_matches(outs, key):
    """In `key` order, each output's index with the truth it is the first
    match of (its best-overlapping one not yet taken), or None."""
    order = sorted(range(len(outs)), key=lambda i: (-key(outs[i]), i))
    used = set()
    for i in order:
        free = [(k, iou) for k, iou in outs[i]["matches"] if k not in used]
        k = max(free, key=lambda m: m[1])[0] if free else None
        if k is not None:
            used.add(k)
        yield i, k


def average_precision(n, outs, key):
    tp, fp, points = 0, 0, []
    for _, k in first_matches(outs, key):
        if k is not None:
            tp += 1
        else:
            fp += 1
        points.append((tp / n, tp / (tp + fp)))
    ap, prev = 0.0, 0.0
    for i, (r, _) in enumerate(points):
        ap += (r - prev) * max(p for _, p in points[i:])
        prev = r
    return ap


def features(o):
    return [
        math.log(max(o["conf"], 1e-4)),
        math.log(max(o["sigma"], 1e-4)),
        math.log(max(o["first_sigma"], 1e-4)),
        math.log(o["w"] * o["h"] + 1e-6),
        abs(math.log(o["w"] / o["h"])),
        math.log1p(o["obs"]),
        float(o["pano"]),
        1.0,
    ]


def mark_best_matches(outputs):
    """Each truth's best-overlapping output is the one a ranker should put first."""
    for outs in outputs.values():
        best = {}
        for i, o in enumerate(outs):
            for k, iou in o["matches"]:
                if k not in best or iou > best[k][1]:
                    best[k] = (i, iou)
        firsts = {i for i, _ in best.values()}
        for i, o in enumerate(outs):
            o["best"] = i in firsts


def fit(outputs, seeds):
    x = np.array([features(o) for s in seeds for o in outputs[s]])
    y = np.array([float(o["best"]) for s in seeds for o in outputs[s]])
    w = np.zeros(x.shape[1])
    for _ in range(5000):
        p = 1 / (1 + np.exp(-x @ w))
        w -= 0.5 * (x.T @ (p - y) / len(y) + 1e-3 * w)
    return w


def main(path):
    truths, outputs, _ = load(path)
    mark_best_matches(outputs)
    seeds = sorted(truths)
    halves = [seeds[: len(seeds) // 2], seeds[len(seeds) // 2 :]]
    for train, test in [halves, halves[::-1]]:
        w = fit(outputs, train)
        mean_ap = lambda key: np.mean([average_precision(truths[s], outputs[s], key) for s in test])
        base = mean_ap(lambda o: o["score"])
        ranked = mean_ap(lambda o: float(np.dot(w, features(o))))
        print(f"scenes {test[0]}–{test[-1]}: output score AP {base:.3f}, logistic ranker AP {ranked:.3f}")


if __name__ == "__main__":
    main(sys.argv[1])
