//! The live view (`saccade run --live`): a Foxglove WebSocket server that
//! serves a run's channels while it goes, so an operator watches a
//! headless rig in Foxglove (Open connection → Foxglove WebSocket) with
//! the layout made on a recording.
//!
//! Why a server of its own rather than the `foxglove` crate's: a slow or
//! absent viewer must never slow the rig, and what a viewer could not take
//! must be counted. Here the run's thread only offers each message to
//! every subscribed client's bounded queue ([`client`]); what does not fit
//! is dropped there and counted, and each client's own thread does the
//! writing. The run's decisions never see the server: a recording made
//! with viewers attached is the same, byte for byte, as one made without.
//!
//! And connections that never finish a handshake cannot lock the view: a
//! connection takes a viewer's place only once its handshake is done,
//! handshakes have a cap of their own and a wall-clock deadline, and one
//! address a limit, so slow or idle connections, however many, cannot keep
//! a viewer out (docs/live.md says what this does not stop).

mod client;
pub mod protocol;
#[cfg(test)]
mod server_tests;

use crate::timing::HostTimes;
use bevy_ecs::prelude::*;
pub use client::viewer_ops;
use client::{Client, Item};
pub use protocol::ChannelInfo;
use serde::Serialize;
use std::net::{SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Where `--live` serves when no address is named.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Viewers served at once unless `--live-viewers` says; more are refused
/// (and counted).
pub const MAX_CLIENTS: usize = 8;
/// The most `--live-viewers` may ask for (each viewer has a queue of up to
/// 64 MiB and a thread).
pub const MAX_VIEWERS_CAP: usize = 64;
/// Connections in their handshake at once, apart from the viewers' slots:
/// past this, the one that connected first is cut.
pub const MAX_HANDSHAKES: usize = 128;
/// Connections from one address at once, in their handshake or viewing.
pub const MAX_PER_ADDRESS: usize = 16;

/// Reads `--live-viewers`: a count from 1 to [`MAX_VIEWERS_CAP`].
pub fn parse_viewers(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=MAX_VIEWERS_CAP).contains(&n) => Ok(n),
        _ => Err(format!(
            "{}: give a number of viewers from 1 to {MAX_VIEWERS_CAP}",
            saccade_components::limits::echo(s)
        )),
    }
}

/// Reads `--live`'s address: `IP:PORT`, or a port alone (on loopback).
pub fn parse_addr(s: &str) -> Result<SocketAddr, String> {
    if let Ok(port) = s.parse::<u16>() {
        return Ok(SocketAddr::from(([127, 0, 0, 1], port)));
    }
    s.parse::<SocketAddr>().map_err(|_| {
        format!(
            "--live {s:?} is not an address; give IP:PORT, e.g. {DEFAULT_ADDR} \
             (or 0.0.0.0:8765 to serve the network)"
        )
    })
}

/// What the live view did over a run (the summary's `live` line and
/// `--json`'s `live`).
#[derive(Serialize, Clone, Debug, Default, PartialEq)]
pub struct LiveStats {
    /// Where it served.
    pub address: String,
    /// Viewers that connected (and completed the handshake).
    pub clients: u64,
    /// Connections refused: no viewer slot free, too many from one
    /// address or in their handshake, a handshake not done in time, or
    /// not a Foxglove WebSocket handshake.
    pub refused: u64,
    /// Messages handed to a viewer's socket.
    pub sent: u64,
    /// Messages a viewer subscribed to but could not take in time: its
    /// queue was full.
    pub dropped: u64,
}

/// Counters the run's thread and the clients' threads share.
#[derive(Default)]
struct Counts {
    clients: AtomicU64,
    refused: AtomicU64,
    sent: AtomicU64,
    dropped: AtomicU64,
}

struct Shared {
    stop: AtomicBool,
    clients: Mutex<Vec<Client>>,
    /// `serverInfo` and `advertise`, sent to each viewer as it connects.
    hello: [String; 2],
    counts: Counts,
    /// Viewers served at once.
    max_viewers: usize,
}

/// A running live-view server.
pub struct LiveServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    accept: Option<JoinHandle<()>>,
}

impl LiveServer {
    /// Binds `addr` and starts serving `channels` to `max_viewers` viewers
    /// at once; `metadata` goes into the `serverInfo` a viewer gets first.
    pub fn start(
        addr: SocketAddr,
        channels: &[ChannelInfo],
        metadata: &[(String, String)],
        max_viewers: usize,
    ) -> Result<LiveServer, String> {
        let listener = TcpListener::bind(addr).map_err(|e| {
            format!(
                "cannot serve the live view on {addr}: {e}; name a free port with --live IP:PORT"
            )
        })?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        listener
            .set_nonblocking(true)
            .map_err(|e| format!("the live view's socket: {e}"))?;
        let shared = Arc::new(Shared {
            stop: AtomicBool::new(false),
            clients: Mutex::new(Vec::new()),
            hello: [
                protocol::server_info("saccade", metadata),
                protocol::advertise(channels),
            ],
            counts: Counts::default(),
            max_viewers,
        });
        let accept = {
            let shared = shared.clone();
            std::thread::Builder::new()
                .name("live-accept".into())
                .spawn(move || accept_loop(listener, &shared))
                .map_err(|e| format!("cannot start the live view: {e}"))?
        };
        Ok(LiveServer {
            addr,
            shared,
            accept: Some(accept),
        })
    }

    /// The address it serves on (the port the system chose, if 0 was
    /// asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether any viewer is subscribed to `channel`: else its messages
    /// need not be made for the view.
    pub fn wants(&self, channel: u32) -> bool {
        let clients = self.shared.clients.lock().expect("live clients");
        clients.iter().any(|c| c.subscribed(channel))
    }

    /// Offers a message to every viewer subscribed to `channel`; never
    /// waits. What a full queue cannot take is counted as dropped.
    pub fn publish(&self, channel: u32, log_time_ns: u64, data: Arc<Vec<u8>>) {
        let clients = self.shared.clients.lock().expect("live clients");
        for c in clients.iter() {
            let dropped = c.offer_message(channel, log_time_ns, &data);
            self.shared
                .counts
                .dropped
                .fetch_add(dropped, Ordering::Relaxed);
        }
    }

    /// Tells every viewer the rig clock's time.
    pub fn time(&self, time_ns: u64) {
        let clients = self.shared.clients.lock().expect("live clients");
        for c in clients.iter().filter(|c| c.is_viewer()) {
            c.offer(Item::Time(time_ns));
        }
    }

    pub fn stats(&self) -> LiveStats {
        let c = &self.shared.counts;
        LiveStats {
            address: self.addr.to_string(),
            clients: c.clients.load(Ordering::Relaxed),
            refused: c.refused.load(Ordering::Relaxed),
            sent: c.sent.load(Ordering::Relaxed),
            dropped: c.dropped.load(Ordering::Relaxed),
        }
    }

    /// Closes every viewer's connection and stops serving; what was done.
    /// A viewer that will not take the close frame is cut off.
    pub fn stop(mut self) -> LiveStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Relaxed);
        if let Some(accept) = self.accept.take() {
            let _ = accept.join();
        }
        let clients = std::mem::take(&mut *self.shared.clients.lock().expect("live clients"));
        // Connections still in their handshake never look at `stop`: cut
        // them all first, so closing does not wait on each in turn.
        for c in clients.iter().filter(|c| c.in_handshake()) {
            c.cut();
        }
        for c in clients {
            c.close();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// Accepts connections until told to stop, lets go of those that left,
/// and cuts those whose handshake is overdue. A connection takes a viewer
/// slot only once its handshake is done ([`client::Admit`]), so
/// connections that never finish one (slow, idle or hostile) cannot lock
/// viewers out: they have a cap of their own, and the oldest goes first.
fn accept_loop(listener: TcpListener, shared: &Arc<Shared>) {
    while !shared.stop.load(Ordering::Relaxed) {
        tidy(shared);
        match listener.accept() {
            Ok((stream, peer)) => admit_connection(shared, stream, peer.ip()),
            Err(_) => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Lets go of the connections that closed and cuts those whose handshake
/// ran past its deadline.
fn tidy(shared: &Shared) {
    let now = std::time::Instant::now();
    let mut clients = shared.clients.lock().expect("live clients");
    let (gone, live): (Vec<_>, Vec<_>) = std::mem::take(&mut *clients)
        .into_iter()
        .partition(|c| c.is_closed());
    *clients = live;
    for c in clients.iter().filter(|c| c.handshake_overdue(now)) {
        c.cut();
    }
    drop(clients);
    for c in gone {
        c.close();
    }
}

/// Takes a new connection into its handshake, unless its address holds
/// [`MAX_PER_ADDRESS`] already; at [`MAX_HANDSHAKES`], the oldest
/// handshake is cut to make room.
fn admit_connection(shared: &Arc<Shared>, stream: std::net::TcpStream, peer: std::net::IpAddr) {
    let refuse = || shared.counts.refused.fetch_add(1, Ordering::Relaxed);
    let mut clients = shared.clients.lock().expect("live clients");
    let open = |c: &&Client| !c.is_closed();
    if clients
        .iter()
        .filter(open)
        .filter(|c| c.peer == peer)
        .count()
        >= MAX_PER_ADDRESS
    {
        refuse();
        return;
    }
    // Those cut already are on their way out: the cap counts the others.
    let handshakes: Vec<&Client> = clients
        .iter()
        .filter(|c| c.in_handshake() && !c.is_cut())
        .collect();
    if handshakes.len() >= MAX_HANDSHAKES
        && let Some(oldest) = handshakes.iter().min_by_key(|c| c.connected)
    {
        oldest.cut();
    }
    let admit: client::Admit = {
        let shared = shared.clone();
        Box::new(move |admitted| {
            let clients = shared.clients.lock().expect("live clients");
            let free = clients.iter().filter(|c| c.is_viewer()).count() < shared.max_viewers;
            if free {
                admitted.store(true, Ordering::Relaxed);
            }
            free
        })
    };
    let counts = shared.clone();
    let served = Client::serve(stream, peer, shared.hello.clone(), admit, move |event| {
        let c = &counts.counts;
        match event {
            client::Event::Connected => c.clients.fetch_add(1, Ordering::Relaxed),
            client::Event::Refused => c.refused.fetch_add(1, Ordering::Relaxed),
            client::Event::Sent(n) => c.sent.fetch_add(n, Ordering::Relaxed),
        };
    });
    match served {
        Ok(c) => clients.push(c),
        Err(_) => {
            refuse();
        }
    }
}

/// Which search frames the live view gets (`--live-images`); the
/// recording keeps what `--record-images` says, whatever this is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LiveImages {
    /// None.
    None,
    /// Frames with a detection.
    Hits,
    /// One frame in N, in the order they were taken.
    Every(u32),
    /// Every frame.
    All,
}

impl LiveImages {
    /// Reads `none`, `hits`, `every:N` (N ≥ 1) or `all`.
    pub fn parse(s: &str) -> Result<LiveImages, String> {
        match s {
            "none" => Ok(LiveImages::None),
            "hits" => Ok(LiveImages::Hits),
            "all" => Ok(LiveImages::All),
            _ => s
                .strip_prefix("every:")
                .and_then(|n| n.parse::<u32>().ok())
                .filter(|n| *n >= 1)
                .map(LiveImages::Every)
                .ok_or_else(|| {
                    format!(
                        "unknown --live-images {s:?}; choose none, hits, every:N (N ≥ 1) or all"
                    )
                }),
        }
    }
}

/// The live view as a resource of the run's world: the server, which
/// search frames it gets, and where its time is booked.
#[derive(Resource)]
pub struct LiveView {
    pub server: LiveServer,
    pub images: LiveImages,
    /// Search frames seen so far (for `every:N`).
    pub frames: AtomicU64,
    pub times: Arc<HostTimes>,
}

impl LiveView {
    pub fn new(server: LiveServer, images: LiveImages) -> LiveView {
        LiveView {
            server,
            images,
            frames: AtomicU64::new(0),
            times: Arc::default(),
        }
    }

    /// Whether the view gets the next search frame (`hits`: whether it
    /// has a detection); counts it.
    pub fn takes_frame(&self, has_hits: bool) -> bool {
        let n = self.frames.fetch_add(1, Ordering::Relaxed);
        match self.images {
            LiveImages::None => false,
            LiveImages::Hits => has_hits,
            LiveImages::Every(k) => n.is_multiple_of(u64::from(k)),
            LiveImages::All => true,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_address_is_ip_and_port_or_a_port_on_loopback() {
        assert_eq!(
            parse_addr("127.0.0.1:9000").unwrap(),
            "127.0.0.1:9000".parse().unwrap()
        );
        assert_eq!(
            parse_addr("9001").unwrap(),
            "127.0.0.1:9001".parse().unwrap()
        );
        assert_eq!(
            parse_addr("[::1]:9002").unwrap(),
            "[::1]:9002".parse().unwrap()
        );
        for bad in ["", "localhost", "1.2.3.4", "1.2.3.4:70000", "host:80"] {
            let e = parse_addr(bad).unwrap_err();
            assert!(e.contains("IP:PORT"), "{bad}: {e}");
        }
    }

    #[test]
    fn live_images_thin_the_search_frames() {
        assert_eq!(LiveImages::parse("every:3"), Ok(LiveImages::Every(3)));
        for bad in ["every:0", "every:", "some", "every:x"] {
            assert!(LiveImages::parse(bad).is_err(), "{bad}");
        }
        let server =
            LiveServer::start("127.0.0.1:0".parse().unwrap(), &[], &[], MAX_CLIENTS).unwrap();
        let view = LiveView::new(server, LiveImages::Every(3));
        let taken: Vec<bool> = (0..7).map(|_| view.takes_frame(false)).collect();
        assert_eq!(taken, [true, false, false, true, false, false, true]);
        let hits = LiveView {
            images: LiveImages::Hits,
            ..view
        };
        assert!(hits.takes_frame(true) && !hits.takes_frame(false));
    }

    #[test]
    fn a_port_in_use_is_one_clear_error() {
        let first =
            LiveServer::start("127.0.0.1:0".parse().unwrap(), &[], &[], MAX_CLIENTS).unwrap();
        let e = LiveServer::start(first.addr(), &[], &[], MAX_CLIENTS)
            .err()
            .expect("the port is taken");
        assert!(
            e.starts_with("cannot serve the live view on 127.0.0.1:"),
            "{e}"
        );
        assert!(e.contains("--live IP:PORT"), "{e}");
        assert_eq!(first.stop().clients, 0);
    }
}
