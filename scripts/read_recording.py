"""Reads a saccade recording with the official Python MCAP reader and checks
every message: JSON channels parse and validate against the JSON schema
embedded in the file (draft 2020-12, with the `jsonschema` package), Foxglove channels
decode as protobuf with the schemas embedded in the file. Prints counts per
topic; exits non-zero on the first message that does not decode.

Usage: python3 scripts/read_recording.py FILE.mcap
"""

import collections
import json
import sys

from jsonschema import Draft202012Validator
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


def main(path):
    counts = collections.Counter()
    decoder = DecoderFactory()
    validators = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[decoder])
        header = reader.get_header()
        assert header.profile == "saccade", header.profile
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema", schema.encoding
                if schema.id not in validators:
                    spec = json.loads(schema.data)
                    Draft202012Validator.check_schema(spec)
                    validators[schema.id] = Draft202012Validator(spec)
                body = json.loads(message.data)
                errors = list(validators[schema.id].iter_errors(body))
                assert not errors, (channel.topic, errors[0].message, list(errors[0].path))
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
