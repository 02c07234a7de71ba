//! The mirror controller's serial protocol, version 2 (documented for
//! firmware authors in `docs/mirror-protocol.md`).
//!
//! Every message is one frame:
//!
//! ```text
//! 0xA5 0x5A | len u8 | seq u8 | type u8 | payload (len bytes) | crc u16 LE
//! ```
//!
//! The CRC is CRC-16/CCITT-FALSE over `len`, `seq`, `type` and the payload.
//! Integers are little-endian. A reply carries its request's `seq`; a
//! request that repeats the last `seq` gets the last reply again without
//! being acted on, so the host can retry a lost reply safely. Version 2
//! adds a session: HELLO carries a number the host draws for each
//! connection and INFO echoes it, so a new host session is never taken
//! for a retry of the last one (every session starts its `seq` at 1).

/// The two bytes that open a frame.
pub const SYNC: [u8; 2] = [0xA5, 0x5A];
/// The protocol version INFO reports.
pub const VERSION: u8 = 2;
/// Longest payload of any message.
pub const MAX_PAYLOAD: usize = 32;

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no
/// reflection, no final XOR. The check value of "123456789" is 0x29B1.
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc = 0xFFFFu16;
    for &b in bytes {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// What the host asks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Who are you: answered by [`Reply::Info`]. `session` names the host
    /// session that starts here (0 from a version-1 host, whose HELLO has
    /// no payload).
    Hello { session: u32 },
    /// Ramp to DAC codes `[h, v]`: answered by [`Reply::Moved`].
    Move { codes: [u16; 2] },
    /// Pulse the camera trigger line `delay_us` after the mirror is still:
    /// answered by [`Reply::Triggered`].
    Trigger { delay_us: u32 },
    /// Answered by [`Reply::Status`].
    Status,
    /// Clear a latched fault: answered by [`Reply::Ok`].
    ClearFault,
}

/// Why the controller refused a request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// A code above the DAC's top code or outside the configured limits.
    OutOfRange,
    /// A type this controller does not know, or a payload of the wrong size.
    BadRequest,
    /// An axis fault is latched; clear it first.
    Faulted,
    Other(u8),
}

impl Refusal {
    pub fn code(self) -> u8 {
        match self {
            Refusal::OutOfRange => 1,
            Refusal::BadRequest => 2,
            Refusal::Faulted => 3,
            Refusal::Other(c) => c,
        }
    }

    pub fn from_code(c: u8) -> Refusal {
        match c {
            1 => Refusal::OutOfRange,
            2 => Refusal::BadRequest,
            3 => Refusal::Faulted,
            c => Refusal::Other(c),
        }
    }
}

/// What the controller answers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reply {
    Info {
        version: u8,
        dac_bits: u8,
        /// The ramp: `step_codes` per axis every `step_us`, then `settle_us`.
        step_codes: u16,
        step_us: u16,
        settle_us: u16,
        /// Allowed codes per axis, `[h_min, h_max, v_min, v_max]`.
        limits: [u16; 4],
        /// The HELLO's session, echoed.
        session: u32,
    },
    /// The move was started: the codes it goes to and the time from the
    /// request to a still mirror.
    Moved {
        codes: [u16; 2],
        duration_us: u32,
    },
    /// Trigger pulses sent since power-up.
    Triggered {
        count: u32,
    },
    Status {
        codes: [u16; 2],
        moving: bool,
        fault: bool,
        moves: u32,
        /// Frames dropped for a bad CRC since power-up.
        crc_errors: u16,
    },
    Ok,
    Refused(Refusal),
}

const T_HELLO: u8 = 0x01;
const T_MOVE: u8 = 0x02;
const T_TRIGGER: u8 = 0x03;
const T_STATUS: u8 = 0x04;
const T_CLEAR: u8 = 0x05;
const R_INFO: u8 = 0x81;
const R_MOVED: u8 = 0x82;
const R_TRIGGERED: u8 = 0x83;
const R_STATUS: u8 = 0x84;
const R_OK: u8 = 0x85;
const R_REFUSED: u8 = 0xFF;

/// One frame's bytes.
pub fn frame(seq: u8, kind: u8, payload: &[u8]) -> Vec<u8> {
    debug_assert!(payload.len() <= MAX_PAYLOAD);
    let mut out = Vec::with_capacity(payload.len() + 7);
    out.extend_from_slice(&SYNC);
    out.extend_from_slice(&[payload.len() as u8, seq, kind]);
    out.extend_from_slice(payload);
    let crc = crc16(&out[2..]);
    out.extend_from_slice(&crc.to_le_bytes());
    out
}

fn u16s(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

impl Request {
    pub fn encode(&self, seq: u8) -> Vec<u8> {
        match *self {
            Request::Hello { session } => frame(seq, T_HELLO, &session.to_le_bytes()),
            Request::Move { codes } => frame(seq, T_MOVE, &u16s(&codes)),
            Request::Trigger { delay_us } => frame(seq, T_TRIGGER, &delay_us.to_le_bytes()),
            Request::Status => frame(seq, T_STATUS, &[]),
            Request::ClearFault => frame(seq, T_CLEAR, &[]),
        }
    }

    /// The request a frame holds, or the refusal to send back.
    pub fn decode(kind: u8, p: &[u8]) -> Result<Request, Refusal> {
        match (kind, p.len()) {
            (T_HELLO, 0) => Ok(Request::Hello { session: 0 }),
            (T_HELLO, 4) => Ok(Request::Hello {
                session: le32(p, 0),
            }),
            (T_MOVE, 4) => Ok(Request::Move {
                codes: [le16(p, 0), le16(p, 2)],
            }),
            (T_TRIGGER, 4) => Ok(Request::Trigger {
                delay_us: le32(p, 0),
            }),
            (T_STATUS, 0) => Ok(Request::Status),
            (T_CLEAR, 0) => Ok(Request::ClearFault),
            _ => Err(Refusal::BadRequest),
        }
    }
}

fn le16(p: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([p[at], p[at + 1]])
}

fn le32(p: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

impl Reply {
    pub fn encode(&self, seq: u8) -> Vec<u8> {
        match *self {
            Reply::Info {
                version,
                dac_bits,
                step_codes,
                step_us,
                settle_us,
                limits,
                session,
            } => {
                let mut p = vec![version, dac_bits];
                p.extend(u16s(&[step_codes, step_us, settle_us]));
                p.extend(u16s(&limits));
                p.extend(session.to_le_bytes());
                frame(seq, R_INFO, &p)
            }
            Reply::Moved { codes, duration_us } => {
                let mut p = u16s(&codes);
                p.extend(duration_us.to_le_bytes());
                frame(seq, R_MOVED, &p)
            }
            Reply::Triggered { count } => frame(seq, R_TRIGGERED, &count.to_le_bytes()),
            Reply::Status {
                codes,
                moving,
                fault,
                moves,
                crc_errors,
            } => {
                let mut p = u16s(&codes);
                p.extend([moving as u8, fault as u8]);
                p.extend(moves.to_le_bytes());
                p.extend(crc_errors.to_le_bytes());
                frame(seq, R_STATUS, &p)
            }
            Reply::Ok => frame(seq, R_OK, &[]),
            Reply::Refused(r) => frame(seq, R_REFUSED, &[r.code()]),
        }
    }

    pub fn decode(kind: u8, p: &[u8]) -> Option<Reply> {
        Some(match (kind, p.len()) {
            // Version 1's INFO has no session: decoded so that the host can
            // say which version the controller speaks.
            (R_INFO, 16 | 20) => Reply::Info {
                version: p[0],
                dac_bits: p[1],
                step_codes: le16(p, 2),
                step_us: le16(p, 4),
                settle_us: le16(p, 6),
                limits: [le16(p, 8), le16(p, 10), le16(p, 12), le16(p, 14)],
                session: if p.len() == 20 { le32(p, 16) } else { 0 },
            },
            (R_MOVED, 8) => Reply::Moved {
                codes: [le16(p, 0), le16(p, 2)],
                duration_us: le32(p, 4),
            },
            (R_TRIGGERED, 4) => Reply::Triggered { count: le32(p, 0) },
            (R_STATUS, 12) => Reply::Status {
                codes: [le16(p, 0), le16(p, 2)],
                moving: p[4] != 0,
                fault: p[5] != 0,
                moves: le32(p, 6),
                crc_errors: le16(p, 10),
            },
            (R_OK, 0) => Reply::Ok,
            (R_REFUSED, 1) => Reply::Refused(Refusal::from_code(p[0])),
            _ => return None,
        })
    }
}

/// A complete frame off the wire.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawFrame {
    pub seq: u8,
    pub kind: u8,
    pub payload: Vec<u8>,
}

/// What the parser made of the bytes so far.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Parsed {
    Frame(RawFrame),
    /// A frame whose CRC did not match: dropped, the parser resynchronised.
    Corrupt,
}

/// Splits a byte stream into frames, resynchronising on the next sync
/// pair after noise or a corrupt frame.
#[derive(Debug, Default)]
pub struct Parser {
    buf: Vec<u8>,
}

impl Parser {
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next frame (or corruption) in the bytes pushed so far; `None`
    /// until a whole frame has arrived.
    pub fn next_frame(&mut self) -> Option<Parsed> {
        loop {
            let start = self.buf.windows(2).position(|w| w == SYNC);
            match start {
                None => {
                    // Keep a trailing 0xA5: it may open the next frame.
                    let keep = self.buf.last() == Some(&SYNC[0]);
                    self.buf.drain(..self.buf.len() - keep as usize);
                    return None;
                }
                Some(s) => {
                    self.buf.drain(..s);
                }
            }
            if self.buf.len() < 5 {
                return None;
            }
            let len = self.buf[2] as usize;
            if len > MAX_PAYLOAD {
                // Not a frame: skip this sync pair and look again.
                self.buf.drain(..2);
                continue;
            }
            let total = 5 + len + 2;
            if self.buf.len() < total {
                return None;
            }
            let crc = u16::from_le_bytes([self.buf[total - 2], self.buf[total - 1]]);
            if crc16(&self.buf[2..total - 2]) != crc {
                self.buf.drain(..2);
                return Some(Parsed::Corrupt);
            }
            let f = RawFrame {
                seq: self.buf[3],
                kind: self.buf[4],
                payload: self.buf[5..total - 2].to_vec(),
            };
            self.buf.drain(..total);
            return Some(Parsed::Frame(f));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc16_ccitt_false_has_its_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(b""), 0xFFFF);
    }

    #[test]
    fn a_move_frame_is_laid_out_byte_by_byte() {
        // MOVE to (8192, 12287), seq 7: len 4, codes LE, then the CRC.
        let f = Request::Move {
            codes: [8192, 12287],
        }
        .encode(7);
        assert_eq!(&f[..9], &[0xA5, 0x5A, 4, 7, 0x02, 0x00, 0x20, 0xFF, 0x2F]);
        let crc = crc16(&[4, 7, 0x02, 0x00, 0x20, 0xFF, 0x2F]);
        assert_eq!(&f[9..], &crc.to_le_bytes());
    }

    #[test]
    fn every_message_reads_back_as_itself() {
        let requests = [
            Request::Hello {
                session: 0xDEAD_BEEF,
            },
            Request::Move { codes: [1, 16383] },
            Request::Trigger { delay_us: 70_000 },
            Request::Status,
            Request::ClearFault,
        ];
        let replies = [
            Reply::Info {
                version: 1,
                dac_bits: 14,
                step_codes: 164,
                step_us: 250,
                settle_us: 0,
                limits: [0, 16383, 3, 16380],
                session: 0xDEAD_BEEF,
            },
            Reply::Moved {
                codes: [5, 6],
                duration_us: 6250,
            },
            Reply::Triggered { count: 9 },
            Reply::Status {
                codes: [7, 8],
                moving: true,
                fault: false,
                moves: 1234,
                crc_errors: 2,
            },
            Reply::Ok,
            Reply::Refused(Refusal::OutOfRange),
        ];
        let mut p = Parser::default();
        for (i, r) in requests.iter().enumerate() {
            p.push(&r.encode(i as u8));
            let Some(Parsed::Frame(f)) = p.next_frame() else {
                panic!("no frame for {r:?}")
            };
            assert_eq!(f.seq, i as u8);
            assert_eq!(Request::decode(f.kind, &f.payload), Ok(*r));
        }
        for r in replies {
            p.push(&r.encode(200));
            let Some(Parsed::Frame(f)) = p.next_frame() else {
                panic!("no frame for {r:?}")
            };
            assert_eq!(Reply::decode(f.kind, &f.payload), Some(r));
        }
        assert_eq!(p.next_frame(), None);
    }

    #[test]
    fn the_parser_skips_noise_and_drops_a_corrupt_frame() {
        let good = Request::Status.encode(3);
        let mut bad = Request::Hello { session: 1 }.encode(4);
        bad[5] ^= 0x10; // the CRC no longer matches
        let mut p = Parser::default();
        p.push(&[0x00, 0xA5, 0x13, 0x5A]);
        p.push(&bad);
        // Half a frame at first: nothing until the rest arrives.
        p.push(&good[..4]);
        assert_eq!(p.next_frame(), Some(Parsed::Corrupt));
        assert_eq!(p.next_frame(), None);
        p.push(&good[4..]);
        let Some(Parsed::Frame(f)) = p.next_frame() else {
            panic!("the good frame after the bad one")
        };
        assert_eq!((f.seq, f.kind), (3, T_STATUS));
    }

    #[test]
    fn a_version_1_hello_reads_as_session_0() {
        assert_eq!(
            Request::decode(T_HELLO, &[]),
            Ok(Request::Hello { session: 0 })
        );
        assert_eq!(Request::decode(T_HELLO, &[1, 2]), Err(Refusal::BadRequest));
        let v1_info = [
            1, 14, 164, 0, 250, 0, 0, 0, 0, 0, 0xFF, 0x3F, 0, 0, 0xFF, 0x3F,
        ];
        assert!(matches!(
            Reply::decode(R_INFO, &v1_info),
            Some(Reply::Info {
                version: 1,
                session: 0,
                ..
            })
        ));
    }

    #[test]
    fn unknown_types_and_wrong_sizes_are_refused() {
        assert_eq!(Request::decode(0x42, &[]), Err(Refusal::BadRequest));
        assert_eq!(Request::decode(T_MOVE, &[1, 2]), Err(Refusal::BadRequest));
        assert_eq!(Reply::decode(R_MOVED, &[0; 3]), None);
    }
}
