#!/usr/bin/env python3
"""A viewer of `saccade run --live`, independent of saccade's own code.

Speaks the Foxglove WebSocket protocol (foxglove.sdk.v1, or by its older
name foxglove.websocket.v1) with the
`websockets` package: waits for the server, reads `serverInfo` and
`advertise`, subscribes to the topics named, and decodes each message it
gets with the schema the server advertised (protobuf through
google.protobuf, JSON checked with jsonschema). Prints one JSON object:
what it saw, per topic.

    python3 scripts/live_client.py ws://127.0.0.1:8765 /search/image /saccade/targets

`first_message_s` in what it prints is how long the first subscribed
message took to come, from the moment it began to connect.

Exit status 0 when every topic named gave at least --count messages that
decoded, 1 otherwise (with the reason on stderr).
"""

import argparse
import base64
import json
import struct
import sys
import time

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

# The protocol's two names: Foxglove Studio's and the Foxglove SDK's.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def connect_when_up(uri, patience_s):
    """The server may still be starting: try until it answers."""
    end = time.monotonic() + patience_s
    while True:
        try:
            return connect(uri, subprotocols=SUBPROTOCOLS, max_size=None, open_timeout=5)
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.1)


def protobuf_class(name, schema_b64):
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file
    pool = descriptor_pool.DescriptorPool()
    pending, done = list(files), set()
    # A file goes in after the files it imports.
    while pending:
        ready = [f for f in pending if set(f.dependency) <= done]
        if not ready:
            raise ValueError(f"{name}: the schema's imports do not resolve")
        for f in ready:
            pool.Add(f)
            done.add(f.name)
            pending.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("uri")
    ap.add_argument("topics", nargs="+", help="topics to subscribe to, or `all`")
    ap.add_argument("--count", type=int, default=1, help="messages to decode per topic")
    ap.add_argument("--until-closed", action="store_true", help="read everything until the server closes the connection")
    ap.add_argument("--patience", type=float, default=60.0, help="seconds to wait for the server and the messages")
    args = ap.parse_args()

    began = time.monotonic()
    with connect_when_up(args.uri, args.patience) as ws:
        watch(ws, args, began)


def watch(ws, args, began):
    if ws.subprotocol not in SUBPROTOCOLS:
        sys.exit(f"the server answered subprotocol {ws.subprotocol!r}, not one of {SUBPROTOCOLS}")
    info = json.loads(ws.recv(timeout=10))
    if info.get("op") != "serverInfo":
        sys.exit(f"the first message is {info.get('op')!r}, not serverInfo")
    channels = {}
    while True:
        msg = json.loads(ws.recv(timeout=10))
        if msg.get("op") == "advertise":
            for c in msg["channels"]:
                channels[c["topic"]] = c
            break
    if args.topics == ["all"]:
        args.topics = sorted(channels)
    missing = [t for t in args.topics if t not in channels]
    if missing:
        sys.exit(f"not advertised: {missing}; advertised: {sorted(channels)}")

    decoders = {}
    subs = []
    for sub_id, topic in enumerate(args.topics):
        c = channels[topic]
        if c["encoding"] == "protobuf":
            decoders[sub_id] = ("protobuf", protobuf_class(c["schemaName"], c["schema"]))
        elif c["encoding"] == "json":
            schema = json.loads(c["schema"])
            jsonschema.Draft7Validator.check_schema(schema)
            decoders[sub_id] = ("json", jsonschema.Draft7Validator(schema))
        else:
            sys.exit(f"{topic}: unknown encoding {c['encoding']!r}")
        subs.append({"id": sub_id, "channelId": c["id"]})
    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    seen = {t: {"messages": 0, "first_log_time_ns": None} for t in args.topics}
    times = 0
    first = None
    end = time.monotonic() + args.patience
    received = 0
    # A server that offers its time is heard from at least once.
    wants_time = "time" in info.get("capabilities", [])
    while args.until_closed or any(s["messages"] < args.count for s in seen.values()) or (wants_time and times == 0):
        if time.monotonic() > end and not args.until_closed:
            sys.exit(f"timed out; seen: {json.dumps(seen)}")
        try:
            data = ws.recv(timeout=1)
        except TimeoutError:
            continue
        except ConnectionClosed:
            if args.until_closed:
                break
            sys.exit(f"the server closed the connection first; seen: {json.dumps(seen)}")
        received += len(data)
        if isinstance(data, str):
            continue
        if data[0] == 2:
            times += 1
            continue
        if data[0] != 1:
            continue
        sub_id, log_time = struct.unpack_from("<IQ", data, 1)
        payload = data[13:]
        topic = args.topics[sub_id]
        kind, decoder = decoders[sub_id]
        s = seen[topic]
        if kind == "protobuf":
            m = decoder.FromString(payload)
            if topic.endswith("/image"):
                if len(m.data) != m.step * m.height or m.width == 0:
                    sys.exit(f"{topic}: an image of {m.width}x{m.height}, step {m.step}, holds {len(m.data)} bytes")
                s["image"] = [m.width, m.height, m.encoding]
        else:
            value = json.loads(payload)
            decoder.validate(value)
            s["items"] = len(value) if isinstance(value, list) else 1
        s["messages"] += 1
        if first is None:
            first = time.monotonic() - began
        if s["first_log_time_ns"] is None:
            s["first_log_time_ns"] = log_time
    ws.close()
    print(json.dumps({"server": info.get("name"), "subprotocol": ws.subprotocol, "bytes": received, "capabilities": info.get("capabilities"),
                      "channels": len(channels), "time_messages": times, "first_message_s": first, "topics": seen}))


if __name__ == "__main__":
    main()
