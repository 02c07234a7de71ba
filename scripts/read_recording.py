"""Reads a saccade recording with the official Python MCAP reader and checks
every message: JSON channels parse and carry the fields their embedded
schema requires (at the top level and in each item), Foxglove channels
decode as protobuf with the schemas embedded in the file. Prints counts per
topic; exits non-zero on the first message that does not decode.

Usage: python3 scripts/read_recording.py FILE.mcap
"""

import collections
import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    counts = collections.Counter()
    decoder = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[decoder])
        header = reader.get_header()
        assert header.profile == "saccade", header.profile
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", schema.encoding
                spec = json.loads(schema.data)
                body = json.loads(message.data)
                for key in spec["required"]:
                    assert key in body, (channel.topic, key)
                item_spec = spec["properties"].get("items", {}).get("items", {})
                for item in body.get("items", []):
                    for key in item_spec.get("required", []):
                        assert key in item, (channel.topic, key)
            elif channel.message_encoding == "protobuf":
                decode = decoder.decoder_for("protobuf", schema)
                msg = decode(message.data)
                if schema.name == "foxglove.RawImage":
                    assert len(msg.data) == msg.step * msg.height, channel.topic
                    stamp = msg.timestamp.seconds * 10**9 + msg.timestamp.nanos
                    assert stamp == message.log_time, (stamp, message.log_time)
            else:
                raise AssertionError(f"unexpected encoding {channel.message_encoding}")
            counts[channel.topic] += 1
        summary = reader.get_summary()
        total = sum(counts.values())
        assert summary.statistics.message_count == total, (summary.statistics.message_count, total)
    for topic, n in sorted(counts.items()):
        print(f"{topic} {n}")
    print(f"messages {total}")


if __name__ == "__main__":
    main(sys.argv[1])
