//! What an MCAP file holds, read front to back.
//!
//! A linear read needs nothing from the summary section, so it works on any
//! valid file (chunked or not, indexed or not) and on a file cut off by a
//! crash: every record before the cut is counted, every complete chunk's
//! messages with them, and the cut is reported instead of failing. Where the
//! file is whole, its statistics record (if any) is checked against the count.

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
    let reader = Records::new(buf, false);
    let mut channels: BTreeMap<u16, ChannelCount> = BTreeMap::new();
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut channel_schema: BTreeMap<u16, u16> = BTreeMap::new();
    let mut footer = false;
    for record in reader {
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
    inv.chunks = count_chunks(buf);
    for (id, c) in channels.iter_mut() {
        if let Some(name) = channel_schema.get(id).and_then(|s| schemas.get(s)) {
            c.schema = name.clone();
        }
    }
    inv.schemas = schemas.len();
    inv.channels = channels.into_values().collect();
    inv.complete = inv.stopped.is_none() && footer && buf.ends_with(mcap::MAGIC);
    if inv.complete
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

/// Chunk records in the data section (the flattened read does not show them).
fn count_chunks(buf: &[u8]) -> usize {
    Records::new(buf, true)
        .take_while(|r| r.is_ok())
        .filter(|r| matches!(r, Ok(Record::Chunk { .. })))
        .count()
}

impl Inventory {
    /// Whether a saccade run wrote this file.
    pub fn is_saccade_recording(&self) -> bool {
        self.profile == super::PROFILE && self.metadata.contains_key(super::RUN_METADATA)
    }

    /// The human-readable report.
    pub fn report(&self, name: &str) -> String {
        let mut out = String::new();
        let state = if self.complete {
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
