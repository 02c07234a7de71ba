#!/usr/bin/env python3
"""What the live view costs the run: `saccade run` side by side without
`--live`, with `--live` and no viewer, with a viewer that reads everything
(scripts/live_client.py, subscribed to every channel), and with one that
never reads. The modes take turns, so they share the machine's slow and
fast spells. Prints the host's compute time per run and against the run
without `--live`.

    python3 scripts/live_bench.py target/release/saccade [--rounds 4] [--budget 1600]
"""

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stalled(port):
    """A viewer that subscribes to every channel and never reads: a raw
    handshake, one subscribe frame (masked, as a client's must be)."""
    end = time.monotonic() + 60
    while True:
        try:
            s = socket.create_connection(("127.0.0.1", port))
            break
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.02)
    s.sendall(
        b"GET / HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
        b"Sec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n"
    )
    # The server's 101; after it, nothing more is read.
    answer = b""
    while b"\r\n\r\n" not in answer:
        chunk = s.recv(1)
        if not chunk:
            sys.exit("the live view closed the handshake")
        answer += chunk
    subs = ",".join(f'{{"id":{c},"channelId":{c}}}' for c in range(1, 13))
    payload = f'{{"op":"subscribe","subscriptions":[{subs}]}}'.encode()
    mask = b"\x01\x02\x03\x04"
    header = bytes([0x81, 0x80 | 126]) + len(payload).to_bytes(2, "big") + mask
    s.sendall(header + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
    return s


def run(binary, budget, mode):
    args = [binary, "run", "--budget", str(budget), "--quiet", "--json"]
    viewer = None
    if mode != "no --live":
        port = free_port()
        args += ["--live", str(port)]
    if mode in ("reading viewer, all frames", "viewer that never reads"):
        args += ["--live-images", "all"]
    out_f, err_f = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    proc = subprocess.Popen(args, stdout=out_f, stderr=err_f)
    if mode.startswith("reading viewer"):
        viewer = subprocess.Popen(
            [sys.executable, os.path.join(HERE, "live_client.py"), f"ws://127.0.0.1:{port}", "all", "--until-closed"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    elif mode == "viewer that never reads":
        viewer = stalled(port)
    # The run's own CPU time, apart from the viewer's (which on this
    # machine shares its cores).
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    out_f.seek(0)
    err_f.seek(0)
    out, err = out_f.read(), err_f.read()
    if proc.returncode != 0:
        sys.exit(f"{mode}: {err.decode()}")
    if isinstance(viewer, subprocess.Popen):
        viewer.communicate(timeout=60)
    elif viewer is not None:
        viewer.close()
    report = json.loads(out)
    report["cpu_s"] = usage.ru_utime + usage.ru_stime
    return report


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("binary")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--budget", type=int, default=1600,
                    help="gazes a run (long enough that a viewer, which connects as the run starts, sees most of it)")
    args = ap.parse_args()
    modes = ["no --live", "--live, no viewer", "reading viewer, hits", "reading viewer, all frames",
             "viewer that never reads"]
    times = {m: [] for m in modes}
    writing = {m: [] for m in modes}
    cpu = {m: [] for m in modes}
    live = {}
    decisions = {}
    for _ in range(args.rounds):
        for m in modes:
            r = run(args.binary, args.budget, m)
            times[m].append(r["compute_time_s"])
            writing[m].append(r["recording_time_s"])
            cpu[m].append(r["cpu_s"])
            live[m] = r.get("live")
            decisions.setdefault(m, (r["particles_used"], r["recall"], r["rig_time_s"]))
    base = statistics.median(times["no --live"])
    print(f"`saccade run --budget {args.budget}`, {args.rounds} rounds, modes in turns; compute: the run's host "
          "wall time; of it, making and offering the view's messages (recording_time_s)")
    print()
    print("| mode | compute, s, each round | median | against no --live | of it, the view's messages, s "
          "| the run's CPU s (median) | against no --live | viewers | sent | dropped |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    cpu_base = statistics.median(cpu["no --live"])
    for m in modes:
        med = statistics.median(times[m])
        l = live[m] or {}
        print(f"| {m} | {', '.join(f'{t:.2f}' for t in times[m])} | {med:.2f} | {100 * (med / base - 1):+.1f} % "
              f"| {statistics.median(writing[m]):.3f} | {statistics.median(cpu[m]):.2f} "
              f"| {100 * (statistics.median(cpu[m]) / cpu_base - 1):+.1f} % "
              f"| {l.get('clients', '–')} | {l.get('sent', '–')} | {l.get('dropped', '–')} |")
    same = len(set(decisions.values())) == 1
    print()
    print("decisions (gazes, recall, rig time) the same in every mode:", "yes" if same else f"NO: {decisions}")


if __name__ == "__main__":
    main()
