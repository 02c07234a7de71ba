//! The host driver of the mirror controller: [`Mirror`] over a serial line
//! (or TCP, for an emulator elsewhere). Gaze degrees become DAC codes
//! through the rig's calibration; every request waits for its reply with
//! a timeout and is retried under the same sequence number, which the
//! controller answers without acting twice. A reply that does not come
//! after the retries is a [`DeviceError::Timeout`]: the device is down.

use super::protocol::{Parsed, Parser, Refusal, Reply, Request, VERSION};
use saccade_components::calibration::MirrorDac;
use saccade_components::{
    DeviceError, DeviceHealth, FieldOfRegard, Gaze, Mirror, MirrorModel, MirrorMove, RigDuration,
    RigTime,
};
use std::io::{self, Read, Write};
use std::time::{Duration, Instant};

/// A byte link to the controller.
pub trait Link: Read + Write + Send + Sync {
    /// How long a read may wait for the first byte.
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()>;
}

impl Link for std::net::TcpStream {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        std::net::TcpStream::set_read_timeout(self, Some(timeout))
    }
}

impl Link for serialport::TTYPort {
    fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        serialport::SerialPort::set_timeout(self, timeout).map_err(io::Error::other)
    }
}

/// Where the controller is: `serial:PATH[@BAUD]` or `tcp:HOST:PORT`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MirrorPort {
    Serial { path: String, baud: u32 },
    Tcp(String),
}

impl MirrorPort {
    pub fn parse(s: &str) -> Result<MirrorPort, String> {
        if let Some(rest) = s.strip_prefix("serial:") {
            let (path, baud) = match rest.rsplit_once('@') {
                Some((p, b)) => (
                    p,
                    b.parse()
                        .map_err(|_| format!("mirror port {s:?}: baud {b:?} is not a number"))?,
                ),
                None => (rest, 921_600),
            };
            if path.is_empty() {
                return Err(format!("mirror port {s:?} names no device"));
            }
            return Ok(MirrorPort::Serial {
                path: path.into(),
                baud,
            });
        }
        if let Some(addr) = s.strip_prefix("tcp:") {
            if !addr.contains(':') {
                return Err(format!("mirror port {s:?}: expected tcp:HOST:PORT"));
            }
            return Ok(MirrorPort::Tcp(addr.into()));
        }
        Err(format!(
            "mirror port {s:?}: expected serial:/dev/ttyUSB0[@921600] or tcp:HOST:PORT \
             (`saccade devices` lists the serial ports)"
        ))
    }

    /// Opens the link.
    pub fn open(&self) -> Result<Box<dyn Link>, String> {
        match self {
            MirrorPort::Serial { path, baud } => {
                let port = serialport::new(path, *baud)
                    .timeout(Duration::from_millis(50))
                    .open_native()
                    .map_err(|e| {
                        format!(
                            "cannot open the mirror's serial port {path}: {e} \
                             (`saccade devices` lists the serial ports)"
                        )
                    })?;
                Ok(Box::new(port))
            }
            MirrorPort::Tcp(addr) => {
                let s = std::net::TcpStream::connect(addr)
                    .map_err(|e| format!("cannot reach the mirror controller at {addr}: {e}"))?;
                s.set_nodelay(true).map_err(|e| e.to_string())?;
                Ok(Box::new(s))
            }
        }
    }
}

/// How patient the driver is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkPolicy {
    /// Wait for one reply.
    pub timeout: Duration,
    /// Sends of one request, the first included.
    pub attempts: u32,
}

impl Default for LinkPolicy {
    fn default() -> Self {
        LinkPolicy {
            timeout: Duration::from_millis(50),
            attempts: 4,
        }
    }
}

/// The mirror behind a controller.
pub struct SerialMirror {
    link: Box<dyn Link>,
    policy: LinkPolicy,
    dac: MirrorDac,
    model: MirrorModel,
    seq: u8,
    parser: Parser,
    position: Gaze,
    health: DeviceHealth,
    /// Replies dropped for a bad CRC.
    pub corrupt_replies: u64,
}

impl SerialMirror {
    /// Says HELLO and takes the ramp and limits the controller reports.
    pub fn connect(
        link: Box<dyn Link>,
        dac: MirrorDac,
        policy: LinkPolicy,
    ) -> Result<SerialMirror, DeviceError> {
        let mut m = SerialMirror {
            link,
            policy,
            dac,
            model: MirrorModel::default(),
            seq: 0,
            parser: Parser::default(),
            position: Gaze::ZERO,
            health: DeviceHealth::default(),
            corrupt_replies: 0,
        };
        match m.request(Request::Hello)? {
            Reply::Info {
                version,
                dac_bits,
                step_codes,
                step_us,
                settle_us,
                limits,
            } => {
                if version != VERSION || dac_bits as u32 != dac.h.bits {
                    return Err(fault(format!(
                        "the controller speaks protocol {version} with a {dac_bits}-bit DAC; \
                         this driver speaks {VERSION} and the rig file says {} bits",
                        dac.h.bits
                    )));
                }
                let h = [dac.h.degrees(limits[0]), dac.h.degrees(limits[1])];
                let v = [dac.v.degrees(limits[2]), dac.v.degrees(limits[3])];
                m.model = MirrorModel {
                    step_deg: step_codes as f64 * dac.h.resolution_deg().abs(),
                    step_ms: step_us as f64 * 1e-3,
                    settle_ms: settle_us as f64 * 1e-3,
                    limits: FieldOfRegard {
                        h: [h[0].min(h[1]), h[0].max(h[1])],
                        v: [v[0].min(v[1]), v[0].max(v[1])],
                    },
                };
            }
            other => return Err(fault(format!("HELLO answered with {other:?}"))),
        }
        if let Reply::Status { codes, .. } = m.request(Request::Status)? {
            m.position = dac.gaze(codes);
        }
        Ok(m)
    }

    /// One request, its reply: retried on silence, a bad CRC or a stale
    /// sequence number.
    pub fn request(&mut self, req: Request) -> Result<Reply, DeviceError> {
        self.seq = self.seq.wrapping_add(1);
        let bytes = req.encode(self.seq);
        let started = Instant::now();
        for _ in 0..self.policy.attempts.max(1) {
            self.link
                .write_all(&bytes)
                .and_then(|_| self.link.flush())
                .map_err(|e| fault(format!("cannot write to the controller: {e}")))?;
            match self.await_reply()? {
                Some(r) => return Ok(r),
                None => self.health.timeouts += 1,
            }
        }
        Err(DeviceError::Timeout {
            device: "mirror",
            waited: RigDuration(started.elapsed().as_nanos() as u64),
        })
    }

    /// The reply to the current seq, or `None` when none came in time.
    fn await_reply(&mut self) -> Result<Option<Reply>, DeviceError> {
        let deadline = Instant::now() + self.policy.timeout;
        let mut buf = [0u8; 64];
        loop {
            while let Some(p) = self.parser.next_frame() {
                match p {
                    Parsed::Corrupt => {
                        self.corrupt_replies += 1;
                        self.health.faults += 1;
                        // Ask again at once rather than wait out the timeout.
                        return Ok(None);
                    }
                    Parsed::Frame(f) if f.seq == self.seq => {
                        return Reply::decode(f.kind, &f.payload)
                            .map(Some)
                            .ok_or_else(|| fault(format!("unknown reply type {:#04x}", f.kind)));
                    }
                    Parsed::Frame(_) => {} // a late reply to an earlier attempt
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            self.link
                .set_read_timeout(left)
                .map_err(|e| fault(format!("cannot set the link's timeout: {e}")))?;
            match self.link.read(&mut buf) {
                Ok(0) => return Err(fault("the controller closed the link".into())),
                Ok(n) => self.parser.push(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                    ) =>
                {
                    return Ok(None);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(fault(format!("cannot read from the controller: {e}"))),
            }
        }
    }

    /// Pulses the camera trigger `delay_us` after the mirror is still.
    pub fn trigger(&mut self, delay_us: u32) -> Result<u32, DeviceError> {
        match self.request(Request::Trigger { delay_us })? {
            Reply::Triggered { count } => Ok(count),
            other => Err(fault(format!("TRIGGER answered with {other:?}"))),
        }
    }

    /// The controller's STATUS reply.
    pub fn status(&mut self) -> Result<Reply, DeviceError> {
        self.request(Request::Status)
    }

    fn refused(&self, target: Gaze, at: RigTime, why: Refusal) -> DeviceError {
        match why {
            Refusal::OutOfRange => DeviceError::OutOfLimits {
                target,
                lim_h: self.model.limits.h,
                lim_v: self.model.limits.v,
            },
            other => DeviceError::MirrorFault {
                at,
                reason: format!("the controller refused the move: {other:?}"),
            },
        }
    }
}

/// A link or protocol failure: the controller cannot be relied on.
fn fault(reason: String) -> DeviceError {
    DeviceError::Disconnected {
        device: "mirror",
        reason,
    }
}

impl Mirror for SerialMirror {
    fn model(&self) -> &MirrorModel {
        &self.model
    }

    fn position(&self) -> Gaze {
        self.position
    }

    /// Refuses targets outside the limits without asking; a latched fault
    /// is cleared and the move tried once more.
    fn move_to(&mut self, target: Gaze, start: RigTime) -> Result<MirrorMove, DeviceError> {
        self.health.commands += 1;
        self.model.check_limits(target)?;
        let codes = self.dac.codes(target).ok_or(DeviceError::OutOfLimits {
            target,
            lim_h: self.model.limits.h,
            lim_v: self.model.limits.v,
        })?;
        let mut reply = self.request(Request::Move { codes })?;
        if reply == Reply::Refused(Refusal::Faulted) {
            self.health.faults += 1;
            self.request(Request::ClearFault)?;
            reply = self.request(Request::Move { codes })?;
        }
        match reply {
            Reply::Moved { codes, duration_us } => {
                let to = self.dac.gaze(codes);
                let mv = MirrorMove {
                    from: self.position,
                    to,
                    start,
                    settled: start + RigDuration(duration_us as u64 * 1000),
                };
                self.position = to;
                Ok(mv)
            }
            Reply::Refused(why) => {
                if why != Refusal::OutOfRange {
                    self.health.faults += 1;
                }
                Err(self.refused(target, start, why))
            }
            other => Err(fault(format!("MOVE answered with {other:?}"))),
        }
    }

    fn health(&self) -> DeviceHealth {
        self.health
    }

    /// TRIGGER, acknowledged with the controller's pulse count.
    fn pulse_trigger(&mut self, after_settle: RigDuration) -> Result<(), DeviceError> {
        let delay_us = u32::try_from(after_settle.0 / 1000).unwrap_or(u32::MAX);
        self.trigger(delay_us)?;
        self.health.triggers += 1;
        Ok(())
    }
}
