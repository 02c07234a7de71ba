//! Reading MCAP records from a file in memory, bounded.
//!
//! Every length in an MCAP file sizes something: a record, a chunk, a
//! string inside a record. The mcap crate's in-memory readers set no
//! record-length limit when they flatten chunks, and its record parser
//! reserves a string's declared length before reading it, so a 25-byte file
//! can ask for 2⁶⁴ bytes and a 10 MB one for 4 GB. This reader drives the
//! crate's sans-io reader itself with these bounds:
//!
//! * no record longer than [`RECORD_LIMIT`] (the largest saccade writes is a
//!   5.2 MB panorama);
//! * no string or map inside a record longer than what is left of the
//!   record, checked before the crate parses it;
//! * no more than [`decompressed_limit`] bytes of records in all, so a
//!   small file of highly compressed chunks cannot fill memory.
//!
//! A malformed record ends the read as a cut file's last record does: what
//! came before it is kept. The two are told apart ([`Stop`]): a file cut
//! by a crash is expected and replays up to the cut; a damaged one is an
//! error once what it holds has been used.

use mcap::records::{Record, op};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// The longest record read, bytes.
pub const RECORD_LIMIT: usize = 64 << 20;

/// The most bytes of records read from a file of `file_len` bytes: 64
/// times the file and one more record (saccade's recordings decompress to
/// about 1.5 times their size).
pub fn decompressed_limit(file_len: usize) -> u64 {
    (file_len as u64).saturating_mul(64) + RECORD_LIMIT as u64
}

/// Why a read ended before the file did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Stop {
    /// The file ends inside a record: cut off (a crash, a full disk).
    Cut(String),
    /// A record is malformed or asks for more than the bounds allow.
    Damaged(String),
}

impl Stop {
    pub fn message(&self) -> &str {
        match self {
            Stop::Cut(m) | Stop::Damaged(m) => m,
        }
    }

    pub fn is_damage(&self) -> bool {
        matches!(self, Stop::Damaged(_))
    }
}

/// The records of an MCAP file in `buf`, front to back; chunks are
/// flattened into their records unless `emit_chunks`. The closing magic
/// may be missing (a cut file).
pub struct Records<'a> {
    buf: &'a [u8],
    len: usize,
    /// Where a chunk the writer never finished begins, if the file ends
    /// in one (see [`unfinished_chunk`]).
    unfinished: Option<usize>,
    reader: LinearReader,
    /// Bytes of records still allowed, of `limit`.
    left: u64,
    limit: u64,
    done: bool,
}

impl<'a> Records<'a> {
    pub fn new(buf: &'a [u8], emit_chunks: bool) -> Records<'a> {
        let options = LinearReaderOptions::default()
            .with_record_length_limit(RECORD_LIMIT)
            .with_skip_end_magic(true)
            .with_emit_chunks(emit_chunks);
        Records {
            buf,
            len: buf.len(),
            unfinished: unfinished_chunk(buf),
            reader: LinearReader::new_with_options(options),
            left: decompressed_limit(buf.len()),
            limit: decompressed_limit(buf.len()),
            done: false,
        }
    }
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, Stop>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let out = loop {
            match self.reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let len = data.len() as u64;
                    if len > self.left {
                        break Err(Stop::Damaged(format!(
                            "its records add up to more than {} bytes, 64 times the file and \
                             one record: refused as a decompression bomb",
                            self.limit
                        )));
                    }
                    self.left -= len;
                    break check_lengths(opcode, data)
                        .and_then(|()| {
                            mcap::parse_record(opcode, data)
                                .map(Record::into_owned)
                                .map_err(|e| e.to_string())
                        })
                        .map_err(Stop::Damaged);
                }
                Err(mcap::McapError::UnexpectedEof) => {
                    break Err(Stop::Cut("the file ends inside a record".into()));
                }
                Err(e)
                    if self
                        .unfinished
                        .is_some_and(|at| self.len - self.buf.len() > at) =>
                {
                    break Err(Stop::Cut(format!(
                        "the file ends inside a chunk that was being written ({e})"
                    )));
                }
                Err(e) => break Err(Stop::Damaged(e.to_string())),
            }
        };
        self.done = out.is_err();
        Some(out)
    }
}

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
/// is ([`Records`]), so a summary that lies can only make the read keep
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

/// Where the file's last top-level record begins if it is a chunk the
/// writer never finished: the mcap writer starts a chunk with a length of
/// 2⁶⁴ − 1 and patches it when the chunk is done, so a process killed
/// while writing one leaves exactly that at the end of its file. Reading
/// into it is a cut (the process died), not damage.
fn unfinished_chunk(buf: &[u8]) -> Option<usize> {
    let mut at = 8usize;
    while let Some(head) = buf.get(at..at.checked_add(9)?) {
        let len = u64::from_le_bytes(head[1..].try_into().ok()?);
        if head[0] == op::CHUNK && len == u64::MAX {
            return Some(at);
        }
        at = at.checked_add(9)?.checked_add(usize::try_from(len).ok()?)?;
    }
    None
}

/// Checks every length-prefixed string, map and blob of a record lies
/// inside the record, before the mcap crate reserves memory by it.
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut c = Cursor { body, at: 0 };
    let ok = match opcode {
        op::HEADER => c.strings(2),
        op::SCHEMA => c.skip(2).and_then(|_| c.strings(2)),
        op::CHANNEL => c
            .skip(4)
            .and_then(|_| c.strings(2))
            .and_then(|_| c.string_map()),
        op::CHUNK => c.skip(28).and_then(|_| c.strings(1)),
        op::CHUNK_INDEX => c
            .skip(32)
            .and_then(|_| c.blob())
            .and_then(|_| c.skip(8))
            .and_then(|_| c.strings(1)),
        op::ATTACHMENT => c
            .skip(16)
            .and_then(|_| c.strings(2))
            .and_then(|_| c.blob64())
            .and_then(|_| c.skip(4)),
        op::ATTACHMENT_INDEX => c.skip(40).and_then(|_| c.strings(2)),
        op::METADATA => c.strings(1).and_then(|_| c.string_map()),
        op::METADATA_INDEX => c.skip(16).and_then(|_| c.strings(1)),
        _ => Some(()),
    };
    ok.ok_or_else(|| {
        format!(
            "a record (opcode {opcode:#04x}, {} bytes) declares a field longer than itself",
            body.len()
        )
    })
}

/// A read position in a record's body; every step fails past its end.
struct Cursor<'a> {
    body: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn skip(&mut self, n: usize) -> Option<()> {
        let end = self.at.checked_add(n)?;
        (end <= self.body.len()).then(|| self.at = end)
    }

    fn u16(&mut self) -> Option<u16> {
        let b = self.body.get(self.at..self.at.checked_add(2)?)?;
        self.at += 2;
        Some(u16::from_le_bytes(b.try_into().ok()?))
    }

    /// A u32 length and that many bytes of UTF-8.
    fn string(&mut self) -> Option<&str> {
        let n = self.u32()?;
        let b = self.body.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        std::str::from_utf8(b).ok()
    }

    fn u32(&mut self) -> Option<usize> {
        let b = self.body.get(self.at..self.at.checked_add(4)?)?;
        self.at += 4;
        Some(u32::from_le_bytes(b.try_into().ok()?) as usize)
    }

    fn u64(&mut self) -> Option<u64> {
        let b = self.body.get(self.at..self.at.checked_add(8)?)?;
        self.at += 8;
        Some(u64::from_le_bytes(b.try_into().ok()?))
    }

    /// `n` strings, each a u32 length and its bytes.
    fn strings(&mut self, n: usize) -> Option<()> {
        (0..n).try_for_each(|_| {
            let len = self.u32()?;
            self.skip(len)
        })
    }

    /// A u32 byte length and that many bytes.
    fn blob(&mut self) -> Option<()> {
        let len = self.u32()?;
        self.skip(len)
    }

    /// A u64 byte length and that many bytes.
    fn blob64(&mut self) -> Option<()> {
        let len = usize::try_from(self.u64()?).ok()?;
        self.skip(len)
    }

    /// A map of strings: a u32 byte length, then key and value strings
    /// until that many bytes are read (as the mcap crate reads it).
    fn string_map(&mut self) -> Option<()> {
        let len = self.u32()?;
        let end = self.at.checked_add(len)?;
        if end > self.body.len() {
            return None;
        }
        while self.at < end {
            self.strings(2)?;
        }
        Some(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(records: &[(u8, Vec<u8>)]) -> Vec<u8> {
        let mut out = mcap::MAGIC.to_vec();
        for (opcode, body) in records {
            out.push(*opcode);
            out.extend((body.len() as u64).to_le_bytes());
            out.extend(body);
        }
        out
    }

    fn string(s: &str) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend(s.as_bytes());
        out
    }

    #[test]
    fn a_header_of_length_u64_max_is_an_error_not_a_panic() {
        // The 25-byte file: magic, a Header opcode, a length of u64::MAX,
        // and eight bytes of it.
        let mut buf = mcap::MAGIC.to_vec();
        buf.push(op::HEADER);
        buf.extend(u64::MAX.to_le_bytes());
        buf.extend([0; 8]);
        assert_eq!(buf.len(), 25);
        let got: Vec<_> = Records::new(&buf, false).collect();
        assert_eq!(got.len(), 1);
        let e = got[0].as_ref().unwrap_err();
        assert!(e.is_damage() && e.message().contains("length"), "{e:?}");
    }

    #[test]
    fn records_longer_than_the_limit_are_refused_before_reading() {
        for len in [1u64 << 32, 1 << 40] {
            let mut buf = mcap::MAGIC.to_vec();
            buf.push(op::METADATA);
            buf.extend(len.to_le_bytes());
            buf.extend([0; 64]);
            let got: Vec<_> = Records::new(&buf, false).collect();
            assert!(got[0].is_err(), "a {len}-byte record");
        }
    }

    #[test]
    fn a_string_longer_than_its_record_is_refused() {
        // A header whose profile claims 2³² − 1 bytes: the crate would
        // reserve 4 GiB for it.
        let mut body = u32::MAX.to_le_bytes().to_vec();
        body.extend(string("lib"));
        let buf = file(&[(op::HEADER, body)]);
        let got: Vec<_> = Records::new(&buf, false).collect();
        let e = got[0].as_ref().unwrap_err();
        assert!(
            e.message().contains("declares a field longer than itself"),
            "{e:?}"
        );
    }

    #[test]
    fn an_attachment_too_short_for_its_crc_is_an_error() {
        // The crate slices `body[header..len − 4]`: with fewer than four
        // bytes after the data length it would panic.
        let mut body = vec![0; 16];
        body.extend(string("a"));
        body.extend(string("b"));
        body.extend(0u64.to_le_bytes());
        body.extend([0; 2]);
        let buf = file(&[(op::ATTACHMENT, body)]);
        let got: Vec<_> = Records::new(&buf, false).collect();
        assert!(got[0].is_err());
    }

    #[test]
    fn well_formed_records_read_back() {
        let mut header = string("saccade");
        header.extend(string("test"));
        let mut meta = string("run");
        let mut map = string("k");
        map.extend(string("v"));
        meta.extend((map.len() as u32).to_le_bytes());
        meta.extend(map);
        let buf = file(&[(op::HEADER, header), (op::METADATA, meta)]);
        let got: Vec<Record> = Records::new(&buf, false).map(Result::unwrap).collect();
        assert!(matches!(&got[0], Record::Header(h) if h.profile == "saccade"));
        assert!(matches!(&got[1], Record::Metadata(m) if m.metadata["k"] == "v"));
    }

    #[test]
    fn a_file_cut_inside_a_record_is_cut_not_damaged() {
        let mut header = string("saccade");
        header.extend(string("test"));
        let buf = file(&[(op::HEADER, header)]);
        let got: Vec<_> = Records::new(&buf[..buf.len() - 3], false).collect();
        assert!(matches!(&got[0], Err(Stop::Cut(_))), "{got:?}");
    }

    #[test]
    fn a_chunk_the_writer_never_finished_is_a_cut() {
        // The writer's placeholder: a chunk of length 2⁶⁴ − 1 with sizes of
        // 2⁶⁴ − 1, and the data written before the process died.
        let mut header = string("saccade");
        header.extend(string("test"));
        let mut buf = file(&[(op::HEADER, header)]);
        buf.push(op::CHUNK);
        buf.extend(u64::MAX.to_le_bytes());
        buf.extend([0; 16]);
        buf.extend(u64::MAX.to_le_bytes());
        buf.extend(u32::MAX.to_le_bytes());
        buf.extend(string(""));
        buf.extend(u64::MAX.to_le_bytes());
        buf.extend([0x05, 40, 0, 0, 0, 0, 0, 0, 0, 1, 2]);
        let got: Vec<_> = Records::new(&buf, false).collect();
        assert!(matches!(got.last(), Some(Err(Stop::Cut(_)))), "{got:?}");
        // The same chunk with a finished length is damage.
        let at = buf.len() - 11 - 8 - 4 - 4 - 8 - 16 - 8;
        buf[at..at + 8].copy_from_slice(&40u64.to_le_bytes());
        let got: Vec<_> = Records::new(&buf, false).collect();
        assert!(matches!(got.last(), Some(Err(Stop::Damaged(_)))), "{got:?}");
    }

    #[test]
    fn the_decompressed_total_is_bounded_by_the_file() {
        assert_eq!(decompressed_limit(1000), 64_000 + RECORD_LIMIT as u64);
    }
}
