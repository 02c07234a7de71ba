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

use super::integrity::CorruptChunk;
use super::lengths::parse;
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

/// The records of an MCAP file in `buf`, front to back, chunks flattened
/// into their records. The closing magic may be missing (a cut file).
///
/// Each chunk is read by a reader of its own, which decompresses it whole
/// and checks its CRC (where the writer stored one) before it yields a
/// record of it. A chunk that fails is skipped, none of its records read,
/// and listed in [`Records::corrupt`]; the read goes on with the next
/// record, since a chunk's length frames it whatever its content. So a bit
/// flipped inside a chunk loses that chunk, not the file.
pub struct Records<'a> {
    buf: &'a [u8],
    len: usize,
    /// Where the file's top-level chunk records begin, in order, and where
    /// a chunk the writer never finished begins, if the file ends in one
    /// (see [`chunk_offsets`]).
    offsets: Vec<u64>,
    unfinished: Option<usize>,
    reader: LinearReader,
    /// The chunk being read.
    chunk: Option<OpenChunk>,
    /// Bytes of records still allowed, of `limit`.
    left: u64,
    limit: u64,
    done: bool,
    /// Chunk records read, whole or corrupt.
    pub chunks: usize,
    /// The chunks skipped as corrupt, in file order.
    pub corrupt: Vec<CorruptChunk>,
}

/// The largest chunk read, bytes uncompressed: it is held whole while its
/// CRC is checked.
pub const CHUNK_LIMIT: usize = 256 << 20;

impl<'a> Records<'a> {
    pub fn new(buf: &'a [u8]) -> Records<'a> {
        let options = LinearReaderOptions::default()
            .with_record_length_limit(RECORD_LIMIT)
            .with_skip_end_magic(true)
            .with_emit_chunks(true);
        let (offsets, unfinished) = chunk_offsets(buf);
        Records {
            buf,
            len: buf.len(),
            offsets,
            unfinished,
            reader: LinearReader::new_with_options(options),
            chunk: None,
            left: decompressed_limit(buf.len()),
            limit: decompressed_limit(buf.len()),
            done: false,
            chunks: 0,
            corrupt: Vec::new(),
        }
    }

    /// The next record of the chunk being read, or none once it is done.
    /// A chunk with a CRC that fails before its first record (the CRC
    /// differs, or it does not decompress) is corrupt and skipped; past
    /// that, or in a chunk without a CRC, a malformed record is damage, as
    /// outside a chunk.
    fn chunk_record(&mut self) -> Option<Result<Record<'static>, Stop>> {
        let open = self.chunk.as_mut()?;
        let error = match open.reader.next_event() {
            None => None,
            Some(Ok(LinearReadEvent::ReadRequest(_))) => {
                // It was given the whole record: nothing more comes.
                open.reader.notify_read(0);
                return self.chunk_record();
            }
            Some(Ok(LinearReadEvent::Record { opcode, data })) => {
                open.yielded = true;
                if data.len() > RECORD_LIMIT {
                    return Some(Err(Stop::Damaged(format!(
                        "a record (opcode {opcode:#04x}) in chunk {} is {} bytes, more than the \
                         {RECORD_LIMIT} a record may be",
                        open.info.chunk,
                        data.len()
                    ))));
                }
                return Some(parse(opcode, data).map_err(Stop::Damaged));
            }
            Some(Err(e)) => Some(e),
        };
        let OpenChunk {
            mut info,
            checked,
            yielded,
            ..
        } = self.chunk.take().expect("a chunk being read");
        let e = error?;
        // Only what fails while the chunk is decompressed and its CRC
        // checked is corruption; a record that does not parse in a chunk
        // whose CRC matched was written so, which is damage.
        use mcap::McapError as E;
        let in_check = matches!(
            e,
            E::BadChunkCrc { .. }
                | E::DecompressionError(_)
                | E::Io(_)
                | E::UnexpectedEoc
                | E::UnexpectedEof
                | E::BadChunkLength { .. }
                | E::UnsupportedCompression(_)
                | E::EmptyDecompressorName
                | E::ChunkBufferTooLarge(_)
                | E::ChunkTooLarge(_)
        );
        if !checked || yielded || !in_check {
            return Some(Err(Stop::Damaged(format!("chunk {}: {e}", info.chunk))));
        }
        info.why = match e {
            E::BadChunkCrc { saved, calculated } => {
                format!("its records' CRC is {calculated:#010x}, and it says {saved:#010x}")
            }
            e => format!("it does not decompress into the records its CRC covers ({e})"),
        };
        self.corrupt.push(info);
        None
    }
}

/// What a chunk record opens as.
enum Opened {
    /// Its records, to be read.
    Read(Box<OpenChunk>),
    /// Nothing: it is corrupt, and skipped.
    Corrupt(CorruptChunk),
}

/// Starts reading the chunk whose record body is `data`, the `index`th of
/// the file, at `offset`: its own reader, given the whole record, checks
/// its CRC before it yields. Its uncompressed size is taken from what is
/// `left` of the allowance `limit`.
fn open_chunk(
    data: &[u8],
    index: usize,
    offset: Option<u64>,
    left: &mut u64,
    limit: u64,
) -> Result<Opened, Stop> {
    // Its compression's name is read by the length the record gives:
    // checked first, as for every record.
    let header = match parse(op::CHUNK, data) {
        Ok(Record::Chunk { header, .. }) => header,
        Ok(_) => unreachable!("a chunk's opcode parses as a chunk"),
        Err(e) => return Err(Stop::Damaged(format!("chunk {index}: {e}"))),
    };
    let info = CorruptChunk {
        chunk: index,
        offset,
        log_time_ns: (header.message_start_time, header.message_end_time),
        channels: Vec::new(),
        why: String::new(),
        stage: None,
        images_only: false,
        attachment: None,
    };
    let size = header.uncompressed_size;
    let checked = header.uncompressed_crc != 0;
    // A size no chunk may have, in a chunk with a CRC: the header's bytes
    // changed (its length still frames it), so it is corrupt and skipped;
    // without a CRC it is damage.
    if checked && (size > CHUNK_LIMIT as u64 || size > *left) {
        return Ok(Opened::Corrupt(CorruptChunk {
            why: format!("its header says it holds {size} bytes, more than a chunk may"),
            ..info
        }));
    }
    if size > CHUNK_LIMIT as u64 {
        return Err(Stop::Damaged(format!(
            "chunk {index} says it holds {size} bytes, more than the {CHUNK_LIMIT} a chunk may"
        )));
    }
    spend(left, limit, size)?;
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(CHUNK_LIMIT);
    let mut reader = LinearReader::new_with_options(options);
    let n = 9 + data.len();
    let into = reader.insert(n);
    into[0] = op::CHUNK;
    into[1..9].copy_from_slice(&(data.len() as u64).to_le_bytes());
    into[9..].copy_from_slice(data);
    reader.notify_read(n);
    Ok(Opened::Read(Box::new(OpenChunk {
        reader,
        checked,
        yielded: false,
        info,
    })))
}

/// Takes `n` bytes of records from what is `left` of the allowance
/// `limit`, or refuses them.
fn spend(left: &mut u64, limit: u64, n: u64) -> Result<(), Stop> {
    if n > *left {
        return Err(Stop::Damaged(format!(
            "its records add up to more than {limit} bytes, 64 times the file and one record: \
             refused as a decompression bomb"
        )));
    }
    *left -= n;
    Ok(())
}

/// A chunk being read: its reader and what the file says of it.
struct OpenChunk {
    reader: LinearReader,
    /// It has a CRC, which its reader checks before its first record.
    checked: bool,
    /// A record of it has been yielded.
    yielded: bool,
    info: CorruptChunk,
}

impl Iterator for Records<'_> {
    type Item = Result<Record<'static>, Stop>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let out = loop {
            if self.chunk.is_some() {
                match self.chunk_record() {
                    Some(r) => break r,
                    None => continue,
                }
            }
            match self.reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let n = need.min(self.buf.len());
                    self.reader.insert(n).copy_from_slice(&self.buf[..n]);
                    self.reader.notify_read(n);
                    self.buf = &self.buf[n..];
                }
                Ok(LinearReadEvent::Record { opcode, data }) if opcode == op::CHUNK => {
                    let index = self.chunks;
                    self.chunks += 1;
                    let offset = self.offsets.get(index).copied();
                    match open_chunk(data, index, offset, &mut self.left, self.limit) {
                        Ok(Opened::Read(open)) => self.chunk = Some(*open),
                        Ok(Opened::Corrupt(lost)) => self.corrupt.push(lost),
                        Err(e) => break Err(e),
                    }
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    if let Err(e) = spend(&mut self.left, self.limit, data.len() as u64) {
                        break Err(e);
                    }
                    // An attachment whose CRC differs (a segment's keyframe)
                    // is corrupt, as a chunk is: skipped, and the read goes on.
                    if opcode == op::ATTACHMENT
                        && let Some(lost) =
                            super::integrity::attachment_crc_differs(data, self.chunks)
                    {
                        self.corrupt.push(lost);
                        continue;
                    }
                    let parsed = parse(opcode, data).map_err(Stop::Damaged);
                    // A lost chunk's message indexes follow it: they say
                    // which channels it held.
                    if let (Ok(Record::MessageIndex(index)), Some(last)) =
                        (&parsed, self.corrupt.last_mut())
                        && last.chunk + 1 == self.chunks
                    {
                        last.channels.push(index.channel_id);
                    }
                    break parsed;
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

/// Where the file's top-level chunk records begin, in order, walked by
/// the records' lengths as far as they go; and where the last one begins
/// if it is a chunk the writer never finished: the mcap writer starts a
/// chunk with a length of 2⁶⁴ − 1 and patches it when the chunk is done,
/// so a process killed while writing one leaves exactly that at the end of
/// its file. Reading into it is a cut (the process died), not damage.
fn chunk_offsets(buf: &[u8]) -> (Vec<u64>, Option<usize>) {
    let mut offsets = Vec::new();
    let mut at = 8usize;
    while let Some(head) = at.checked_add(9).and_then(|end| buf.get(at..end)) {
        let len = u64::from_le_bytes(head[1..].try_into().expect("eight bytes"));
        if head[0] == op::CHUNK {
            if len == u64::MAX {
                return (offsets, Some(at));
            }
            offsets.push(at as u64);
        }
        let Some(next) = usize::try_from(len)
            .ok()
            .and_then(|n| at.checked_add(9)?.checked_add(n))
        else {
            break;
        };
        at = next;
    }
    (offsets, None)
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
        let got: Vec<_> = Records::new(&buf).collect();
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
            let got: Vec<_> = Records::new(&buf).collect();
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
        let got: Vec<_> = Records::new(&buf).collect();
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
        let got: Vec<_> = Records::new(&buf).collect();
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
        let got: Vec<Record> = Records::new(&buf).map(Result::unwrap).collect();
        assert!(matches!(&got[0], Record::Header(h) if h.profile == "saccade"));
        assert!(matches!(&got[1], Record::Metadata(m) if m.metadata["k"] == "v"));
    }

    #[test]
    fn a_file_cut_inside_a_record_is_cut_not_damaged() {
        let mut header = string("saccade");
        header.extend(string("test"));
        let buf = file(&[(op::HEADER, header)]);
        let got: Vec<_> = Records::new(&buf[..buf.len() - 3]).collect();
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
        let got: Vec<_> = Records::new(&buf).collect();
        assert!(matches!(got.last(), Some(Err(Stop::Cut(_)))), "{got:?}");
        // The same chunk with a finished length is damage.
        let at = buf.len() - 11 - 8 - 4 - 4 - 8 - 16 - 8;
        buf[at..at + 8].copy_from_slice(&40u64.to_le_bytes());
        let got: Vec<_> = Records::new(&buf).collect();
        assert!(matches!(got.last(), Some(Err(Stop::Damaged(_)))), "{got:?}");
    }

    #[test]
    fn a_chunk_whose_compression_name_is_longer_than_it_is_damage() {
        // Times, uncompressed size and CRC, then the name's length.
        let mut body = vec![0u8; 28];
        body.extend(u32::MAX.to_le_bytes());
        body.extend(b"zstd");
        let buf = file(&[(op::CHUNK, body)]);
        let got: Vec<_> = Records::new(&buf).collect();
        let e = got[0].as_ref().unwrap_err();
        assert!(
            e.is_damage() && e.message().contains("longer than itself"),
            "{e:?}"
        );
    }

    /// Three messages on one channel, a chunk each, zstd or not.
    fn three_chunks(compress: bool) -> Vec<u8> {
        let mut out = std::io::Cursor::new(Vec::new());
        let mut w = mcap::WriteOptions::new()
            .compression(compress.then_some(mcap::Compression::Zstd))
            .create(&mut out)
            .unwrap();
        let none = std::collections::BTreeMap::new();
        let ch = w.add_channel(0, "/t", "json", &none).unwrap();
        for i in 0..3u64 {
            let h = mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i as u32,
                log_time: 10 * (i + 1),
                publish_time: 10 * (i + 1),
            };
            w.write_to_known_channel(&h, format!("{{\"n\":{i}}}").repeat(20).as_bytes())
                .unwrap();
            w.flush().unwrap();
        }
        w.finish().unwrap();
        drop(w);
        out.into_inner()
    }

    fn messages(buf: &[u8]) -> (Vec<u64>, Vec<CorruptChunk>) {
        let mut r = Records::new(buf);
        let times = r
            .by_ref()
            .filter_map(|x| match x.unwrap() {
                Record::Message { header, .. } => Some(header.log_time),
                _ => None,
            })
            .collect();
        (times, r.corrupt)
    }

    #[test]
    fn a_chunk_whose_crc_differs_is_skipped_and_the_next_read() {
        for compress in [false, true] {
            let clean = three_chunks(compress);
            let (times, corrupt) = messages(&clean);
            assert_eq!((times, corrupt.len()), (vec![10, 20, 30], 0));
            let chunks = crate::fuzz::mutate::chunk_data(&clean);
            assert_eq!(chunks.len(), 3);
            // A bit flipped in the middle chunk's records, its CRC kept.
            let (_, from, to) = chunks[1];
            let mut bad = clean.clone();
            bad[(from + to) / 2] ^= 0x10;
            let (times, corrupt) = messages(&bad);
            assert_eq!(times, [10, 30], "compressed: {compress}");
            assert_eq!(corrupt.len(), 1);
            let c = &corrupt[0];
            assert_eq!((c.chunk, c.log_time_ns, c.channels.len()), (1, (20, 20), 1));
            assert_eq!(c.offset, Some(chunks_at(&clean)[1] as u64));
            assert!(
                c.why.contains("CRC") || c.why.contains("decompress"),
                "{}",
                c.why
            );
            // The data section's CRC says so too; the summary's does not.
            let crc = super::super::integrity::sections(&bad);
            assert_eq!(crc.data, super::super::integrity::Crc::Differs);
            assert_eq!(crc.summary, super::super::integrity::Crc::Matches);
            let crc = super::super::integrity::sections(&clean);
            assert_eq!(crc.data, super::super::integrity::Crc::Matches);
        }
    }

    fn chunks_at(buf: &[u8]) -> Vec<usize> {
        chunk_offsets(buf)
            .0
            .into_iter()
            .map(|a| a as usize)
            .collect()
    }

    #[test]
    fn the_decompressed_total_is_bounded_by_the_file() {
        assert_eq!(decompressed_limit(1000), 64_000 + RECORD_LIMIT as u64);
    }
}
