//! The mirror controller, emulated: the state machine a firmware runs,
//! behind the protocol of [`super::protocol`], with the ramp timing model
//! of DESIGN §2 in DAC codes. `saccade emulate mirror` serves it over a
//! pseudo-terminal or TCP so that the whole rig can run without hardware;
//! its fault switches let tests lose, corrupt or stop replies.

use super::protocol::{Parsed, Parser, Refusal, Reply, Request, VERSION};
use saccade_components::MirrorModel;
use saccade_components::calibration::MirrorDac;

/// What the controller is set up with: its DAC, ramp and limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControllerConfig {
    pub dac_bits: u8,
    pub step_codes: u16,
    pub step_us: u16,
    pub settle_us: u16,
    /// `[h_min, h_max, v_min, v_max]`, codes.
    pub limits: [u16; 4],
    /// Codes at power-up.
    pub home: [u16; 2],
}

impl ControllerConfig {
    /// The controller of a rig whose mirror follows `model` through `dac`.
    pub fn for_rig(model: &MirrorModel, dac: &MirrorDac) -> Result<ControllerConfig, String> {
        let lim = model.limits;
        let code = |axis: &saccade_components::calibration::DacAxis, deg: f64, name: &str| {
            axis.code(deg).ok_or_else(|| {
                format!("the mirror's {name} limit {deg}° lies outside the DAC's span")
            })
        };
        let (h0, h1) = (code(&dac.h, lim.h[0], "h")?, code(&dac.h, lim.h[1], "h")?);
        let (v0, v1) = (code(&dac.v, lim.v[0], "v")?, code(&dac.v, lim.v[1], "v")?);
        let step = (model.step_deg / dac.h.resolution_deg()).round();
        if !(1.0..=u16::MAX as f64).contains(&step) {
            return Err(format!(
                "a ramp step of {}° is {step} DAC codes; it must be 1 to 65535",
                model.step_deg
            ));
        }
        Ok(ControllerConfig {
            dac_bits: dac.h.bits as u8,
            step_codes: step as u16,
            step_us: (model.step_ms * 1e3).round() as u16,
            settle_us: (model.settle_ms * 1e3).round() as u16,
            limits: [h0.min(h1), h0.max(h1), v0.min(v1), v0.max(v1)],
            home: [dac.h.code(0.0).unwrap_or(h0), dac.v.code(0.0).unwrap_or(v0)],
        })
    }

    /// Time from a move request to a still mirror:
    /// `step_us · max(1, ceil(d / step_codes)) + settle_us`, with `d` the
    /// Chebyshev distance in codes.
    pub fn ramp_us(&self, from: [u16; 2], to: [u16; 2]) -> u32 {
        let d = from[0].abs_diff(to[0]).max(from[1].abs_diff(to[1])) as u32;
        let steps = d.div_ceil(self.step_codes as u32).max(1);
        self.step_us as u32 * steps + self.settle_us as u32
    }
}

/// Ways to make the emulated controller misbehave, counted in replies.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ControllerFaults {
    /// Every Nth reply is lost (the request is still carried out).
    pub drop_every: Option<u64>,
    /// Every Nth reply goes out with a broken CRC.
    pub corrupt_every: Option<u64>,
    /// After N replies the controller answers nothing more.
    pub silent_after: Option<u64>,
    /// The Nth move latches an axis fault (and is refused).
    pub fault_at_move: Option<u32>,
}

/// What the controller's trigger output is wired to: called with the
/// pulse's delay after the mirror is still, in µs.
pub struct TriggerOutput(pub Box<dyn FnMut(u32) + Send>);

impl std::fmt::Debug for TriggerOutput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("TriggerOutput")
    }
}

/// The controller's state.
#[derive(Debug)]
pub struct Controller {
    pub config: ControllerConfig,
    pub faults: ControllerFaults,
    codes: [u16; 2],
    moves: u32,
    triggers: u32,
    crc_errors: u16,
    fault: bool,
    replies: u64,
    /// The session the last HELLO opened.
    session: Option<u32>,
    /// The last request's `seq` and the reply it got.
    last: Option<(u8, Reply)>,
    parser: Parser,
    /// Nothing is wired to the output unless a test or bench wires it.
    pub trigger_output: Option<TriggerOutput>,
}

impl Controller {
    pub fn new(config: ControllerConfig, faults: ControllerFaults) -> Controller {
        Controller {
            codes: config.home,
            config,
            faults,
            moves: 0,
            triggers: 0,
            crc_errors: 0,
            fault: false,
            replies: 0,
            session: None,
            last: None,
            parser: Parser::default(),
            trigger_output: None,
        }
    }

    pub fn codes(&self) -> [u16; 2] {
        self.codes
    }

    pub fn moves(&self) -> u32 {
        self.moves
    }

    /// Trigger pulses since power-up.
    pub fn triggers(&self) -> u32 {
        self.triggers
    }

    /// Takes bytes off the wire; returns the bytes to send back.
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.parser.push(bytes);
        let mut out = Vec::new();
        while let Some(parsed) = self.parser.next_frame() {
            let f = match parsed {
                Parsed::Corrupt => {
                    self.crc_errors = self.crc_errors.saturating_add(1);
                    continue;
                }
                Parsed::Frame(f) => f,
            };
            let request = Request::decode(f.kind, &f.payload);
            // A repeated seq is a retry: the last reply again, nothing done.
            // A HELLO of another session is never a retry: a new host starts
            // its seq again, and must not get the last session's reply.
            let retry = self.last.is_some_and(|(seq, _)| seq == f.seq)
                && match request {
                    Ok(Request::Hello { session }) => self.session == Some(session),
                    _ => true,
                };
            let reply = match self.last {
                Some((_, r)) if retry => r,
                _ => {
                    let r = match request {
                        Ok(req) => self.handle(req),
                        Err(refusal) => Reply::Refused(refusal),
                    };
                    self.last = Some((f.seq, r));
                    r
                }
            };
            out.extend(self.send(f.seq, reply));
        }
        out
    }

    /// The reply's bytes as the fault switches let them out.
    fn send(&mut self, seq: u8, reply: Reply) -> Vec<u8> {
        self.replies += 1;
        let n = self.replies;
        if self.faults.silent_after.is_some_and(|k| n > k) {
            return Vec::new();
        }
        if self
            .faults
            .drop_every
            .is_some_and(|k| k > 0 && n.is_multiple_of(k))
        {
            return Vec::new();
        }
        let mut bytes = reply.encode(seq);
        if self
            .faults
            .corrupt_every
            .is_some_and(|k| k > 0 && n.is_multiple_of(k))
        {
            let last = bytes.len() - 1;
            bytes[last] ^= 0x5A;
        }
        bytes
    }

    fn handle(&mut self, req: Request) -> Reply {
        let c = self.config;
        match req {
            Request::Hello { session } => {
                self.session = Some(session);
                Reply::Info {
                    version: VERSION,
                    dac_bits: c.dac_bits,
                    step_codes: c.step_codes,
                    step_us: c.step_us,
                    settle_us: c.settle_us,
                    limits: c.limits,
                    session,
                }
            }
            Request::Move { codes } => {
                if self.fault {
                    return Reply::Refused(Refusal::Faulted);
                }
                let inside = (c.limits[0]..=c.limits[1]).contains(&codes[0])
                    && (c.limits[2]..=c.limits[3]).contains(&codes[1]);
                if !inside {
                    return Reply::Refused(Refusal::OutOfRange);
                }
                self.moves += 1;
                if self.faults.fault_at_move == Some(self.moves) {
                    self.fault = true;
                    return Reply::Refused(Refusal::Faulted);
                }
                let duration_us = c.ramp_us(self.codes, codes);
                self.codes = codes;
                Reply::Moved { codes, duration_us }
            }
            Request::Trigger { delay_us } => {
                if let Some(out) = &mut self.trigger_output {
                    (out.0)(delay_us);
                }
                self.triggers += 1;
                Reply::Triggered {
                    count: self.triggers,
                }
            }
            Request::Status => Reply::Status {
                codes: self.codes,
                moving: false,
                fault: self.fault,
                moves: self.moves,
                crc_errors: self.crc_errors,
            },
            Request::ClearFault => {
                self.fault = false;
                Reply::Ok
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::devices::protocol::{Parsed, Parser};

    fn paper() -> ControllerConfig {
        ControllerConfig::for_rig(&MirrorModel::default(), &MirrorDac::default()).unwrap()
    }

    fn reply(bytes: &[u8]) -> Option<Reply> {
        let mut p = Parser::default();
        p.push(bytes);
        match p.next_frame()? {
            Parsed::Frame(f) => Reply::decode(f.kind, &f.payload),
            Parsed::Corrupt => None,
        }
    }

    #[test]
    fn the_papers_rig_ramps_164_codes_every_quarter_millisecond() {
        let c = paper();
        // 0.4° / (40° / 16383) = 163.83 → 164 codes; limits ±20° both ways.
        assert_eq!((c.step_codes, c.step_us, c.settle_us), (164, 250, 0));
        assert_eq!(c.limits, [0, 16383, 0, 16383]);
        // 10° = 4096 codes: ceil(4096 / 164) = 25 steps = 6.25 ms.
        assert_eq!(c.ramp_us([8192, 8192], [12288, 8192]), 6250);
        assert_eq!(
            c.ramp_us([8192, 8192], [8192, 8192]),
            250,
            "one step at least"
        );
    }

    #[test]
    fn a_move_is_acknowledged_with_its_ramp_time_and_a_retry_is_not_moved_twice() {
        let mut c = Controller::new(paper(), ControllerFaults::default());
        let req = Request::Move {
            codes: [12288, 8192],
        }
        .encode(1);
        let first = reply(&c.feed(&req));
        assert_eq!(
            first,
            Some(Reply::Moved {
                codes: [12288, 8192],
                duration_us: 6250
            })
        );
        assert_eq!(reply(&c.feed(&req)), first, "the same reply to a retry");
        assert_eq!(c.moves(), 1);
        let out = Request::Move { codes: [20000, 0] }.encode(2);
        assert_eq!(
            reply(&c.feed(&out)),
            Some(Reply::Refused(Refusal::OutOfRange))
        );
    }

    #[test]
    fn a_new_session_is_never_answered_with_the_last_sessions_reply() {
        let mut c = Controller::new(paper(), ControllerFaults::default());
        // A session of 255 moves ends with seq 1 (seq counts 1, 2, …, 255,
        // 0, 1 from its HELLO at 1), its last reply a MOVED.
        let mut seq = 1u8;
        reply(&c.feed(&Request::Hello { session: 7 }.encode(seq)));
        for i in 0..256u32 {
            seq = seq.wrapping_add(1);
            let codes = [8192 + (i % 2) as u16 * 100, 8192];
            let r = reply(&c.feed(&Request::Move { codes }.encode(seq)));
            assert!(matches!(r, Some(Reply::Moved { .. })), "move {i}: {r:?}");
        }
        assert_eq!(seq, 1);
        assert_eq!(c.moves(), 256, "seq wrapped without a false retry");
        // The next host opens another session at seq 1: INFO, not MOVED.
        let r = reply(&c.feed(&Request::Hello { session: 8 }.encode(1)));
        assert!(matches!(r, Some(Reply::Info { session: 8, .. })), "{r:?}");
        // Its HELLO retried is a retry: the same INFO, nothing new.
        let again = reply(&c.feed(&Request::Hello { session: 8 }.encode(1)));
        assert_eq!(again, r);
    }

    #[test]
    fn fault_switches_lose_corrupt_and_silence_replies() {
        let faults = ControllerFaults {
            drop_every: Some(3),
            corrupt_every: Some(2),
            silent_after: Some(5),
            fault_at_move: None,
        };
        let mut c = Controller::new(paper(), faults);
        let got: Vec<Option<Reply>> = (0..7u8)
            .map(|s| reply(&c.feed(&Request::Status.encode(s))))
            .collect();
        let ok: Vec<bool> = got.iter().map(Option::is_some).collect();
        // Replies 1..7: 2 and 4 corrupt, 3 lost, 6 and 7 silent.
        assert_eq!(ok, [true, false, false, false, true, false, false]);
    }

    #[test]
    fn a_latched_fault_refuses_moves_until_cleared() {
        let faults = ControllerFaults {
            fault_at_move: Some(1),
            ..Default::default()
        };
        let mut c = Controller::new(paper(), faults);
        let mv = |seq| {
            Request::Move {
                codes: [9000, 9000],
            }
            .encode(seq)
        };
        assert_eq!(
            reply(&c.feed(&mv(1))),
            Some(Reply::Refused(Refusal::Faulted))
        );
        assert_eq!(
            reply(&c.feed(&mv(2))),
            Some(Reply::Refused(Refusal::Faulted))
        );
        assert_eq!(
            reply(&c.feed(&Request::ClearFault.encode(3))),
            Some(Reply::Ok)
        );
        assert!(matches!(reply(&c.feed(&mv(4))), Some(Reply::Moved { .. })));
    }
}
