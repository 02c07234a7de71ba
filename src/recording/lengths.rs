//! Every length inside a record checked against the record, before the
//! mcap crate reserves memory by it: a string length of 2³² in a 30-byte
//! record must be damage, not a 4 GiB allocation.

use mcap::records::{Record, op};

/// A record parsed, its lengths checked first.
pub fn parse(opcode: u8, data: &[u8]) -> Result<Record<'static>, String> {
    check_lengths(opcode, data).and_then(|()| {
        mcap::parse_record(opcode, data)
            .map(Record::into_owned)
            .map_err(|e| e.to_string())
    })
}

/// Checks every length-prefixed string, map and blob of a record lies
/// inside the record, before the mcap crate reserves memory by it.
pub fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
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
pub struct Cursor<'a> {
    pub body: &'a [u8],
    pub at: usize,
}

impl Cursor<'_> {
    pub fn skip(&mut self, n: usize) -> Option<()> {
        let end = self.at.checked_add(n)?;
        (end <= self.body.len()).then(|| self.at = end)
    }

    pub fn u16(&mut self) -> Option<u16> {
        let b = self.body.get(self.at..self.at.checked_add(2)?)?;
        self.at += 2;
        Some(u16::from_le_bytes(b.try_into().ok()?))
    }

    /// A u32 length and that many bytes of UTF-8.
    pub fn string(&mut self) -> Option<&str> {
        let n = self.u32()?;
        let b = self.body.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        std::str::from_utf8(b).ok()
    }

    pub fn u32(&mut self) -> Option<usize> {
        let b = self.body.get(self.at..self.at.checked_add(4)?)?;
        self.at += 4;
        Some(u32::from_le_bytes(b.try_into().ok()?) as usize)
    }

    pub fn u64(&mut self) -> Option<u64> {
        let b = self.body.get(self.at..self.at.checked_add(8)?)?;
        self.at += 8;
        Some(u64::from_le_bytes(b.try_into().ok()?))
    }

    /// `n` strings, each a u32 length and its bytes.
    pub fn strings(&mut self, n: usize) -> Option<()> {
        (0..n).try_for_each(|_| {
            let len = self.u32()?;
            self.skip(len)
        })
    }

    /// A u32 byte length and that many bytes.
    pub fn blob(&mut self) -> Option<()> {
        let len = self.u32()?;
        self.skip(len)
    }

    /// A u64 byte length and that many bytes.
    pub fn blob64(&mut self) -> Option<()> {
        let len = usize::try_from(self.u64()?).ok()?;
        self.skip(len)
    }

    /// A map of strings: a u32 byte length, then key and value strings
    /// until that many bytes are read (as the mcap crate reads it).
    pub fn string_map(&mut self) -> Option<()> {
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
