#!/usr/bin/env python3
"""Rebuild the MCAP conformance files from their record lists.

The MCAP project (foxglove/mcap, tests/conformance/data) stores its conformance
files in Git LFS, so a copy of the repository without LFS only holds pointers.
Every `NAME.mcap` is fully determined by the records in `NAME.json` and the
feature codes in NAME: this script writes each file the way the project's own
generator does (tests/conformance/scripts/generate-inputs.ts with
typescript/core McapRecordBuilder and ChunkBuilder), then reads the bytes back
with an independent parser and checks them against the JSON:

  * the records read back, chunks flattened, equal the JSON records;
  * DataEnd data_section_crc and Footer summary_crc equal the CRCs of the bytes;
  * Chunk, Attachment CRCs are right; every ChunkIndex, MessageIndex offset,
    SummaryOffset group, MetadataIndex and AttachmentIndex points at the records
    it names, with the right lengths; Footer summary_start and
    summary_offset_start point at the summary and the summary offsets;
  * the file starts and ends with the magic;
  * its SHA-256 equals the upstream LFS object id listed in SHA256SUMS.

Usage:
  python3 scripts/build_conformance.py           write the .mcap files
  python3 scripts/build_conformance.py --check   write nothing; exit 1 if a
                                                 file on disk differs or a check fails

Standard library only.
"""

import argparse
import hashlib
import json
import struct
import sys
import time
import zlib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA_DIR = ROOT / "tests" / "data" / "mcap-conformance"
MANIFEST = "SHA256SUMS"

MAGIC = b"\x89MCAP0\r\n"

HEADER = 0x01
FOOTER = 0x02
SCHEMA = 0x03
CHANNEL = 0x04
MESSAGE = 0x05
CHUNK = 0x06
MESSAGE_INDEX = 0x07
CHUNK_INDEX = 0x08
ATTACHMENT = 0x09
ATTACHMENT_INDEX = 0x0A
STATISTICS = 0x0B
METADATA = 0x0C
METADATA_INDEX = 0x0D
SUMMARY_OFFSET = 0x0E
DATA_END = 0x0F

OPCODE_NAMES = {
    HEADER: "Header",
    FOOTER: "Footer",
    SCHEMA: "Schema",
    CHANNEL: "Channel",
    MESSAGE: "Message",
    CHUNK: "Chunk",
    MESSAGE_INDEX: "MessageIndex",
    CHUNK_INDEX: "ChunkIndex",
    ATTACHMENT: "Attachment",
    ATTACHMENT_INDEX: "AttachmentIndex",
    STATISTICS: "Statistics",
    METADATA: "Metadata",
    METADATA_INDEX: "MetadataIndex",
    SUMMARY_OFFSET: "SummaryOffset",
    DATA_END: "DataEnd",
}

# The conformance generator pads records with these bytes ("pad" variants).
# Footer, DataEnd, Message and Chunk records are never padded, nor are the
# records inside a chunk (the chunk builder has its own, unpadded builder).
PADDING = b"\x01\xff\xff"

FEATURES = {"ch", "chx", "mx", "st", "sum", "rsh", "rch", "pad", "ax", "mdx"}


def crc32(data):
    return zlib.crc32(data) & 0xFFFFFFFF


# ---------------------------------------------------------------- writing ---


def u8(v):
    return struct.pack("<B", v)


def u16(v):
    return struct.pack("<H", v)


def u32(v):
    return struct.pack("<I", v)


def u64(v):
    return struct.pack("<Q", v)


def string(s):
    b = s.encode("utf-8")
    return u32(len(b)) + b


def tuple_array(pairs, write_key, write_value):
    body = b"".join(write_key(k) + write_value(v) for k, v in pairs)
    return u32(len(body)) + body


class RecordBuilder:
    """McapRecordBuilder: serialises records into one growing buffer."""

    def __init__(self, pad=False):
        self.buf = bytearray()
        self.pad = pad

    def __len__(self):
        return len(self.buf)

    def _record(self, opcode, content, paddable=True):
        if paddable and self.pad:
            content += PADDING
        self.buf += u8(opcode) + u64(len(content)) + content
        return 1 + 8 + len(content)

    def magic(self):
        self.buf += MAGIC

    def header(self, profile, library):
        return self._record(HEADER, string(profile) + string(library))

    def footer(self, summary_start, summary_offset_start, summary_crc):
        return self._record(
            FOOTER, u64(summary_start) + u64(summary_offset_start) + u32(summary_crc), False
        )

    def schema(self, r):
        return self._record(
            SCHEMA,
            u16(r["id"]) + string(r["name"]) + string(r["encoding"]) + u32(len(r["data"])) + r["data"],
        )

    def channel(self, r):
        return self._record(
            CHANNEL,
            u16(r["id"])
            + u16(r["schema_id"])
            + string(r["topic"])
            + string(r["message_encoding"])
            + tuple_array(r["metadata"], string, string),
        )

    def message(self, r):
        return self._record(
            MESSAGE,
            u16(r["channel_id"]) + u32(r["sequence"]) + u64(r["log_time"]) + u64(r["publish_time"]) + r["data"],
            False,
        )

    def attachment(self, r):
        body = (
            u64(r["log_time"])
            + u64(r["create_time"])
            + string(r["name"])
            + string(r["media_type"])
            + u64(len(r["data"]))
            + r["data"]
        )
        return self._record(ATTACHMENT, body + u32(crc32(body)))

    def attachment_index(self, r):
        return self._record(
            ATTACHMENT_INDEX,
            u64(r["offset"])
            + u64(r["length"])
            + u64(r["log_time"])
            + u64(r["create_time"])
            + u64(r["data_size"])
            + string(r["name"])
            + string(r["media_type"]),
        )

    def chunk(self, start, end, records):
        return self._record(
            CHUNK,
            u64(start) + u64(end) + u64(len(records)) + u32(crc32(records)) + string("") + u64(len(records)) + records,
            False,
        )

    def chunk_index(self, r):
        offsets = b"".join(u16(c) + u64(o) for c, o in r["message_index_offsets"])
        return self._record(
            CHUNK_INDEX,
            u64(r["message_start_time"])
            + u64(r["message_end_time"])
            + u64(r["chunk_start_offset"])
            + u64(r["chunk_length"])
            + u32(len(offsets))
            + offsets
            + u64(r["message_index_length"])
            + string(r["compression"])
            + u64(r["compressed_size"])
            + u64(r["uncompressed_size"]),
        )

    def message_index(self, channel_id, entries):
        body = b"".join(u64(t) + u64(o) for t, o in entries)
        return self._record(MESSAGE_INDEX, u16(channel_id) + u32(len(body)) + body)

    def metadata(self, r):
        return self._record(METADATA, string(r["name"]) + tuple_array(r["metadata"], string, string))

    def metadata_index(self, r):
        return self._record(METADATA_INDEX, u64(r["offset"]) + u64(r["length"]) + string(r["name"]))

    def summary_offset(self, opcode, start, length):
        return self._record(SUMMARY_OFFSET, u8(opcode) + u64(start) + u64(length))

    def statistics(self, s):
        return self._record(
            STATISTICS,
            u64(s["message_count"])
            + u16(s["schema_count"])
            + u32(s["channel_count"])
            + u32(s["attachment_count"])
            + u32(s["metadata_count"])
            + u32(s["chunk_count"])
            + u64(s["message_start_time"])
            + u64(s["message_end_time"])
            + tuple_array(s["channel_message_counts"], u16, u64),
        )

    def data_end(self, data_section_crc):
        return self._record(DATA_END, u32(data_section_crc), False)


class ChunkBuilder:
    """McapChunkBuilder: records of one chunk plus its message indexes."""

    def __init__(self, use_message_index):
        self.writer = RecordBuilder(pad=False)
        # channel id -> [(log_time, offset in chunk)], in insertion order
        self.indices = {} if use_message_index else None
        self.count = 0
        self.start = 0
        self.end = 0

    def add_schema(self, r):
        self.writer.schema(r)

    def add_channel(self, r):
        if self.indices is not None and r["id"] not in self.indices:
            self.indices[r["id"]] = []
        self.writer.channel(r)

    def add_message(self, r):
        t = r["log_time"]
        if self.count == 0 or t < self.start:
            self.start = t
        if self.count == 0 or t > self.end:
            self.end = t
        if self.indices is not None:
            self.indices.setdefault(r["channel_id"], []).append((t, len(self.writer)))
        self.count += 1
        self.writer.message(r)


def generate(features, records):
    """generateFile() of generate-inputs.ts, for the data records of one file."""
    b = RecordBuilder(pad="pad" in features)
    b.magic()
    b.header("", "")

    chunk = ChunkBuilder("mx" in features) if "ch" in features else None
    chunk_count = 1 if chunk else 0

    metadata_indexes, attachment_indexes, chunk_indexes = [], [], []
    message_count = channel_count = schema_count = attachment_count = metadata_count = 0
    start_time = end_time = None
    channel_message_counts = {}

    for r in records:
        t = r["type"]
        if t == "Schema":
            schema_count += 1
            chunk.add_schema(r) if chunk else b.schema(r)
        elif t == "Channel":
            channel_count += 1
            chunk.add_channel(r) if chunk else b.channel(r)
        elif t == "Message":
            message_count += 1
            channel_message_counts[r["channel_id"]] = channel_message_counts.get(r["channel_id"], 0) + 1
            chunk.add_message(r) if chunk else b.message(r)
            if start_time is None or r["log_time"] < start_time:
                start_time = r["log_time"]
            if end_time is None or r["log_time"] > end_time:
                end_time = r["log_time"]
        elif t == "Attachment":
            attachment_count += 1
            offset = len(b)
            length = b.attachment(r)
            if "ax" in features:
                attachment_indexes.append(
                    {
                        "name": r["name"],
                        "length": length,
                        "offset": offset,
                        "data_size": len(r["data"]),
                        "media_type": r["media_type"],
                        "log_time": r["log_time"],
                        "create_time": r["create_time"],
                    }
                )
        elif t == "Metadata":
            metadata_count += 1
            offset = len(b)
            length = b.metadata(r)
            if "mdx" in features:
                metadata_indexes.append({"name": r["name"], "length": length, "offset": offset})
        else:
            raise ValueError(f"record {t} cannot be in the data section of a conformance input")

    if chunk:
        records_bytes = bytes(chunk.writer.buf)
        chunk_start = len(b)
        chunk_length = b.chunk(chunk.start, chunk.end, records_bytes)
        offsets = []
        mi_length = 0
        for channel_id, entries in (chunk.indices or {}).items():
            offsets.append((channel_id, len(b)))
            mi_length += b.message_index(channel_id, entries)
        if "chx" in features:
            chunk_indexes.append(
                {
                    "compression": "",
                    "message_start_time": chunk.start,
                    "message_end_time": chunk.end,
                    "uncompressed_size": len(records_bytes),
                    "compressed_size": len(records_bytes),
                    "chunk_start_offset": chunk_start,
                    "chunk_length": chunk_length,
                    "message_index_length": mi_length,
                    "message_index_offsets": offsets,
                }
            )

    b.data_end(crc32(b.buf))
    summary_start = len(b)

    groups = []  # (opcode, start, length)

    def group(opcode, write):
        start = len(b)
        write()
        groups.append((opcode, start, len(b) - start))

    def repeated(kind, write):
        def go():
            for r in records:
                if r["type"] == kind:
                    write(r)

        return go

    group(SCHEMA, repeated("Schema", b.schema) if "rsh" in features else lambda: None)
    group(CHANNEL, repeated("Channel", b.channel) if "rch" in features else lambda: None)
    stats = {
        "message_count": message_count,
        "schema_count": schema_count,
        "channel_count": channel_count,
        "attachment_count": attachment_count,
        "metadata_count": metadata_count,
        "chunk_count": chunk_count,
        "message_start_time": start_time or 0,
        "message_end_time": end_time or 0,
        "channel_message_counts": list(channel_message_counts.items()),
    }
    group(STATISTICS, (lambda: b.statistics(stats)) if "st" in features else lambda: None)
    group(METADATA_INDEX, lambda: [b.metadata_index(r) for r in metadata_indexes])
    group(ATTACHMENT_INDEX, lambda: [b.attachment_index(r) for r in attachment_indexes])
    group(CHUNK_INDEX, lambda: [b.chunk_index(r) for r in chunk_indexes])

    has_summary = len(b) != summary_start
    summary_offset_start = 0
    if "sum" in features:
        summary_offset_start = len(b)
        for opcode, start, length in groups:
            if length != 0:
                b.summary_offset(opcode, start, length)

    footer_summary_start = summary_start if has_summary else 0
    summary_crc = crc32(
        bytes(b.buf[summary_start:]) + u8(FOOTER) + u64(20) + u64(footer_summary_start) + u64(summary_offset_start)
    )
    b.footer(footer_summary_start, summary_offset_start, summary_crc)
    b.magic()
    return bytes(b.buf)


# ------------------------------------------------------------ JSON input ---

INT_FIELDS = {
    "id",
    "schema_id",
    "channel_id",
    "sequence",
    "log_time",
    "publish_time",
    "create_time",
}


def data_records(doc):
    """The records of a conformance JSON that the generator was given as input:
    everything between the Header and the DataEnd, with typed values."""
    recs = doc["records"]
    end = next(i for i, r in enumerate(recs) if r["type"] == "DataEnd")
    out = []
    for r in recs[1:end]:
        rec = {"type": r["type"]}
        for key, value in r["fields"]:
            if key == "data":
                rec[key] = bytes(int(x) for x in value)
            elif key == "metadata":
                rec[key] = list(value.items())
            elif key in INT_FIELDS:
                rec[key] = int(value)
            else:
                rec[key] = value
        out.append(rec)
    return out


# -------------------------------------------------------- reading back -------


class Cursor:
    def __init__(self, data, pos=0, end=None):
        self.data = data
        self.pos = pos
        self.end = len(data) if end is None else end

    def take(self, n):
        if self.pos + n > self.end:
            raise ValueError(f"record field runs past its record at {self.pos}")
        v = self.data[self.pos : self.pos + n]
        self.pos += n
        return v

    def u8(self):
        return self.take(1)[0]

    def u16(self):
        return struct.unpack("<H", self.take(2))[0]

    def u32(self):
        return struct.unpack("<I", self.take(4))[0]

    def u64(self):
        return struct.unpack("<Q", self.take(8))[0]

    def string(self):
        return self.take(self.u32()).decode("utf-8")

    def map(self, key, value):
        n = self.u32()
        sub = Cursor(self.data, self.pos, self.pos + n)
        self.take(n)
        out = {}
        while sub.pos < sub.end:
            k = key(sub)
            out[str(k)] = str(value(sub)) if not isinstance(k, str) else value(sub)
        return out

    def rest(self):
        return self.take(self.end - self.pos)


def jbytes(b):
    return [str(x) for x in b]


def parse_records(data, start, end, problems):
    """Records in data[start:end]: list of (offset, total length, opcode, fields)."""
    out = []
    pos = start
    while pos < end:
        if pos + 9 > end:
            problems.append(f"truncated record header at {pos}")
            break
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        body_end = pos + 9 + length
        if body_end > end:
            problems.append(f"record at {pos} runs past its end")
            break
        c = Cursor(data, pos + 9, body_end)
        f = {}
        if opcode == HEADER:
            f["profile"] = c.string()
            f["library"] = c.string()
        elif opcode == FOOTER:
            f["summary_start"] = c.u64()
            f["summary_offset_start"] = c.u64()
            f["summary_crc"] = c.u32()
        elif opcode == SCHEMA:
            f["id"] = c.u16()
            f["name"] = c.string()
            f["encoding"] = c.string()
            f["data"] = jbytes(c.take(c.u32()))
        elif opcode == CHANNEL:
            f["id"] = c.u16()
            f["schema_id"] = c.u16()
            f["topic"] = c.string()
            f["message_encoding"] = c.string()
            f["metadata"] = c.map(Cursor.string, Cursor.string)
        elif opcode == MESSAGE:
            f["channel_id"] = c.u16()
            f["sequence"] = c.u32()
            f["log_time"] = c.u64()
            f["publish_time"] = c.u64()
            f["data"] = jbytes(c.rest())
        elif opcode == CHUNK:
            f["message_start_time"] = c.u64()
            f["message_end_time"] = c.u64()
            f["uncompressed_size"] = c.u64()
            f["uncompressed_crc"] = c.u32()
            f["compression"] = c.string()
            n = c.u64()
            f["records_start"] = c.pos
            f["records_length"] = n
            c.take(n)
        elif opcode == MESSAGE_INDEX:
            f["channel_id"] = c.u16()
            n = c.u32()
            sub = Cursor(data, c.pos, c.pos + n)
            c.take(n)
            f["records"] = []
            while sub.pos < sub.end:
                f["records"].append((sub.u64(), sub.u64()))
        elif opcode == CHUNK_INDEX:
            f["message_start_time"] = c.u64()
            f["message_end_time"] = c.u64()
            f["chunk_start_offset"] = c.u64()
            f["chunk_length"] = c.u64()
            f["message_index_offsets"] = c.map(Cursor.u16, Cursor.u64)
            f["message_index_length"] = c.u64()
            f["compression"] = c.string()
            f["compressed_size"] = c.u64()
            f["uncompressed_size"] = c.u64()
        elif opcode == ATTACHMENT:
            body_start = c.pos
            f["log_time"] = c.u64()
            f["create_time"] = c.u64()
            f["name"] = c.string()
            f["media_type"] = c.string()
            f["data"] = jbytes(c.take(c.u64()))
            body = data[body_start : c.pos]
            if c.u32() != crc32(body):
                problems.append(f"attachment CRC wrong at {pos}")
        elif opcode == ATTACHMENT_INDEX:
            f["offset"] = c.u64()
            f["length"] = c.u64()
            f["log_time"] = c.u64()
            f["create_time"] = c.u64()
            f["data_size"] = c.u64()
            f["name"] = c.string()
            f["media_type"] = c.string()
        elif opcode == STATISTICS:
            f["message_count"] = c.u64()
            f["schema_count"] = c.u16()
            f["channel_count"] = c.u32()
            f["attachment_count"] = c.u32()
            f["metadata_count"] = c.u32()
            f["chunk_count"] = c.u32()
            f["message_start_time"] = c.u64()
            f["message_end_time"] = c.u64()
            f["channel_message_counts"] = c.map(Cursor.u16, Cursor.u64)
        elif opcode == METADATA:
            f["name"] = c.string()
            f["metadata"] = c.map(Cursor.string, Cursor.string)
        elif opcode == METADATA_INDEX:
            f["offset"] = c.u64()
            f["length"] = c.u64()
            f["name"] = c.string()
        elif opcode == SUMMARY_OFFSET:
            f["group_opcode"] = c.u8()
            f["group_start"] = c.u64()
            f["group_length"] = c.u64()
        elif opcode == DATA_END:
            f["data_section_crc"] = c.u32()
        else:
            problems.append(f"unknown opcode {opcode:#x} at {pos}")
        out.append((pos, body_end - pos, opcode, f))
        pos = body_end
        if opcode == FOOTER:
            break
    return out, pos


def as_json_fields(f):
    """Fields the way the conformance streamed reader prints them."""
    out = {}
    for k, v in f.items():
        if isinstance(v, int):
            out[k] = str(v)
        else:
            out[k] = v
    return out


def verify(data, doc, expected_sha256):
    """Problems found in `data` against the JSON `doc`, as a list of strings
    grouped by check: {check name: [problem, ...]}."""
    problems = {"magic": [], "records": [], "crc": [], "offsets": [], "sha256": []}
    if not data.startswith(MAGIC):
        problems["magic"].append("no leading magic")
    if not data.endswith(MAGIC) or len(data) < 2 * len(MAGIC):
        problems["magic"].append("no trailing magic")
    parse_problems = []
    top, end = parse_records(data, len(MAGIC), len(data) - len(MAGIC), parse_problems)
    problems["records"] += parse_problems
    if end != len(data) - len(MAGIC):
        problems["records"].append(f"records end at {end}, trailing magic at {len(data) - len(MAGIC)}")

    # flatten chunks, as a streamed reader does; Chunk and MessageIndex records
    # themselves are not in the JSON lists
    flat = []
    by_offset = {off: (length, op, f) for off, length, op, f in top}
    for off, length, op, f in top:
        if op == CHUNK:
            rs, rl = f["records_start"], f["records_length"]
            if f["compression"] != "":
                problems["records"].append(f"chunk at {off} compressed with {f['compression']!r}")
            if rl != f["uncompressed_size"]:
                problems["records"].append(f"chunk at {off}: uncompressed_size {f['uncompressed_size']} != {rl}")
            if crc32(data[rs : rs + rl]) != f["uncompressed_crc"]:
                problems["crc"].append(f"chunk at {off}: uncompressed_crc wrong")
            inner, _ = parse_records(data, rs, rs + rl, problems["records"])
            for i_off, _, i_op, i_f in inner:
                if i_op not in (SCHEMA, CHANNEL, MESSAGE):
                    problems["records"].append(f"{OPCODE_NAMES.get(i_op, i_op)} inside chunk at {off}")
                flat.append((OPCODE_NAMES[i_op], i_f))
        elif op == MESSAGE_INDEX:
            continue
        else:
            flat.append((OPCODE_NAMES.get(op, str(op)), f))

    want = [(r["type"], dict(r["fields"])) for r in doc["records"]]
    got = [(t, as_json_fields(f)) for t, f in flat]
    if got != want:
        if len(got) != len(want):
            problems["records"].append(f"{len(got)} records read back, JSON lists {len(want)}")
        for i, (g, w) in enumerate(zip(got, want)):
            if g != w:
                diff = sorted(k for k in set(g[1]) | set(w[1]) if g[1].get(k) != w[1].get(k))
                problems["records"].append(f"record {i} ({w[0]}): {g[0] if g[0] != w[0] else ', '.join(diff)} differs")
                break

    # CRCs and offsets, against the values the JSON holds
    jrec = {}
    for r in doc["records"]:
        jrec.setdefault(r["type"], []).append(dict(r["fields"]))
    ops = [(off, length, op, f) for off, length, op, f in top]
    data_end = [x for x in ops if x[2] == DATA_END]
    footer = [x for x in ops if x[2] == FOOTER]
    if len(data_end) != 1 or len(footer) != 1:
        problems["records"].append("not exactly one DataEnd and one Footer")
        return problems
    de_off = data_end[0][0]
    ft_off = footer[0][0]
    if int(jrec["DataEnd"][0]["data_section_crc"]) != crc32(data[:de_off]):
        problems["crc"].append("data_section_crc of the JSON != CRC of the data section")
    jf = {k: int(v) for k, v in jrec["Footer"][0].items()}
    summary = [x for x in ops if de_off < x[0] < ft_off]
    after_de = de_off + 1 + 8 + 4
    want_ss = after_de if summary else 0
    if jf["summary_start"] != want_ss:
        problems["offsets"].append(f"summary_start {jf['summary_start']} != {want_ss}")
    so = [x for x in summary if x[2] == SUMMARY_OFFSET]
    want_sos = so[0][0] if so else 0
    if jf["summary_offset_start"] != want_sos:
        problems["offsets"].append(f"summary_offset_start {jf['summary_offset_start']} != {want_sos}")
    if so and any(x[2] != SUMMARY_OFFSET for x in summary if x[0] > want_sos):
        problems["offsets"].append("records other than SummaryOffset after summary_offset_start")
    crc_start = jf["summary_start"] if jf["summary_start"] else ft_off
    if jf["summary_crc"] != crc32(data[crc_start : ft_off + 1 + 8 + 8 + 8]):
        problems["crc"].append("summary_crc of the JSON != CRC of the summary section")

    def record_at(off, opcode, length=None, what=""):
        hit = by_offset.get(off)
        if hit is None or hit[1] != opcode or (length is not None and hit[0] != length):
            problems["offsets"].append(f"{what}: no {OPCODE_NAMES[opcode]} of length {length} at {off}")
            return None
        return hit[2]

    for ci in jrec.get("ChunkIndex", []):
        ci = {k: v for k, v in ci.items()}
        off, length = int(ci["chunk_start_offset"]), int(ci["chunk_length"])
        ch = record_at(off, CHUNK, length, "ChunkIndex chunk")
        if ch:
            for k in ("message_start_time", "message_end_time", "uncompressed_size"):
                if int(ci[k]) != ch[k]:
                    problems["offsets"].append(f"ChunkIndex {k} {ci[k]} != chunk's {ch[k]}")
            if int(ci["compressed_size"]) != ch["records_length"]:
                problems["offsets"].append("ChunkIndex compressed_size != chunk records length")
        total = 0
        for channel, mi_off in ci["message_index_offsets"].items():
            hit = by_offset.get(int(mi_off))
            mi = record_at(int(mi_off), MESSAGE_INDEX, hit[0] if hit else None, "message index offset")
            if mi is not None:
                total += hit[0]
                if str(mi["channel_id"]) != channel:
                    problems["offsets"].append(f"message index at {mi_off} is for channel {mi['channel_id']}")
                for log_time, rec_off in mi["records"]:
                    if ch is None:
                        break
                    inner, _ = parse_records(data, ch["records_start"] + rec_off, ch["records_start"] + ch["records_length"], [])
                    if not inner or inner[0][2] != MESSAGE or inner[0][3]["log_time"] != log_time:
                        problems["offsets"].append(f"message index entry ({log_time}, {rec_off}) points at no such message")
        # message indexes follow the chunk back to back
        run = sum(x[1] for x in ops if x[2] == MESSAGE_INDEX and off + length <= x[0] < de_off)
        if int(ci["message_index_length"]) != run or (ci["message_index_offsets"] and total != run):
            problems["offsets"].append(f"message_index_length {ci['message_index_length']} != {run}")

    for so_rec in jrec.get("SummaryOffset", []):
        op, start, length = (int(so_rec[k]) for k in ("group_opcode", "group_start", "group_length"))
        members = [x for x in summary if start <= x[0] < start + length]
        if (
            not members
            or members[0][0] != start
            or sum(x[1] for x in members) != length
            or any(x[2] != op for x in members)
            or len(members) != sum(1 for x in summary if x[2] == op)
        ):
            problems["offsets"].append(f"SummaryOffset group {op} ({start}, {length}) is not the {OPCODE_NAMES.get(op)} group")

    for kind, opcode in (("MetadataIndex", METADATA), ("AttachmentIndex", ATTACHMENT)):
        for ix in jrec.get(kind, []):
            r = record_at(int(ix["offset"]), opcode, int(ix["length"]), kind)
            if r and r["name"] != ix["name"]:
                problems["offsets"].append(f"{kind} {ix['name']!r} points at {r['name']!r}")
            if r and kind == "AttachmentIndex" and int(ix["data_size"]) != len(r["data"]):
                problems["offsets"].append("AttachmentIndex data_size wrong")

    if expected_sha256 is None:
        problems["sha256"].append(f"not listed in {MANIFEST}")
    elif hashlib.sha256(data).hexdigest() != expected_sha256:
        problems["sha256"].append("SHA-256 differs from the upstream LFS object")
    return problems


# ------------------------------------------------------------------- main ---


def features_of(json_path, doc):
    codes = json_path.stem.split("-")[1:]
    unknown = set(codes) - FEATURES
    if unknown:
        raise ValueError(f"{json_path.name}: unknown feature codes {sorted(unknown)}")
    listed = doc.get("meta", {}).get("variant", {}).get("features")
    if listed is not None and sorted(listed) != sorted(codes):
        raise ValueError(f"{json_path.name}: name says {codes}, meta says {listed}")
    return set(codes)


def lfs_oid(data):
    """The sha256 of an LFS pointer, or None if `data` is not one."""
    if not data.startswith(b"version https://git-lfs.github.com/spec/"):
        return None
    for line in data.decode("ascii", "replace").splitlines():
        if line.startswith("oid sha256:"):
            return line[len("oid sha256:") :].strip()
    return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="write nothing; fail if a file on disk differs or a check fails")
    ap.add_argument("--data-dir", type=Path, default=DATA_DIR)
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per file")
    args = ap.parse_args()
    t0 = time.perf_counter()

    data_dir = args.data_dir
    manifest = {}
    mpath = data_dir / MANIFEST
    if mpath.exists():
        for line in mpath.read_text().splitlines():
            if line.strip():
                digest, name = line.split(None, 1)
                manifest[name.strip()] = digest

    jsons = sorted(data_dir.rglob("*.json"))
    if not jsons:
        print(f"no .json files under {data_dir}", file=sys.stderr)
        return 1
    checks = ["records", "crc", "offsets", "magic", "sha256"]
    rows = {}  # group -> counters
    failures = []
    written = unchanged = 0
    for jp in jsons:
        rel = jp.relative_to(data_dir).with_suffix(".mcap").as_posix()
        group = jp.parent.relative_to(data_dir).as_posix()
        row = rows.setdefault(group, {"files": 0, "exact": 0, "disk": 0, **{c: 0 for c in checks}})
        row["files"] += 1
        doc = json.loads(jp.read_text())
        try:
            data = generate(features_of(jp, doc), data_records(doc))
        except (ValueError, KeyError, StopIteration) as e:
            failures.append((rel, "build", str(e)))
            continue
        mp = jp.with_suffix(".mcap")
        on_disk = mp.read_bytes() if mp.exists() else None
        expected = manifest.get(rel)
        pointer_oid = lfs_oid(on_disk) if on_disk is not None else None
        if pointer_oid is not None and expected is not None and pointer_oid != expected:
            failures.append((rel, "sha256", f"LFS pointer on disk says {pointer_oid}, {MANIFEST} says {expected}"))
        if expected is None:
            expected = pointer_oid
        try:
            problems = verify(data, doc, expected)
        except (ValueError, KeyError, IndexError, struct.error, UnicodeDecodeError) as e:
            problems = {c: [] for c in checks}
            problems["records"] = [f"cannot be read back: {type(e).__name__}: {e}"]
        ok = True
        for c in checks:
            if problems[c]:
                ok = False
                failures.append((rel, c, "; ".join(problems[c])))
            else:
                row[c] += 1
        if ok:
            row["exact"] += 1
        same = on_disk == data
        if args.check:
            if same:
                row["disk"] += 1
            else:
                why = "missing" if on_disk is None else ("an LFS pointer" if pointer_oid else "different bytes")
                failures.append((rel, "disk", f"file on disk is {why}"))
        else:
            if not same:
                if ok:
                    mp.write_bytes(data)
                    written += 1
                else:
                    failures.append((rel, "disk", "not written: checks failed"))
            else:
                unchanged += 1
            row["disk"] += 1 if (same or ok) else 0
        if args.verbose:
            print(f"{'ok ' if ok else 'BAD'} {len(data):6d} B  {rel}")

    # extra .mcap files without a record list
    stray = sorted(
        p.relative_to(data_dir).as_posix() for p in data_dir.rglob("*.mcap") if not p.with_suffix(".json").exists()
    )
    for s in stray:
        failures.append((s, "disk", "no .json record list for it"))

    cols = ["files", "exact"] + checks + ["disk"]
    head = f"{'variant':22s}" + "".join(f"{c:>9s}" for c in cols)
    print(head)
    print("-" * len(head))
    total = {c: 0 for c in cols}
    for group, row in sorted(rows.items()):
        print(f"{group:22s}" + "".join(f"{row[c]:9d}" for c in cols))
        for c in cols:
            total[c] += row[c]
    print("-" * len(head))
    print(f"{'total':22s}" + "".join(f"{total[c]:9d}" for c in cols))
    print(
        "exact: read back equal to the JSON, every CRC and offset right, magic at both ends, "
        f"SHA-256 equal to upstream; disk: {'file on disk equal' if args.check else 'file on disk written or already equal'}"
    )
    if failures:
        print(f"\n{len(failures)} problem(s):")
        for rel, check, why in failures:
            print(f"  {rel}: {check}: {why}")
    if not args.check:
        print(f"\nwrote {written} file(s), {unchanged} already up to date")
    print(f"{time.perf_counter() - t0:.2f} s")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
