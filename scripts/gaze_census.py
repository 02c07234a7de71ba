"""Where a search's gazes and rig time go, from its recordings: gazes by
origin (stage 0's objects and regions, later stages' proposal children,
exploration draws and travel-aware route gazes) with the share of each
whose frame gave a detection; then the rig time from the first gaze on
beyond one frame period a gaze, split without remainder into the stage
boundaries (the host's planning, the detector's tail and the stage's
first hop), the hops within the free reach (2.0° on the paper's rig) and
the longer hops, by the origin of the gaze they go to; and what a rate of
393 gazes a rig second (90 % of the camera's 437 fps) would leave for it.
The figures of docs/timing.md's "Rate against recall at a budget".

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
# 90 % of the camera's rate: issue 28's target, the budget line's rate.
TARGET_RATE = 393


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


def tally(rec, gazes, detected, long_hops, excess_ns, total):
    """Adds one recording's gazes and hops to the counts; returns its last
    trigger (None if it has no gazes)."""
    last_trigger = None
    for stage in sorted(rec["mirror"]):
        items = rec["mirror"][stage]
        origin = {p["index"]: origin_name(p["origin"]) for p in rec["particles"][stage]}
        with_detection = {d["index"] for d in rec["detections"].get(stage, [])}
        visits = sorted(items, key=lambda x: x["order"])
        for i, visit in enumerate(visits):
            o = origin[visit["index"]]
            gazes[o] += 1
            detected[o] += visit["index"] in with_detection
            total["gazes"] += 1
            if last_trigger is None:
                # The run's first gaze: what came before it is the
                # wait for the first map, not the search's.
                last_trigger = visit["trigger_ns"]
                continue
            # From the previous trigger to this one: the previous
            # exposure, the hop to this gaze and any wait.
            took = visit["trigger_ns"] - last_trigger
            last_trigger = visit["trigger_ns"]
            total["ns"] += took
            # Signed: a gaze whose command was refused is triggered
            # at once, less than a period after the one before.
            beyond = took - PERIOD_NS
            if i == 0:
                # Across a stage boundary: the host's planning and the
                # detector's tail, then the stage's first hop.
                total["boundaries"] += 1
                total["boundary_ns"] += beyond
                continue
            at = visit["gaze"]
            # No move (a refused command): counted as a short hop.
            came = visit["moved"]["from"] if visit.get("moved") else at
            hop = max(abs(at[0] - came[0]), abs(at[1] - came[1]))
            if hop > FREE_REACH_DEG:
                key = ("stage 0" if stage == 0 else "later", o)
                long_hops[key] += 1
                excess_ns[key] += beyond
                total["long"] += 1
                total["long_ns"] += took
            else:
                total["short_ns"] += beyond
            total["within"] += 1
            total["within_ns"] += took
    return last_trigger


def main(paths):
    gazes, detected = collections.Counter(), collections.Counter()
    long_hops, excess_ns = collections.Counter(), collections.Counter()
    total = {"gazes": 0, "ns": 0, "long": 0, "long_ns": 0, "span_ns": 0,
             "boundary_ns": 0, "boundaries": 0, "short_ns": 0, "within": 0, "within_ns": 0}
    for path in paths:
        try:
            rec = stages(path)
        except Exception as e:  # not MCAP, cut short, unreadable
            sys.exit(f"{path}: cannot read it as a recording: {e}")
        if not rec["mirror"] or not rec["particles"]:
            sys.exit(f"{path}: no /saccade/mirror and /saccade/particles stages; "
                     "give it a recording of `saccade run --record`")
        try:
            last_trigger = tally(rec, gazes, detected, long_hops, excess_ns, total)
        except (KeyError, TypeError, IndexError) as e:  # a field missing or of another kind
            sys.exit(f"{path}: not a recording this census can read (no {e} where it looks); "
                     "give it a recording of `saccade run --record`")
        if last_trigger is not None:
            # The run's last gaze: one frame period.
            total["span_ns"] += PERIOD_NS
    runs = len(paths)
    if total["gazes"] == 0:
        sys.exit("no gazes in these recordings: give it recordings of `saccade run --record` "
                 "with a budget of at least one gaze")
    span = total["ns"] + total["span_ns"]
    print(f"{runs} runs, {total['gazes']} gazes, {span / total['gazes'] * 1e-6:.2f} ms a gaze from the first on")
    within = max(total["within"], 1)
    print(f"hops within a stage longer than {FREE_REACH_DEG}°: {total['long'] / within:.0%} of them, "
          f"{total['long_ns'] / max(total['within_ns'], 1):.0%} of the rig time between their triggers")
    for o, n in gazes.most_common():
        print(f"  {o:<9} {n:>6} gazes ({n / total['gazes']:.0%}), {detected[o] / n:.0%} with a detection")
    print("rig time beyond a frame period, ms a run:")
    beyond = span - total["gazes"] * PERIOD_NS
    print(f"  all               {beyond / runs * 1e-6:>7.1f}")
    print(f"  stage boundaries  {total['boundary_ns'] / runs * 1e-6:>7.1f}  "
          f"({total['boundaries']} {'boundary' if total['boundaries'] == 1 else 'boundaries'}: "
          "planning, the detector's tail, the first hop)")
    print(f"  short hops        {total['short_ns'] / runs * 1e-6:>7.1f}")
    print("  long hops by where they go: count, ms a run")
    for key, n in sorted(long_hops.items(), key=lambda kv: -excess_ns[kv[0]]):
        print(f"    {key[0]:<7} {key[1]:<9} {n:>6} {excess_ns[key] / runs * 1e-6:>7.1f}")
    allowed = total["gazes"] * (1e9 / TARGET_RATE - PERIOD_NS)
    print(f"at {TARGET_RATE} gazes a rig second these gazes may take {allowed / runs * 1e-6:.1f} ms a run "
          f"beyond frame periods; they took {beyond / runs * 1e-6:.1f} "
          f"({total['gazes'] / (span * 1e-9):.0f} gazes a rig second from the first gaze)")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
