//! `saccade emulate mirror`: the emulated controller served over a
//! pseudo-terminal (a serial port to every program that opens it) or a
//! TCP socket, until SIGINT or SIGTERM.
//!
//! Over TCP it serves one client at a time, as a serial line would; a
//! client that sends nothing for the idle timeout is let go, so one that
//! connects and stalls cannot lock out the next.

use super::controller::Controller;
use std::io::{self, Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

const POLL: Duration = Duration::from_millis(100);

/// Feeds what `link` reads to the controller and writes its replies back,
/// until `stop` is set, the link closes, or (with `idle`) nothing has come
/// for that long. The link's reads must time out (they are polled).
pub fn serve_link(
    controller: &mut Controller,
    link: &mut (impl Read + Write + ?Sized),
    stop: &AtomicBool,
    idle: Option<Duration>,
) -> io::Result<()> {
    let mut buf = [0u8; 256];
    let mut heard = std::time::Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if idle.is_some_and(|d| heard.elapsed() >= d) {
            return Ok(());
        }
        match link.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => {
                heard = std::time::Instant::now();
                let out = controller.feed(&buf[..n]);
                if !out.is_empty() {
                    link.write_all(&out)?;
                    link.flush()?;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::WouldBlock
                        | io::ErrorKind::Interrupted
                ) => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

/// A pseudo-terminal pair: the controller on the master end; the slave
/// end's path is what clients open. `ready` gets that path.
pub fn serve_pty(
    controller: &mut Controller,
    stop: &AtomicBool,
    ready: impl FnOnce(&str),
) -> Result<(), String> {
    use serialport::SerialPort;
    let (mut master, slave) =
        serialport::TTYPort::pair().map_err(|e| format!("cannot create a pseudo-terminal: {e}"))?;
    let path = slave.name().ok_or("the pseudo-terminal has no path")?;
    // Closed, so a client can open the port exclusively; until one does,
    // the master reads a hang-up (EIO), which the loop below waits out.
    drop(slave);
    master
        .set_timeout(POLL)
        .map_err(|e| format!("cannot set the pseudo-terminal's timeout: {e}"))?;
    ready(&path);
    loop {
        match serve_link(controller, &mut master, stop, None) {
            Ok(()) if stop.load(Ordering::Relaxed) => return Ok(()),
            // No client on the slave end reads as EOF, a hang-up (serialport
            // reports it as a broken pipe) or EIO: wait for the next one.
            Ok(()) => std::thread::sleep(POLL),
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe || e.raw_os_error() == Some(5) => {
                std::thread::sleep(POLL / 10)
            }
            Err(e) => return Err(format!("pseudo-terminal {path}: {e}")),
        }
    }
}

/// How long a TCP client may stay silent before the emulator lets it go:
/// less than a host's HELLO waits ([`super::serial_mirror::HELLO_PATIENCE`]).
pub const IDLE_TIMEOUT: Duration = Duration::from_secs(2);

/// Listens on `addr` and serves one client at a time, each until it
/// closes or is silent for `idle`; `ready` gets the address bound (with
/// the port chosen when `addr` asks for port 0). Binding an address other
/// than loopback warns on stderr: anyone who can reach it can move the
/// mirror.
pub fn serve_tcp(
    controller: &mut Controller,
    addr: &str,
    idle: Duration,
    stop: &AtomicBool,
    ready: impl FnOnce(&str),
) -> Result<(), String> {
    let listener =
        std::net::TcpListener::bind(addr).map_err(|e| format!("cannot listen on {addr}: {e}"))?;
    if let Ok(a) = listener.local_addr()
        && !a.ip().is_loopback()
    {
        eprintln!(
            "warning: the mirror emulator listens on {a}, which is not a loopback address: \
             anyone who can reach it can move the mirror"
        );
    }
    listener
        .set_nonblocking(true)
        .map_err(|e| format!("{addr}: {e}"))?;
    let bound = listener
        .local_addr()
        .map_err(|e| format!("{addr}: {e}"))?
        .to_string();
    ready(&bound);
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((mut stream, _)) => {
                stream
                    .set_nonblocking(false)
                    .and_then(|_| stream.set_read_timeout(Some(POLL)))
                    .and_then(|_| stream.set_nodelay(true))
                    .map_err(|e| format!("{bound}: {e}"))?;
                // A client that drops its connection is not the emulator's error.
                let _ = serve_link(controller, &mut stream, stop, Some(idle));
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => std::thread::sleep(POLL / 10),
            Err(e) => return Err(format!("{bound}: {e}")),
        }
    }
    Ok(())
}

/// The emulated controller on the master end of a pseudo-terminal pair,
/// on a thread of its own: the whole serial stack in one process, for
/// tests and benches. The driver opens the slave end.
pub struct PtyEmulator {
    stop: Arc<AtomicBool>,
    server: Option<std::thread::JoinHandle<Controller>>,
}

impl PtyEmulator {
    /// Starts `controller`; returns it running and the slave end.
    pub fn start(mut controller: Controller) -> Result<(PtyEmulator, serialport::TTYPort), String> {
        use serialport::SerialPort;
        let (mut master, slave) = serialport::TTYPort::pair()
            .map_err(|e| format!("cannot create a pseudo-terminal: {e}"))?;
        master
            .set_timeout(Duration::from_millis(20))
            .map_err(|e| format!("cannot set the pseudo-terminal's timeout: {e}"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let server = std::thread::spawn(move || {
            let _ = serve_link(&mut controller, &mut master, &flag, None);
            // The master is dropped only here, after the driver is done.
            controller
        });
        Ok((
            PtyEmulator {
                stop,
                server: Some(server),
            },
            slave,
        ))
    }

    /// Stops serving and hands the controller back, to look at its state.
    pub fn finish(mut self) -> Controller {
        self.stop.store(true, Ordering::Relaxed);
        let server = self.server.take().expect("finished once");
        server.join().expect("the emulator thread does not panic")
    }
}

impl Drop for PtyEmulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(s) = self.server.take() {
            let _ = s.join();
        }
    }
}
