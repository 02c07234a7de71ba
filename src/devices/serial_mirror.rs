//! The host driver of the mirror controller: [`Mirror`] over a serial line
//! (or TCP, for an emulator elsewhere). Gaze degrees become DAC codes
//! through the rig's calibration; every request waits for its reply with
//! a timeout and is retried under the same sequence number, which the
//! controller answers without acting twice. A reply that does not come
//! after the retries is a [`DeviceError::Timeout`]: the device is down.
//!
//! The controller's replies are input like any other and pass
//! [`super::replies`]' checks before they are used.

use super::protocol::{Parsed, Parser, Refusal, Reply, Request};
use super::replies::{Ramp, check_info, fault};
use saccade_components::calibration::MirrorDac;
use saccade_components::{
    DeviceError, DeviceHealth, Gaze, Mirror, MirrorModel, MirrorMove, RigDuration, RigTime,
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
    /// How long HELLO goes on asking, whatever the attempts.
    pub hello_patience: Duration,
}

impl Default for LinkPolicy {
    fn default() -> Self {
        LinkPolicy {
            timeout: Duration::from_millis(50),
            attempts: 4,
            hello_patience: HELLO_PATIENCE,
        }
    }
}

/// How long HELLO waits for INFO in all by default, whatever the attempts: a
/// controller may still be starting, or (the emulator over TCP) letting go
/// of a silent client first.
pub const HELLO_PATIENCE: Duration = Duration::from_secs(3);

/// A session number for HELLO: different for every connection of every
/// process (the clock, the process and a count), never 0 (a version-1
/// host's). It does not touch the search's determinism: the controller
/// only compares it.
fn new_session() -> u32 {
    static COUNT: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let mut x = t ^ ((std::process::id() as u64) << 32) ^ ((n as u64) << 48);
    // splitmix64's finaliser spreads the bits.
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    ((x ^ (x >> 31)) as u32).max(1)
}

/// The mirror behind a controller.
pub struct SerialMirror {
    link: Box<dyn Link>,
    policy: LinkPolicy,
    dac: MirrorDac,
    model: MirrorModel,
    ramp: Ramp,
    seq: u8,
    parser: Parser,
    position: Gaze,
    /// The codes the mirror was last reported at.
    codes: [u16; 2],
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
            ramp: Ramp {
                step_codes: 1,
                step_us: 1,
                settle_us: 0,
                limits: [0; 4],
            },
            seq: 0,
            parser: Parser::default(),
            position: Gaze::ZERO,
            codes: [0; 2],
            health: DeviceHealth::default(),
            corrupt_replies: 0,
        };
        let session = new_session();
        let patience = m.policy.hello_patience;
        let info = m.request_within(Request::Hello { session }, patience)?;
        (m.ramp, m.model) = check_info(&info, session, &dac)?;
        match m.request(Request::Status)? {
            Reply::Status { codes, .. } => {
                m.codes = m.ramp.check_codes(codes, "STATUS")?;
                m.position = dac.gaze(codes);
            }
            other => return Err(fault(format!("STATUS answered with {other:?}"))),
        }
        Ok(m)
    }

    /// One request, its reply: retried on silence, a bad CRC or a stale
    /// sequence number.
    pub fn request(&mut self, req: Request) -> Result<Reply, DeviceError> {
        self.request_within(req, Duration::ZERO)
    }

    /// [`Self::request`], retried until the policy's attempts are spent
    /// and at least `patience` has passed.
    fn request_within(&mut self, req: Request, patience: Duration) -> Result<Reply, DeviceError> {
        self.seq = self.seq.wrapping_add(1);
        let bytes = req.encode(self.seq);
        let started = Instant::now();
        let mut sent = 0;
        while sent < self.policy.attempts.max(1) || started.elapsed() < patience {
            sent += 1;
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
            Reply::Moved {
                codes: moved,
                duration_us,
            } => {
                self.ramp
                    .check_moved(self.codes, codes, moved, duration_us)?;
                self.codes = moved;
                let to = self.dac.gaze(moved);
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
