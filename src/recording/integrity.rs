//! A recording's checksums, checked.
//!
//! A bit flipped on a disk or in a copy inside a compressed chunk usually
//! still decompresses, into other records or other numbers. Read without
//! its checksums, such a file passes as whole, and a replay either
//! "verifies" what it was never given or blames the changed numbers on the
//! models (drift). MCAP carries three CRC-32s against it, all written by
//! saccade's recorder: one per chunk over its uncompressed records, one
//! over the data section, one over the summary section. The reader checks
//! each chunk's before it yields a record of it ([`super::read::Records`]),
//! and this module checks the two sections' ([`sections`]) and places a
//! corrupt chunk in the stage it belongs to ([`place`]), so `inspect` and
//! `replay` can say which stages are lost.

use mcap::records::op;
use serde::Serialize;
use std::collections::BTreeMap;

/// What a CRC stored in the file says of the bytes it covers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Crc {
    /// The file has none there: zero (not computed), or no such section (a
    /// cut file has no data end, summary or footer).
    #[default]
    Absent,
    /// The bytes match it.
    Matches,
    /// They do not: the bytes changed after they were written.
    Differs,
}

/// The data and summary sections' CRCs of a whole file.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Sections {
    pub data: Crc,
    pub summary: Crc,
}

/// A chunk whose records are not read: its CRC differs from its records,
/// or it does not decompress into what its header says.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CorruptChunk {
    /// Its place among the file's chunks, from 0.
    pub chunk: usize,
    /// Where its record begins in the file, bytes, where the records'
    /// lengths lead there.
    pub offset: Option<u64>,
    /// The log times of its first and last message, as its header says.
    pub log_time_ns: (u64, u64),
    /// The channels its message indexes name (they lie outside the chunk).
    pub channels: Vec<u16>,
    /// What is wrong with it.
    pub why: String,
    /// The recorded stage whose records it held, where the recording says
    /// ([`place`]).
    pub stage: Option<u32>,
    /// Its messages are of image channels alone, as its message indexes
    /// say: a replay from recorded detections needs none of them.
    pub images_only: bool,
    /// Not a chunk but the attachment of this name (a segment's keyframe),
    /// before chunk `chunk`.
    pub attachment: Option<String>,
}

impl CorruptChunk {
    /// `chunk 7 (byte 123456, stage 3): why`.
    pub fn describe(&self) -> String {
        let at = [
            self.offset.map(|b| format!("byte {b}")),
            self.stage.map(|s| format!("stage {s}")),
        ];
        let at: Vec<String> = at.into_iter().flatten().collect();
        let what = match &self.attachment {
            Some(name) => format!("attachment `{name}`"),
            None => format!("chunk {}", self.chunk),
        };
        match at.is_empty() {
            true => format!("{what}: {}", self.why),
            false => format!("{what} ({}): {}", at.join(", "), self.why),
        }
    }
}

/// Whether a checksum says a file's bytes changed after they were
/// written: a chunk's, or the data section's or the summary's where the
/// read did not stop at damage (which changes them too, and is reported as
/// itself, with where it is).
pub fn is_corrupt(corrupt: &[CorruptChunk], crc: Sections, damaged: bool) -> bool {
    !corrupt.is_empty() || (!damaged && (crc.data == Crc::Differs || crc.summary == Crc::Differs))
}

/// Checks the data-section and summary CRCs of `buf`, where it ends with
/// a footer. The data section runs from the file's start to its data end
/// record, which holds its CRC; the summary's CRC, in the footer, covers
/// what follows the data end up to the CRC itself.
pub fn sections(buf: &[u8]) -> Sections {
    let mut out = Sections::default();
    let len = buf.len();
    // Footer: opcode, length 20, summary start, summary offset start, CRC.
    if len < 8 + 13 + 29 + 8 || !buf.ends_with(mcap::MAGIC) {
        return out;
    }
    let footer = len - 8 - 29;
    if buf[footer] != op::FOOTER || u64_at(buf, footer + 1) != Some(20) {
        return out;
    }
    let Some(summary_start) = u64_at(buf, footer + 9) else {
        return out;
    };
    // A footer whose summary start does not lead to the data end: the
    // footer's own bytes changed (they are under the summary's CRC), or
    // the file was put together wrong.
    let stored = u32_at(buf, footer + 25);
    let lost = Sections {
        data: Crc::Absent,
        summary: if stored == 0 {
            Crc::Absent
        } else {
            Crc::Differs
        },
    };
    let data_end = match summary_start {
        0 => footer - 13,
        s => match usize::try_from(s).ok().and_then(|s| s.checked_sub(13)) {
            Some(at) if at >= 8 && at + 13 <= footer => at,
            _ => return lost,
        },
    };
    if buf[data_end] != op::DATA_END || u64_at(buf, data_end + 1) != Some(4) {
        return lost;
    }
    let check = |stored: u32, bytes: &[u8]| match stored {
        0 => Crc::Absent,
        s if s == crc32fast::hash(bytes) => Crc::Matches,
        _ => Crc::Differs,
    };
    out.data = check(u32_at(buf, data_end + 9), &buf[..data_end]);
    out.summary = check(stored, &buf[data_end + 13..footer + 25]);
    out
}

fn u64_at(buf: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(buf.get(at..at + 8)?.try_into().ok()?))
}

fn u32_at(buf: &[u8], at: usize) -> u32 {
    buf.get(at..at + 4)
        .map_or(0, |b| u32::from_le_bytes(b.try_into().expect("four bytes")))
}

/// Places each corrupt chunk in a stage. Every stage ends with its
/// decisions chunk, whose last message (the stage row) is logged at the
/// stage's end, and its images chunk ends at or before that (the PPM is
/// logged at the stage's end too). So a chunk belongs to the first stage
/// that ends at or after its last message. The stage ends are those of the
/// stages read (`ends`: stage → end time) and of the lost decisions chunks
/// (those that held `stage_channel`), numbered on from the stage before
/// them; a chunk after every stage's end belongs to the stage after the
/// last.
pub fn place(corrupt: &mut [CorruptChunk], ends: &BTreeMap<u32, u64>, stage_channel: Option<u16>) {
    let mut by_time: BTreeMap<u64, Option<u32>> =
        ends.iter().map(|(&s, &t)| (t, Some(s))).collect();
    for c in corrupt.iter() {
        if stage_channel.is_some_and(|id| c.channels.contains(&id)) {
            by_time.entry(c.log_time_ns.1).or_insert(None);
        }
    }
    // Number the lost stages on from the one before (or back from the one
    // after, where none is before).
    let times: Vec<u64> = by_time.keys().copied().collect();
    let mut last: Option<u32> = None;
    for t in &times {
        match by_time[t] {
            Some(s) => last = Some(s),
            None => {
                let s = last.and_then(|s| s.checked_add(1));
                by_time.insert(*t, s);
                last = s.or(last);
            }
        }
    }
    let mut next: Option<u32> = None;
    for t in times.iter().rev() {
        match by_time[t] {
            Some(s) => next = Some(s),
            None => {
                let s = next.and_then(|s| s.checked_sub(1));
                by_time.insert(*t, s);
                next = s;
            }
        }
    }
    // No stage read at all (the first decisions chunk, which defines
    // their channels, is lost): the lost ones are stages 0, 1, … in order.
    if by_time.values().all(Option::is_none) {
        for (n, s) in by_time.values_mut().enumerate() {
            *s = u32::try_from(n).ok();
        }
    }
    let after_last = by_time
        .values()
        .rev()
        .find_map(|s| *s)
        .and_then(|s| s.checked_add(1));
    for c in corrupt.iter_mut() {
        c.stage = match by_time.range(c.log_time_ns.1..).next() {
            Some((_, s)) => *s,
            None => after_last.or(Some(0)),
        };
    }
}

/// An attachment record whose stored CRC (when not zero) differs from its
/// bytes, as the corrupt entry that stands for it; none where it matches or
/// its lengths do not hold (which parsing then reports as damage).
pub fn attachment_crc_differs(body: &[u8], chunks: usize) -> Option<CorruptChunk> {
    super::lengths::check_lengths(mcap::records::op::ATTACHMENT, body).ok()?;
    let (fields, stored) = body.split_at(body.len().checked_sub(4)?);
    let stored = u32::from_le_bytes(stored.try_into().ok()?);
    let computed = crc32fast::hash(fields);
    if stored == 0 || stored == computed {
        return None;
    }
    // Log and create times (16 bytes), then the name.
    let len = u32::from_le_bytes(body.get(16..20)?.try_into().ok()?) as usize;
    let name = String::from_utf8_lossy(body.get(20..20 + len)?).into_owned();
    Some(CorruptChunk {
        chunk: chunks,
        offset: None,
        log_time_ns: (0, 0),
        channels: Vec::new(),
        why: format!("its CRC is {computed:#010x}, and the file says {stored:#010x}"),
        stage: None,
        images_only: false,
        attachment: Some(saccade_components::limits::echo(&name)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunk(end: u64, channels: &[u16]) -> CorruptChunk {
        CorruptChunk {
            chunk: 0,
            offset: None,
            log_time_ns: (end.saturating_sub(5), end),
            channels: channels.to_vec(),
            why: String::new(),
            stage: None,
            images_only: false,
            attachment: None,
        }
    }

    #[test]
    fn a_chunk_belongs_to_the_first_stage_ending_at_or_after_it() {
        // Stages 0, 1, 3 read, ending at 10, 20, 40; stage 2's decisions
        // chunk (channel 9 is the stage row's) lost, ending at 30.
        let ends = BTreeMap::from([(0, 10), (1, 20), (3, 40)]);
        let mut lost = vec![
            chunk(20, &[1, 2]), // stage 1's images
            chunk(30, &[5, 9]), // stage 2's decisions
            chunk(27, &[1]),    // stage 2's images, ending before its decisions
            chunk(8, &[1]),     // stage 0's images
            chunk(55, &[1]),    // a stage never finished
        ];
        place(&mut lost, &ends, Some(9));
        let stages: Vec<_> = lost.iter().map(|c| c.stage).collect();
        assert_eq!(stages, [Some(1), Some(2), Some(2), Some(0), Some(4)]);
    }

    #[test]
    fn lost_stages_before_any_read_are_numbered_back() {
        // Stages 0 and 1 lost, stage 2 read.
        let ends = BTreeMap::from([(2, 30)]);
        let mut lost = vec![chunk(10, &[9]), chunk(20, &[9])];
        place(&mut lost, &ends, Some(9));
        assert_eq!(lost[0].stage, Some(0));
        assert_eq!(lost[1].stage, Some(1));
    }

    #[test]
    fn with_no_stage_read_the_lost_ones_count_from_zero() {
        // The first decisions chunk lost: no later stage row can be read.
        let mut lost = vec![chunk(30, &[9]), chunk(10, &[1]), chunk(10, &[9])];
        place(&mut lost, &BTreeMap::new(), Some(9));
        let stages: Vec<_> = lost.iter().map(|c| c.stage).collect();
        assert_eq!(stages, [Some(1), Some(0), Some(0)]);
    }

    #[test]
    fn a_footer_that_does_not_lead_to_the_data_end_is_a_summary_that_differs() {
        // Magic, a data end (CRC 1), an empty summary, the footer, magic.
        let mut buf = mcap::MAGIC.to_vec();
        buf.push(op::DATA_END);
        buf.extend(4u64.to_le_bytes());
        buf.extend(1u32.to_le_bytes());
        let footer = buf.len();
        buf.push(op::FOOTER);
        buf.extend(20u64.to_le_bytes());
        buf.extend(0u64.to_le_bytes());
        buf.extend(0u64.to_le_bytes());
        buf.extend(7u32.to_le_bytes());
        buf.extend(mcap::MAGIC);
        assert_eq!(sections(&buf).summary, Crc::Differs, "the CRC is 7");
        // Summary start flipped to point past the data end.
        buf[footer + 9] = 20;
        assert_eq!(sections(&buf).summary, Crc::Differs);
        assert_eq!(sections(&buf).data, Crc::Absent);
        // No CRC stored: nothing to say.
        buf[footer + 25..footer + 29].fill(0);
        assert_eq!(sections(&buf).summary, Crc::Absent);
    }

    #[test]
    fn section_crcs_are_absent_from_a_cut_file() {
        assert_eq!(sections(b"\x89MCAP0\r\n"), Sections::default());
    }
}
