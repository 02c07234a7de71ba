//! One viewer: its subscriptions, a bounded queue the run's thread offers
//! messages to, and a thread of its own that does the handshake, reads
//! the viewer's ops and writes what is queued. A viewer that reads slowly
//! or not at all fills its own queue and loses messages (counted); it
//! never makes the run's thread wait.

use super::protocol::{self, ClientOp};
use std::collections::{BTreeMap, VecDeque};
use std::io::{ErrorKind, Write};
use std::net::{IpAddr, Shutdown, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use tungstenite::HandshakeError;
use tungstenite::error::ProtocolError;
use tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Error as WsError, Message, WebSocket};

/// Messages a viewer's queue holds.
pub const QUEUE_MESSAGES: usize = 1024;
/// Bytes a viewer's queue holds (a panorama is 5.2 MB, a search frame
/// 150 KB).
pub const QUEUE_BYTES: usize = 64 << 20;
/// What a viewer's queue keeps for small messages (the decisions, which
/// are a few KB, and the time) that images cannot take.
pub const RESERVE_MESSAGES: usize = 256;
pub const RESERVE_BYTES: usize = 4 << 20;
/// A message this long or shorter is small.
const SMALL: usize = 64 << 10;
/// Subscriptions a viewer may hold (there are 12 channels).
pub const MAX_SUBSCRIPTIONS: usize = 64;
/// The largest message a viewer may send (its ops are a few hundred
/// bytes).
pub const MAX_CLIENT_MESSAGE: usize = 64 << 10;
/// How long a viewer has to complete its handshake, all of it, by the
/// wall clock: the server cuts a connection still in its handshake then
/// ([`Client::handshake_overdue`]), however steadily it trickles bytes.
pub const HANDSHAKE_DEADLINE: Duration = Duration::from_secs(3);
/// How long the viewer's thread waits on a read before it looks at its
/// queue again, and on a write before it reads again.
const READ_POLL: Duration = Duration::from_millis(5);
const WRITE_POLL: Duration = Duration::from_millis(50);
/// Bytes moved from the queue to the socket between reads.
const BATCH_BYTES: usize = 4 << 20;

/// What the run's thread queues for a viewer.
pub enum Item {
    /// A message on one of its subscriptions.
    Message {
        subscription: u32,
        log_time_ns: u64,
        data: Arc<Vec<u8>>,
    },
    /// The rig clock's time.
    Time(u64),
}

impl Item {
    fn len(&self) -> usize {
        match self {
            Item::Message { data, .. } => 13 + data.len(),
            Item::Time(_) => 9,
        }
    }
}

/// What the viewer's thread reports to the server's counts.
pub enum Event {
    Connected,
    Refused,
    Sent(u64),
}

/// What the server does with a connection whose handshake is done: takes
/// it as a viewer (true) or turns it away (no viewer slot free). It sets
/// the flag it is given while it holds the server's list, so two viewers
/// cannot take the last slot.
pub type Admit = Box<dyn Fn(&AtomicBool) -> bool + Send>;

#[derive(Default)]
struct State {
    /// Subscription id → channel id.
    subscriptions: BTreeMap<u32, u32>,
    queue: VecDeque<Item>,
    queued_bytes: usize,
}

/// A connection as the server holds it: in its handshake, then a viewer.
pub struct Client {
    state: Arc<Mutex<State>>,
    closed: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
    /// Its handshake is done and it holds a viewer slot.
    admitted: Arc<AtomicBool>,
    /// The server cut it ([`Client::cut`]).
    cut: AtomicBool,
    /// Where it comes from, and when it connected.
    pub peer: IpAddr,
    pub connected: Instant,
    stream: TcpStream,
    thread: Option<JoinHandle<()>>,
}

impl Client {
    /// Starts serving a connection on a thread of its own: the handshake,
    /// `hello` (serverInfo, advertise), then the viewer's ops and its
    /// queue.
    pub fn serve(
        stream: TcpStream,
        peer: IpAddr,
        hello: [String; 2],
        admit: Admit,
        report: impl Fn(Event) + Send + 'static,
    ) -> std::io::Result<Client> {
        stream.set_nonblocking(false)?;
        let state = Arc::new(Mutex::new(State::default()));
        let closed = Arc::new(AtomicBool::new(false));
        let stop = Arc::new(AtomicBool::new(false));
        let admitted = Arc::new(AtomicBool::new(false));
        let own = stream.try_clone()?;
        let thread = {
            let (state, closed, stop) = (state.clone(), closed.clone(), stop.clone());
            let admitted = admitted.clone();
            std::thread::Builder::new()
                .name("live-client".into())
                .spawn(move || {
                    let ends = Ends {
                        state: &state,
                        stop: &stop,
                        admitted: &admitted,
                        admit,
                        report: &report,
                    };
                    session(own, &hello, ends);
                    closed.store(true, Ordering::Relaxed);
                })?
        };
        Ok(Client {
            state,
            closed,
            stop,
            admitted,
            cut: AtomicBool::new(false),
            peer,
            connected: Instant::now(),
            stream,
            thread: Some(thread),
        })
    }

    pub fn is_closed(&self) -> bool {
        self.closed.load(Ordering::Relaxed)
    }

    /// Whether it holds a viewer slot (its handshake done, admitted).
    pub fn is_viewer(&self) -> bool {
        self.admitted.load(Ordering::Relaxed) && !self.is_closed()
    }

    /// Whether it is still in its handshake.
    pub fn in_handshake(&self) -> bool {
        !self.admitted.load(Ordering::Relaxed) && !self.is_closed()
    }

    /// Whether it is in its handshake past [`HANDSHAKE_DEADLINE`], and not
    /// cut yet.
    pub fn handshake_overdue(&self, now: Instant) -> bool {
        self.in_handshake()
            && !self.is_cut()
            && now.duration_since(self.connected) > HANDSHAKE_DEADLINE
    }

    /// Cuts the connection: a read or write of its thread fails at once,
    /// so its handshake ends however the peer sends.
    pub fn cut(&self) {
        self.cut.store(true, Ordering::Relaxed);
        let _ = self.stream.shutdown(Shutdown::Both);
    }

    /// Whether it has been cut (its thread may not have seen it yet).
    pub fn is_cut(&self) -> bool {
        self.cut.load(Ordering::Relaxed)
    }

    pub fn subscribed(&self, channel: u32) -> bool {
        let state = self.state.lock().expect("live client");
        state.subscriptions.values().any(|c| *c == channel)
    }

    /// Queues a message for each subscription to `channel`; how many did
    /// not fit.
    pub fn offer_message(&self, channel: u32, log_time_ns: u64, data: &Arc<Vec<u8>>) -> u64 {
        if self.is_closed() {
            return 0;
        }
        let mut state = self.state.lock().expect("live client");
        let subs: Vec<u32> = state
            .subscriptions
            .iter()
            .filter(|(_, c)| **c == channel)
            .map(|(s, _)| *s)
            .collect();
        let mut dropped = 0;
        for subscription in subs {
            let item = Item::Message {
                subscription,
                log_time_ns,
                data: data.clone(),
            };
            if !state.push(item) {
                dropped += 1;
            }
        }
        dropped
    }

    /// Queues an item for the viewer whatever it subscribed to (the
    /// time); false if it did not fit.
    pub fn offer(&self, item: Item) -> bool {
        !self.is_closed() && self.state.lock().expect("live client").push(item)
    }

    /// Ends the session: the thread sends a close frame if it can; a
    /// viewer that does not read is cut off.
    pub fn close(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            // The thread looks at `stop` at least every WRITE_POLL; give
            // it a few, then cut the socket so nothing blocks the join.
            for _ in 0..20 {
                if thread.is_finished() {
                    break;
                }
                std::thread::sleep(READ_POLL);
            }
            if !thread.is_finished() {
                let _ = self.stream.shutdown(Shutdown::Both);
            }
            let _ = thread.join();
        }
    }
}

impl State {
    /// Queues `item` if it fits. Images may fill the queue only up to
    /// [`RESERVE_MESSAGES`] and [`RESERVE_BYTES`] short of its caps, so a
    /// viewer flooded with frames still gets the decisions and the time.
    fn push(&mut self, item: Item) -> bool {
        let len = item.len();
        let (room_messages, room_bytes) = if len > SMALL {
            (
                QUEUE_MESSAGES - RESERVE_MESSAGES,
                QUEUE_BYTES - RESERVE_BYTES,
            )
        } else {
            (QUEUE_MESSAGES, QUEUE_BYTES)
        };
        if self.queue.len() >= room_messages || self.queued_bytes + len > room_bytes {
            return false;
        }
        self.queued_bytes += len;
        self.queue.push_back(item);
        true
    }

    /// Takes queued items up to [`BATCH_BYTES`] (at least one).
    fn take_batch(&mut self) -> Vec<Item> {
        let mut batch = Vec::new();
        let mut bytes = 0;
        while let Some(item) = self.queue.front() {
            if !batch.is_empty() && bytes + item.len() > BATCH_BYTES {
                break;
            }
            bytes += item.len();
            self.queued_bytes -= item.len();
            batch.push(self.queue.pop_front().expect("a front item"));
        }
        batch
    }
}

/// Accepts only the Foxglove WebSocket protocol, and names it in the
/// answer (a Foxglove client requires that).
fn accept_subprotocol(
    request: &Request,
    mut response: Response,
) -> Result<Response, ErrorResponse> {
    let offered = request
        .headers()
        .get_all("Sec-WebSocket-Protocol")
        .iter()
        .filter_map(|v| v.to_str().ok());
    let Some(chosen) = protocol::choose_subprotocol(offered) else {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks the Foxglove WebSocket protocol only ({})",
            protocol::SUBPROTOCOLS.join(" or ")
        )));
        *refusal.status_mut() = tungstenite::http::StatusCode::BAD_REQUEST;
        return Err(refusal);
    };
    response.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        tungstenite::http::HeaderValue::from_static(chosen),
    );
    Ok(response)
}

fn would_block(e: &WsError) -> bool {
    matches!(e, WsError::Io(io) if matches!(io.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut))
}

/// What a session works on: its viewer's state, the server's word to
/// stop, its slot, and where it reports.
struct Ends<'a, R> {
    state: &'a Mutex<State>,
    stop: &'a AtomicBool,
    admitted: &'a AtomicBool,
    admit: Admit,
    report: &'a R,
}

/// The handshake: a Foxglove WebSocket upgrade, or an answer to what it
/// is instead. An HTTP request that is not such an upgrade gets a 400 and
/// one line saying what this port is; bytes that are not HTTP are closed.
fn handshake(stream: TcpStream) -> Option<WebSocket<TcpStream>> {
    let timeouts = stream
        .set_read_timeout(Some(HANDSHAKE_DEADLINE))
        .and_then(|_| stream.set_write_timeout(Some(HANDSHAKE_DEADLINE)));
    let mut raw = stream.try_clone().ok()?;
    timeouts.ok()?;
    let config = WebSocketConfig::default()
        .max_message_size(Some(MAX_CLIENT_MESSAGE))
        .max_frame_size(Some(MAX_CLIENT_MESSAGE))
        .write_buffer_size(128 << 10)
        .max_write_buffer_size(BATCH_BYTES + QUEUE_BYTES);
    match tungstenite::accept_hdr_with_config(stream, accept_subprotocol, Some(config)) {
        Ok(ws) => Some(ws),
        // Bytes that are not HTTP: closed, nothing said.
        Err(HandshakeError::Failure(WsError::Protocol(ProtocolError::HttparseError(_)))) => None,
        // It parsed as an HTTP request, and not as an upgrade.
        Err(HandshakeError::Failure(WsError::Protocol(why))) => {
            let _ = raw.write_all(&not_an_upgrade(&why));
            let _ = raw.shutdown(Shutdown::Both);
            None
        }
        Err(_) => None,
    }
}

/// The 400 for an HTTP request that is not a WebSocket upgrade.
pub fn not_an_upgrade(why: &dyn std::fmt::Display) -> Vec<u8> {
    let line = format!(
        "this is saccade's live view, a Foxglove WebSocket server: open it in Foxglove (Open \
         connection, Foxglove WebSocket, ws://this-address); the request was not a WebSocket \
         upgrade ({why})\n"
    );
    format!(
        "HTTP/1.1 400 Bad Request\r\nContent-Type: text/plain; charset=utf-8\r\nContent-Length: \
         {}\r\nConnection: close\r\n\r\n{line}",
        line.len()
    )
    .into_bytes()
}

/// One viewer's session, until it leaves, fails or is told to stop.
fn session<R: Fn(Event)>(stream: TcpStream, hello: &[String; 2], ends: Ends<'_, R>) {
    let Ends {
        state,
        stop,
        admitted,
        admit,
        report,
    } = ends;
    let Some(mut ws) = handshake(stream) else {
        report(Event::Refused);
        return;
    };
    if !admit(admitted) {
        let frame = tungstenite::protocol::CloseFrame {
            code: tungstenite::protocol::frame::coding::CloseCode::Again,
            reason: "every viewer slot of this live view is taken; try again later".into(),
        };
        let _ = ws.close(Some(frame));
        let _ = ws.flush();
        report(Event::Refused);
        return;
    }
    report(Event::Connected);
    let polls = ws
        .get_ref()
        .set_read_timeout(Some(READ_POLL))
        .and_then(|_| ws.get_ref().set_write_timeout(Some(WRITE_POLL)));
    if polls.is_err() {
        return;
    }
    for text in hello {
        if ws.send(Message::text(text.clone())).is_err() {
            return;
        }
    }
    let mut unflushed = false;
    while !stop.load(Ordering::Relaxed) {
        match write_queued(&mut ws, state, &mut unflushed) {
            Ok(sent) if sent > 0 => report(Event::Sent(sent)),
            Ok(_) => {}
            Err(()) => return,
        }
        match ws.read() {
            Ok(Message::Text(text)) => on_op(state, protocol::parse_client_op(text.as_str())),
            Ok(Message::Close(_)) => return,
            Ok(_) => {}
            Err(e) if would_block(&e) => {}
            Err(_) => return,
        }
    }
    let _ = ws.close(None);
    let _ = ws.flush();
}

/// Moves a batch of queued items to the socket, once what was written
/// before has gone; how many were written.
fn write_queued(
    ws: &mut WebSocket<TcpStream>,
    state: &Mutex<State>,
    unflushed: &mut bool,
) -> Result<u64, ()> {
    if *unflushed {
        match ws.flush() {
            Ok(()) => *unflushed = false,
            Err(e) if would_block(&e) => return Ok(0),
            Err(_) => return Err(()),
        }
    }
    let batch = state.lock().expect("live client").take_batch();
    let mut sent = 0;
    for item in batch {
        let frame = match item {
            Item::Message {
                subscription,
                log_time_ns,
                data,
            } => protocol::message_frame(subscription, log_time_ns, &data),
            Item::Time(t) => protocol::time_frame(t),
        };
        match ws.write(Message::binary(frame)) {
            Ok(()) => sent += 1,
            // Queued in the socket's buffer: it goes with the next flush.
            Err(e) if would_block(&e) => {
                sent += 1;
                *unflushed = true;
            }
            Err(_) => return Err(()),
        }
    }
    if sent > 0 && !*unflushed {
        match ws.flush() {
            Ok(()) => {}
            Err(e) if would_block(&e) => *unflushed = true,
            Err(_) => return Err(()),
        }
    }
    Ok(sent)
}

/// A viewer's subscribe or unsubscribe.
fn on_op(state: &Mutex<State>, op: ClientOp) {
    let mut state = state.lock().expect("live client");
    match op {
        ClientOp::Subscribe(subs) => {
            for (id, channel) in subs {
                if state.subscriptions.len() < MAX_SUBSCRIPTIONS
                    || state.subscriptions.contains_key(&id)
                {
                    state.subscriptions.insert(id, channel);
                }
            }
        }
        ClientOp::Unsubscribe(ids) => {
            for id in ids {
                state.subscriptions.remove(&id);
            }
        }
        ClientOp::Other => {}
    }
}

/// What a viewer's text messages do to its subscriptions, as its thread
/// would take them; how many subscriptions it holds after (for the
/// fuzzer: hostile ops into the parser and the state).
pub fn viewer_ops(messages: &[Vec<u8>]) -> usize {
    let state = Mutex::new(State::default());
    for m in messages {
        let op = protocol::parse_client_op(&String::from_utf8_lossy(m));
        on_op(&state, op);
    }
    let state = state.into_inner().expect("live client");
    assert!(state.subscriptions.len() <= MAX_SUBSCRIPTIONS);
    state.subscriptions.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(n: usize) -> Item {
        Item::Message {
            subscription: 0,
            log_time_ns: 0,
            data: Arc::new(vec![0; n]),
        }
    }

    #[test]
    fn a_full_queue_refuses_by_count_and_by_bytes() {
        let mut s = State::default();
        for _ in 0..QUEUE_MESSAGES {
            assert!(s.push(Item::Time(0)));
        }
        assert!(!s.push(Item::Time(0)));
        let mut s = State::default();
        assert!(!s.push(message(QUEUE_BYTES - RESERVE_BYTES)));
        assert!(s.push(message(QUEUE_BYTES - RESERVE_BYTES - 13)));
        assert!(!s.push(message(SMALL + 1)));
        assert!(s.push(message(SMALL - 13)));
        assert_eq!(s.take_batch().len(), 1);
        assert_eq!(s.queued_bytes, SMALL);
        assert!(s.push(Item::Time(0)));
    }

    #[test]
    fn frames_leave_room_for_the_decisions() {
        let mut s = State::default();
        let frames = (0..QUEUE_MESSAGES)
            .take_while(|_| s.push(message(150_000)))
            .count();
        assert_eq!(frames, (QUEUE_BYTES - RESERVE_BYTES) / (150_000 + 13));
        assert!(!s.push(message(150_000)));
        let decisions = (0..QUEUE_MESSAGES)
            .take_while(|_| s.push(message(2_000)))
            .count();
        // The rest of the queue's count is theirs (605 here), never less
        // than the reserve.
        assert_eq!(decisions, QUEUE_MESSAGES - frames);
        assert!(decisions >= RESERVE_MESSAGES);
        // By count as well: small frames stop short of the reserve.
        let mut s = State::default();
        let small_frames = (0..2 * QUEUE_MESSAGES)
            .take_while(|_| s.push(message(SMALL + 1)))
            .count();
        assert_eq!(small_frames, QUEUE_MESSAGES - RESERVE_MESSAGES);
        assert!(s.push(Item::Time(0)));
    }

    #[test]
    fn a_batch_stops_at_its_bytes_but_takes_at_least_one() {
        let mut s = State::default();
        for _ in 0..3 {
            assert!(s.push(message(BATCH_BYTES)));
        }
        assert_eq!(s.take_batch().len(), 1);
        let mut s = State::default();
        for _ in 0..10 {
            assert!(s.push(message(1000)));
        }
        assert_eq!(s.take_batch().len(), 10);
    }

    #[test]
    fn subscriptions_are_capped_and_replaced_by_id() {
        let state = Mutex::new(State::default());
        on_op(
            &state,
            ClientOp::Subscribe((0..100).map(|i| (i, 1)).collect()),
        );
        assert_eq!(state.lock().unwrap().subscriptions.len(), MAX_SUBSCRIPTIONS);
        on_op(&state, ClientOp::Subscribe(vec![(0, 5)]));
        assert_eq!(state.lock().unwrap().subscriptions[&0], 5);
        on_op(&state, ClientOp::Unsubscribe(vec![0, 1, 999]));
        assert_eq!(
            state.lock().unwrap().subscriptions.len(),
            MAX_SUBSCRIPTIONS - 2
        );
    }
}
