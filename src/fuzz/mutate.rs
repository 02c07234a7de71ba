//! Seeded mutators: raw bytes, MCAP records, numbers in TOML text, and
//! JSON values. Each takes a valid input and breaks it the ways hostile
//! inputs break: lengths set to extremes, numbers to NaN, infinity, zero
//! and 10³⁰⁰, records cut, dropped or repeated.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

/// Integers that break length, count and size fields.
pub const INTERESTING: [u64; 22] = [
    0,
    1,
    2,
    7,
    8,
    9,
    0x7f,
    0xff,
    0x100,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_fffe,
    0xffff_ffff,
    1 << 32,
    (1 << 32) + 1,
    1 << 40,
    1 << 48,
    1 << 62,
    u64::MAX - 8,
    u64::MAX,
];

/// Numbers that break the numeric fields of descriptions, as TOML text.
pub const NUMBERS: [&str; 24] = [
    "0",
    "-0.0",
    "1",
    "-1",
    "0.5",
    "1e-5",
    "1e-300",
    "200",
    "-200",
    "1e6",
    "-1e6",
    "1e300",
    "-1e300",
    "nan",
    "inf",
    "-inf",
    "4294967295",
    "4294967296",
    "18446744073709551615",
    "9223372036854775807",
    "-9223372036854775808",
    "100000",
    "8192",
    "65535",
];

/// A few generic byte mutations of `buf`: bit flips, interesting integers
/// written over it, bytes inserted, removed or repeated, a truncation.
pub fn bytes(rng: &mut ChaCha8Rng, buf: &mut Vec<u8>) {
    for _ in 0..rng.random_range(1..=4) {
        if buf.is_empty() {
            buf.push(rng.random());
            continue;
        }
        let at = rng.random_range(0..buf.len());
        match rng.random_range(0..6) {
            0 => buf[at] ^= 1 << rng.random_range(0..8),
            1 => buf[at] = rng.random(),
            2 => write_int(rng, buf, at),
            3 => {
                let n = rng.random_range(1..=16).min(buf.len() - at);
                buf.drain(at..at + n);
            }
            4 => {
                let n = rng.random_range(1..=64).min(buf.len() - at);
                let copy: Vec<u8> = buf[at..at + n].to_vec();
                let to = rng.random_range(0..=buf.len());
                buf.splice(to..to, copy);
            }
            _ => buf.truncate(at),
        }
    }
}

/// Writes an interesting integer (as 1, 2, 4 or 8 little-endian bytes)
/// at `at`, as far as `buf` reaches.
fn write_int(rng: &mut ChaCha8Rng, buf: &mut [u8], at: usize) {
    let v = INTERESTING[rng.random_range(0..INTERESTING.len())];
    let width = [1, 2, 4, 8][rng.random_range(0..4)];
    for (i, b) in v.to_le_bytes().iter().take(width).enumerate() {
        if let Some(slot) = buf.get_mut(at + i) {
            *slot = *b;
        }
    }
}

/// Where each top-level record of an MCAP file starts: (offset, opcode,
/// length), as far as the file parses.
pub fn mcap_records(buf: &[u8]) -> Vec<(usize, u8, u64)> {
    let mut out = Vec::new();
    let mut at = 8;
    while at + 9 <= buf.len() {
        let op = buf[at];
        let len = u64::from_le_bytes(buf[at + 1..at + 9].try_into().expect("8 bytes"));
        out.push((at, op, len));
        match (at as u64 + 9).checked_add(len) {
            Some(next) if next <= buf.len() as u64 => at = next as usize,
            _ => break,
        }
    }
    out
}

/// Where each top-level chunk's compressed records lie in an MCAP file:
/// (the chunk's place among the chunks, its first byte, its end).
pub fn chunk_data(buf: &[u8]) -> Vec<(usize, usize, usize)> {
    let u = |at: usize, n: usize| -> Option<u64> {
        let b = buf.get(at..at + n)?;
        let mut v = [0u8; 8];
        v[..n].copy_from_slice(b);
        Some(u64::from_le_bytes(v))
    };
    mcap_records(buf)
        .into_iter()
        .filter(|(_, op, _)| *op == 0x06)
        .enumerate()
        .filter_map(|(i, (at, _, _))| {
            // Start and end times, uncompressed size and CRC, then the
            // compression string and the compressed size.
            let clen = u(at + 9 + 28, 4)? as usize;
            let size_at = at + 9 + 32 + clen;
            let size = usize::try_from(u(size_at, 8)?).ok()?;
            let from = size_at + 8;
            (size > 0 && from.checked_add(size)? <= buf.len()).then_some((i, from, from + size))
        })
        .collect()
}

/// Flips one to three bits inside one chunk's compressed records and
/// leaves every CRC as it was: what a disk or a copy does to a file. The
/// chunk's place among the chunks, or none where the file has no chunk.
pub fn chunk_bits(rng: &mut ChaCha8Rng, buf: &mut [u8]) -> Option<usize> {
    let chunks = chunk_data(buf);
    if chunks.is_empty() {
        return None;
    }
    let (chunk, from, to) = chunks[rng.random_range(0..chunks.len())];
    for _ in 0..rng.random_range(1..=3) {
        buf[rng.random_range(from..to)] ^= 1 << rng.random_range(0..8);
    }
    Some(chunk)
}

/// A record-aware MCAP mutation: a record's length set to an extreme, a
/// length or size field inside a record (strings, a chunk's sizes) set to
/// one, a record dropped, repeated or cut; then maybe byte mutations.
pub fn mcap(rng: &mut ChaCha8Rng, buf: &mut Vec<u8>) {
    let records = mcap_records(buf);
    if records.is_empty() {
        return bytes(rng, buf);
    }
    let (at, op, len) = records[rng.random_range(0..records.len())];
    let body = at + 9;
    match rng.random_range(0..7) {
        0 => {
            let v = INTERESTING[rng.random_range(0..INTERESTING.len())];
            buf[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
        }
        1 => {
            let v = (len as i64 + rng.random_range(-9..=9)) as u64;
            buf[at + 1..at + 9].copy_from_slice(&v.to_le_bytes());
        }
        2 => {
            // A u32 or u64 field near the start of the body, where the
            // strings' lengths and a chunk's sizes are.
            let reach = (len as usize).clamp(1, 64);
            let off = body + rng.random_range(0..reach);
            if off < buf.len() {
                write_int(rng, buf, off);
            }
        }
        3 if op == 0x06 => {
            // A chunk: uncompressed size (+16), compression length (+28),
            // or the compressed size after the compression string.
            let clen = buf.get(body + 28..body + 32).map_or(0, |b| {
                u32::from_le_bytes(b.try_into().expect("4 bytes")) as usize
            });
            let field = [body + 16, body + 28, body + 32 + clen][rng.random_range(0..3)];
            if field < buf.len() {
                write_int(rng, buf, field);
            }
        }
        4 => {
            let end = (body as u64 + len).min(buf.len() as u64) as usize;
            buf.drain(at..end);
        }
        5 => {
            let end = (body as u64 + len).min(buf.len() as u64) as usize;
            let copy = buf[at..end].to_vec();
            buf.splice(end..end, copy);
        }
        _ => buf.truncate(rng.random_range(at..buf.len().max(at + 1))),
    }
    if rng.random_bool(0.3) {
        bytes(rng, buf);
    }
}

/// The spans of the number-like tokens of TOML text (digits, signs,
/// `nan`, `inf`), outside strings.
fn number_tokens(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let (mut i, mut in_string) = (0, false);
    while i < b.len() {
        let c = b[i];
        if c == b'"' {
            in_string = !in_string;
            i += 1;
            continue;
        }
        let starts = !in_string
            && (c.is_ascii_digit() || c == b'-' || c == b'+' || c == b'n' || c == b'i')
            && (i == 0 || matches!(b[i - 1], b' ' | b'[' | b',' | b'=' | b'\n'));
        if starts {
            let mut j = i + 1;
            while j < b.len()
                && (b[j].is_ascii_alphanumeric() || matches!(b[j], b'.' | b'_' | b'+' | b'-'))
            {
                j += 1;
            }
            let token = &text[i..j];
            if token.bytes().any(|x| x.is_ascii_digit())
                || token.contains("nan")
                || token.contains("inf")
            {
                out.push((i, j));
            }
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

/// Numbers in TOML text replaced by extremes, lines dropped or repeated.
pub fn toml(rng: &mut ChaCha8Rng, text: &str) -> String {
    let mut out = text.to_owned();
    for _ in 0..rng.random_range(1..=3) {
        match rng.random_range(0..8) {
            0 => {
                let lines: Vec<&str> = out.lines().collect();
                if !lines.is_empty() {
                    let k = rng.random_range(0..lines.len());
                    let mut l = lines.clone();
                    if rng.random_bool(0.5) {
                        l.remove(k);
                    } else {
                        l.insert(k, lines[k]);
                    }
                    out = l.join("\n");
                }
            }
            _ => {
                let tokens = number_tokens(&out);
                if tokens.is_empty() {
                    continue;
                }
                let (a, b) = tokens[rng.random_range(0..tokens.len())];
                let v = NUMBERS[rng.random_range(0..NUMBERS.len())];
                out.replace_range(a..b, v);
            }
        }
    }
    out
}

/// Numbers a JSON description may be given: what JSON can hold of the
/// extremes (it has no NaN or infinity).
const JSON_NUMBERS: [f64; 14] = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-5,
    1e-300,
    200.0,
    -200.0,
    1e6,
    -1e6,
    1e300,
    -1e300,
    200_000.0,
    4_294_967_296.0,
];

/// One number, string or value of a JSON document replaced by an extreme.
pub fn json(rng: &mut ChaCha8Rng, v: &mut Value) {
    let mut leaves = Vec::new();
    collect_leaves(v, &mut Vec::new(), &mut leaves);
    if leaves.is_empty() {
        return;
    }
    let path = &leaves[rng.random_range(0..leaves.len())];
    let mut at = &mut *v;
    for k in path {
        at = match (at, k) {
            (Value::Object(m), Key::Field(f)) => m.get_mut(f).expect("collected"),
            (Value::Array(a), Key::Index(i)) => &mut a[*i],
            _ => unreachable!("paths follow the document"),
        };
    }
    *at = match rng.random_range(0..10) {
        0 => Value::Null,
        1 => Value::String("x".into()),
        2 => serde_json::json!(u64::MAX),
        3 => serde_json::json!(-1),
        _ => serde_json::json!(JSON_NUMBERS[rng.random_range(0..JSON_NUMBERS.len())]),
    };
}

enum Key {
    Field(String),
    Index(usize),
}

fn collect_leaves(v: &Value, path: &mut Vec<Key>, out: &mut Vec<Vec<Key>>) {
    let copy = |p: &[Key]| -> Vec<Key> {
        p.iter()
            .map(|k| match k {
                Key::Field(f) => Key::Field(f.clone()),
                Key::Index(i) => Key::Index(*i),
            })
            .collect()
    };
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                path.push(Key::Field(k.clone()));
                collect_leaves(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(Key::Index(i));
                collect_leaves(x, path, out);
                path.pop();
            }
        }
        _ => out.push(copy(path)),
    }
}

/// Model specs a recording may name that a replay must not trust.
pub const MODEL_SPECS: [&str; 12] = [
    "onnx:threads=100000",
    "onnx:threads=0",
    "onnx:model=/etc/passwd",
    "onnx:model=/dev/zero",
    "learned:model=/dev/zero",
    "onnx:score=nan",
    "onnx:layout=nope",
    "plugin:weights=/etc/shadow",
    "",
    "builtin:x=1",
    "learned:threads=64000",
    "onnx:model=",
];

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn numbers_outside_strings_are_found() {
        let t = "a = 1.5\nname = \"x2\"\nb = [-3, 4e2]\nc = nan\n";
        let found: Vec<&str> = number_tokens(t).iter().map(|&(a, b)| &t[a..b]).collect();
        assert_eq!(found, ["1.5", "-3", "4e2", "nan"]);
    }

    #[test]
    fn mcap_records_are_walked_from_the_magic() {
        let mut buf = b"\x89MCAP0\r\n".to_vec();
        buf.push(1);
        buf.extend(3u64.to_le_bytes());
        buf.extend([0; 3]);
        buf.push(2);
        buf.extend(0u64.to_le_bytes());
        assert_eq!(mcap_records(&buf), [(8, 1, 3), (20, 2, 0)]);
    }

    #[test]
    fn mutators_are_seeded() {
        let run = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut v = serde_json::json!({"a": [1, 2, {"b": 3.5}], "c": "s"});
            json(&mut rng, &mut v);
            (toml(&mut rng, "x = 1\ny = [2, 3]\n"), v)
        };
        assert_eq!(run(9), run(9));
    }
}
