//! What an MCAP file holds, read front to back.
//!
//! A linear read needs nothing from the summary section, so it works on any
//! valid file (chunked or not, indexed or not) and on a file cut off by a
//! crash: every record before the cut is counted, every complete chunk's
//! messages with them, and the cut is reported instead of failing. Where the
//! file is whole, its statistics record (if any) is checked against the count.
//!
//! A cut and corruption are told apart: a cut loses the end of a file (a
//! crash), and what precedes it is sound; corruption changes bytes in
//! place (a disk, a copy), and only the checksums show it. So every CRC
//! the file has is checked ([`super::integrity`]) and reported on a line
//! of its own, each corrupt chunk listed with the stage it held.

use super::integrity::{CorruptChunk, Crc, Sections};
use super::read::Records;
use mcap::records::Record;
use serde::Serialize;
use std::collections::BTreeMap;

/// One channel and how many of its messages the file holds.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ChannelCount {
    pub id: u16,
    pub topic: String,
    pub schema: String,
    pub message_encoding: String,
    pub messages: u64,
}

/// Everything `saccade inspect` reports about a file.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Inventory {
    pub bytes: u64,
    /// Header, data, footer and closing magic all present and readable.
    pub complete: bool,
    /// Why the read stopped before the end, if it did.
    pub stopped: Option<String>,
    /// The read stopped at a malformed record (not a cut).
    pub damaged: bool,
    pub profile: String,
    pub library: String,
    pub messages: u64,
    /// By channel id.
    pub channels: Vec<ChannelCount>,
    pub schemas: usize,
    pub attachments: usize,
    pub chunks: usize,
    /// Metadata records by name (a later record of one name wins).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Log times of the earliest and latest message, nanoseconds.
    pub log_time_ns: Option<(u64, u64)>,
    /// The statistics record's message count, where the file has one.
    pub stated_messages: Option<u64>,
    /// The chunks whose CRC differs from their records (none of their
    /// messages is counted), in file order.
    pub corrupt: Vec<CorruptChunk>,
    /// What the data and summary sections' CRCs say.
    pub crc: Sections,
}

/// Reads `buf` as MCAP. Fails only if it is not MCAP at all (no magic).
pub fn inspect(buf: &[u8]) -> Result<Inventory, String> {
    if !buf.starts_with(mcap::MAGIC) {
        return Err("not an MCAP file: it does not start with the MCAP magic bytes".into());
    }
    let mut inv = Inventory {
        bytes: buf.len() as u64,
        ..Default::default()
    };
    let mut reader = Records::new(buf);
    let mut channels: BTreeMap<u16, ChannelCount> = BTreeMap::new();
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channel_schema: BTreeMap<u16, u16> = BTreeMap::new();
    let mut footer = false;
    for record in reader.by_ref() {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                inv.damaged = e.is_damage();
                inv.stopped = Some(e.message().to_owned());
                break;
            }
        };
        match record {
            Record::Header(h) => {
                inv.profile = h.profile;
                inv.library = h.library;
            }
            Record::Schema { header, .. } => {
                schemas.entry(header.id).or_insert(header.name);
            }
            Record::Channel(c) => {
                channel_schema.insert(c.id, c.schema_id);
                channels.entry(c.id).or_insert(ChannelCount {
                    id: c.id,
                    topic: c.topic,
                    schema: String::new(),
                    message_encoding: c.message_encoding,
                    messages: 0,
                });
            }
            Record::Message { header, .. } => {
                inv.messages += 1;
                if let Some(c) = channels.get_mut(&header.channel_id) {
                    c.messages += 1;
                }
                let t = header.log_time;
                inv.log_time_ns = Some(match inv.log_time_ns {
                    None => (t, t),
                    Some((a, b)) => (a.min(t), b.max(t)),
                });
            }
            Record::ChunkIndex(_) => {}
            Record::Attachment { .. } => inv.attachments += 1,
            Record::Metadata(m) => {
                inv.metadata.insert(m.name, m.metadata);
            }
            Record::Statistics(s) => inv.stated_messages = Some(s.message_count),
            Record::Footer(_) => footer = true,
            _ => {}
        }
    }
    inv.chunks = reader.chunks;
    inv.corrupt = std::mem::take(&mut reader.corrupt);
    inv.crc = super::integrity::sections(buf);
    for (id, c) in channels.iter_mut() {
        if let Some(name) = channel_schema.get(id).and_then(|s| schemas.get(s)) {
            c.schema = name.clone();
        }
    }
    inv.schemas = schemas.len();
    inv.channels = channels.into_values().collect();
    inv.complete = inv.stopped.is_none() && footer && buf.ends_with(mcap::MAGIC);
    // A corrupt chunk's messages are not counted: the statistics cannot
    // agree, and the corruption says why.
    if inv.complete
        && inv.corrupt.is_empty()
        && let Some(n) = inv.stated_messages.filter(|&n| n != inv.messages)
    {
        inv.stopped = Some(format!(
            "the statistics record says {n} messages, the file holds {}",
            inv.messages
        ));
        inv.complete = false;
    }
    if inv.stopped.is_none() && !inv.complete {
        inv.stopped = Some("the file ends before its footer".into());
    }
    Ok(inv)
}

impl Inventory {
    /// Whether a checksum says the bytes changed after they were written
    /// ([`super::integrity::is_corrupt`]).
    pub fn is_corrupt(&self) -> bool {
        super::integrity::is_corrupt(&self.corrupt, self.crc, self.damaged)
    }

    /// What the checksums say, in one line for the report.
    pub fn integrity_line(&self) -> String {
        let sections = |what: &str, c: Crc| match c {
            Crc::Matches => format!("{what} matches"),
            Crc::Absent => format!("no {what}"),
            Crc::Differs => format!("{what} DIFFERS"),
        };
        let lost = self
            .corrupt
            .iter()
            .filter(|c| c.attachment.is_none())
            .count();
        let mut chunks = match lost {
            0 => format!("{} chunks' CRCs match", self.chunks),
            n => format!("{n} of {} chunks CORRUPT", self.chunks),
        };
        for c in self.corrupt.iter().filter_map(|c| c.attachment.as_ref()) {
            chunks.push_str(&format!("; attachment `{c}` CORRUPT"));
        }
        format!(
            "{chunks}; {}; {}",
            sections("data-section CRC", self.crc.data),
            sections("summary CRC", self.crc.summary)
        )
    }

    /// Whether a saccade run wrote this file.
    pub fn is_saccade_recording(&self) -> bool {
        self.profile == super::names::PROFILE
            && self.metadata.contains_key(super::names::RUN_METADATA)
    }

    /// The human-readable report.
    pub fn report(&self, name: &str) -> String {
        let mut out = String::new();
        let state = if self.complete && self.is_corrupt() {
            "complete, CORRUPT (its checksums differ: see integrity)".to_string()
        } else if self.complete {
            "complete".to_string()
        } else {
            format!(
                "INCOMPLETE ({}); what is shown survived",
                self.stopped.as_deref().unwrap_or("cut off")
            )
        };
        out += &format!("file        {name}: {} bytes, {state}\n", self.bytes);
        out += &format!(
            "header      profile {:?}, library {:?}\n",
            self.profile, self.library
        );
        let kind = if self.is_saccade_recording() {
            "a saccade recording"
        } else {
            "not a saccade recording"
        };
        out += &format!("kind        {kind}\n");
        match self.log_time_ns {
            Some((a, b)) => {
                out += &format!(
                    "log time    {:.6} s – {:.6} s ({:.6} s)\n",
                    a as f64 * 1e-9,
                    b as f64 * 1e-9,
                    (b - a) as f64 * 1e-9
                )
            }
            None => out += "log time    no messages\n",
        }
        out += &format!(
            "records     {} messages in {} channels, {} schemas, {} chunks, {} attachments, {} metadata\n",
            self.messages,
            self.channels.len(),
            self.schemas,
            self.chunks,
            self.attachments,
            self.metadata.len()
        );
        for c in &self.channels {
            let schema = if c.schema.is_empty() {
                "no schema"
            } else {
                &c.schema
            };
            out += &format!(
                "  {:<28} {:>7}  {} ({})\n",
                c.topic, c.messages, schema, c.message_encoding
            );
        }
        out += &format!("integrity   {}\n", self.integrity_line());
        for c in self.corrupt.iter().take(20) {
            out += &format!("  corrupt   {}\n", c.describe());
        }
        if self.corrupt.len() > 20 {
            out += &format!("  corrupt   and {} more chunks\n", self.corrupt.len() - 20);
        }
        if self.corrupt.is_empty() && self.crc.data == Crc::Differs {
            out += "  corrupt   the data section differs from its CRC outside every chunk's records (a chunk's header or a message index)\n";
        }
        if self.crc.summary == Crc::Differs {
            out += "  corrupt   the summary differs from its CRC: its indexes and statistics are not used\n";
        }
        for (name, kv) in &self.metadata {
            out += &format!("metadata    {name}\n");
            for (k, v) in kv {
                let first = v.lines().next().unwrap_or("");
                let v = if first.len() > 100 || first.len() < v.len() {
                    let cut = &first[..first.floor_char_boundary(100)];
                    format!("{cut}… ({} bytes)", v.len())
                } else {
                    v.clone()
                };
                out += &format!("  {k:<12} {v}\n");
            }
        }
        out
    }
}
