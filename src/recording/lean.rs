//! A recording read without its images: a replay from recorded
//! detections needs none, and decompressing the chunks that hold them is
//! most of reading a recording.

use super::lengths::Cursor;
use mcap::records::op;

/// A copy of a complete file without the chunks that hold messages of
/// `topics` only (and their message indexes), or `None` where there is
/// nothing to leave out or the file cannot say: no summary (a cut file), a
/// summary that does not add up, no such chunk.
///
/// A replay from recorded detections needs no image; decompressing the
/// chunks that hold them is most of reading a recording. The summary's
/// channel records say which channel ids are those topics, its chunk
/// indexes which channels each chunk holds and where it lies; every
/// offset is checked against the file, and the copy is read as any file
/// is ([`super::read::Records`]), so a summary that lies can only make the read keep
/// more, or find less, never read outside the file.
pub fn without_chunks_of(buf: &[u8], topics: &[&str]) -> Option<Vec<u8>> {
    let len = buf.len();
    if len < 8 + 9 + 20 + 8 || !buf.ends_with(mcap::MAGIC) {
        return None;
    }
    let footer = len - 8 - 20;
    if buf[footer - 9] != op::FOOTER {
        return None;
    }
    let summary = u64::from_le_bytes(buf[footer..footer + 8].try_into().ok()?) as usize;
    if summary < 8 || summary > footer - 9 {
        return None;
    }
    let (mut skipped_ids, mut ranges) = (Vec::new(), Vec::new());
    let mut at = summary;
    // Channels first: the writer puts them before the chunk indexes.
    let mut indexes = Vec::new();
    while at + 9 <= footer - 9 {
        let opcode = buf[at];
        let n = usize::try_from(u64::from_le_bytes(buf[at + 1..at + 9].try_into().ok()?)).ok()?;
        let body = buf.get(at + 9..(at + 9).checked_add(n)?)?;
        let mut c = Cursor { body, at: 0 };
        match opcode {
            op::CHANNEL => {
                let id = c.u16()?;
                c.skip(2)?;
                let topic = c.string()?;
                if topics.contains(&topic) {
                    skipped_ids.push(id);
                }
            }
            op::CHUNK_INDEX => indexes.push(body),
            _ => {}
        }
        at += 9 + n;
    }
    for body in indexes {
        let mut c = Cursor { body, at: 0 };
        c.skip(16)?;
        let (start, length) = (c.u64()? as usize, c.u64()? as usize);
        let map_len = c.u32()?;
        let (mut ids, end) = (Vec::new(), c.at.checked_add(map_len)?);
        while c.at < end {
            ids.push(c.u16()?);
            c.skip(8)?;
        }
        let index_len = c.u64()? as usize;
        let stop = start.checked_add(length)?.checked_add(index_len)?;
        if start < 8 || stop > summary {
            return None;
        }
        if !ids.is_empty() && ids.iter().all(|id| skipped_ids.contains(id)) {
            ranges.push((start, stop));
        }
    }
    if ranges.is_empty() {
        return None;
    }
    ranges.sort_unstable();
    let left_out: usize = ranges.iter().map(|(a, b)| b - a).sum();
    let mut out = Vec::with_capacity(len.saturating_sub(left_out));
    let mut from = 0;
    for (start, stop) in ranges {
        if start < from {
            return None;
        }
        out.extend_from_slice(&buf[from..start]);
        from = stop;
    }
    out.extend_from_slice(&buf[from..]);
    Some(out)
}
