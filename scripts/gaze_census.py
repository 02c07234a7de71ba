"""Where a search's gazes and rig time go, from its recordings: gazes by
origin (stage 0's objects and regions, later stages' proposal children,
exploration draws and travel-aware route gazes) with the share of each
whose frame gave a detection, and the mirror hops longer than the free
reach (2.0° on the paper's rig) with the rig time they take beyond a
frame period, by the origin of the gaze they go to. The figures of
docs/timing.md's "Rate against recall at a budget".

Usage: python3 scripts/gaze_census.py REC.mcap [REC.mcap ...]
e.g.   for s in $(seq 100 107); do
         target/release/saccade run --quiet --scene-seed $s --budget 400 \\
           --record /tmp/c$s.mcap --record-images none; done
       python3 scripts/gaze_census.py /tmp/c1*.mcap
"""

import collections
import json
import sys

from mcap.reader import make_reader

FREE_REACH_DEG = 2.0
# The search camera's frame period at 437 fps.
PERIOD_NS = 1e9 / 437


def stages(path):
    """Per topic, per stage, the stage's items."""
    out = collections.defaultdict(dict)
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "json":
                continue
            body = json.loads(message.data)
            if "stage" in body and "items" in body:
                out[channel.topic.rsplit("/", 1)[-1]][body["stage"]] = body["items"]
    return out


def origin_name(origin):
    # "Proposal", or {"Object": 3} for the origins that carry an index.
    return origin if isinstance(origin, str) else next(iter(origin))


def main(paths):
    gazes, detected = collections.Counter(), collections.Counter()
    long_hops, excess_ns = collections.Counter(), collections.Counter()
    total = {"gazes": 0, "ns": 0, "long": 0, "long_ns": 0}
    for path in paths:
        try:
            rec = stages(path)
        except Exception as e:  # not MCAP, cut short, unreadable
            sys.exit(f"{path}: cannot read it as a recording: {e}")
        if not rec["mirror"] or not rec["particles"]:
            sys.exit(f"{path}: no /saccade/mirror and /saccade/particles stages; "
                     "give it a recording of `saccade run --record`")
        for stage, items in rec["mirror"].items():
            origin = {p["index"]: origin_name(p["origin"]) for p in rec["particles"][stage]}
            with_detection = {d["index"] for d in rec["detections"].get(stage, [])}
            visits = sorted(items, key=lambda x: x["order"])
            for i, visit in enumerate(visits):
                at = visit["gaze"]
                came = visit["moved"]["from"] if visit.get("moved") else at
                hop = max(abs(at[0] - came[0]), abs(at[1] - came[1]))
                # A stage's last gaze: one frame period (the stage boundary
                # is host time, not the tour's).
                took = visits[i + 1]["trigger_ns"] - visit["trigger_ns"] if i + 1 < len(visits) else PERIOD_NS
                o = origin[visit["index"]]
                gazes[o] += 1
                detected[o] += visit["index"] in with_detection
                total["gazes"] += 1
                total["ns"] += took
                if hop > FREE_REACH_DEG:
                    key = ("stage 0" if stage == 0 else "later", o)
                    long_hops[key] += 1
                    excess_ns[key] += max(took - PERIOD_NS, 0)
                    total["long"] += 1
                    total["long_ns"] += took
    runs = len(paths)
    print(f"{runs} runs, {total['gazes']} gazes, {total['ns'] / total['gazes'] * 1e-6:.2f} ms a gaze")
    print(f"hops longer than {FREE_REACH_DEG}°: {total['long'] / total['gazes']:.0%} of the gazes, "
          f"{total['long_ns'] / total['ns']:.0%} of the rig time between triggers")
    for o, n in gazes.most_common():
        print(f"  {o:<9} {n:>6} gazes ({n / total['gazes']:.0%}), {detected[o] / n:.0%} with a detection")
    print("long hops by where they go: count, ms a run beyond a frame period")
    for key, n in sorted(long_hops.items(), key=lambda kv: -excess_ns[kv[0]]):
        print(f"  {key[0]:<7} {key[1]:<9} {n:>6} {excess_ns[key] / runs * 1e-6:>7.1f}")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
