#!/usr/bin/env python3
"""Checks the test viewer (scripts/live_client.py) against Foxglove's own
reference server (the `foxglove-sdk` package's WebSocket server), so the
viewer that tests `saccade run --live` is known to speak the protocol as
Foxglove does, not only as saccade does.

The reference server publishes a `foxglove.RawImage` on `/search/image`
(its protobuf schema, the SDK's own) and a JSON message with a JSON schema
on `/saccade/stage`; the viewer must decode one of each. Exit status 0
when it does.

    python3 scripts/check_live_client.py
"""

import json
import os
import socket
import subprocess
import sys
import threading
import time

import foxglove
from foxglove.channels import RawImageChannel
from foxglove.messages import RawImage

HERE = os.path.dirname(os.path.abspath(__file__))

# The SDK takes object schemas only (saccade's targets are an array of
# objects; the check is of the viewer, not of saccade's schemas).
STAGE_SCHEMA = {
    "type": "object",
    "properties": {"stage": {"type": "integer"}, "rig_time_s": {"type": "number"}},
    "required": ["stage", "rig_time_s"],
}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main():
    port = free_port()
    server = foxglove.start_server(name="reference", host="127.0.0.1", port=port)
    images = RawImageChannel("/search/image")
    stages = foxglove.Channel("/saccade/stage", schema=STAGE_SCHEMA)
    stop = threading.Event()

    def publish():
        t = 0
        while not stop.is_set():
            t += 1_000_000
            images.log(RawImage(width=4, height=2, encoding="rgb8", step=12, data=bytes(24)), log_time=t)
            stages.log({"stage": t // 1_000_000, "rig_time_s": t / 1e9}, log_time=t)
            time.sleep(0.01)

    publisher = threading.Thread(target=publish)
    publisher.start()
    try:
        out = subprocess.run(
            [sys.executable, os.path.join(HERE, "live_client.py"), f"ws://127.0.0.1:{port}",
             "/search/image", "/saccade/stage", "--patience", "30"],
            capture_output=True, text=True, timeout=60)
    finally:
        stop.set()
        publisher.join()
        server.stop()
    if out.returncode != 0:
        sys.exit(f"the test viewer failed against the reference server: {out.stderr.strip()}")
    seen = json.loads(out.stdout)
    image = seen["topics"]["/search/image"].get("image")
    if image != [4, 2, "rgb8"]:
        sys.exit(f"the test viewer decoded the reference server's image as {image}")
    if seen["topics"]["/saccade/stage"].get("items") != 1:
        sys.exit(f"the test viewer read the reference server's JSON as {seen['topics']['/saccade/stage']}")
    print("the test viewer decodes the reference server's protobuf image and JSON message")


if __name__ == "__main__":
    main()
