//! The server against a WebSocket client in the same process: the
//! handshake, the advertisement, a subscription and its messages, and a
//! client that is not a Foxglove viewer.

use super::client::HANDSHAKE_DEADLINE;
use super::*;
use std::net::TcpStream;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket, stream::MaybeTlsStream};

type Ws = WebSocket<MaybeTlsStream<TcpStream>>;

fn channels() -> Vec<ChannelInfo> {
    (1..=2)
        .map(|id| ChannelInfo {
            id,
            topic: format!("/t{id}"),
            encoding: "json".into(),
            schema_name: "s".into(),
            schema_encoding: "jsonschema".into(),
            schema: br#"{"type":"object"}"#.to_vec(),
        })
        .collect()
}

fn viewer(server: &LiveServer, subprotocol: Option<&str>) -> Result<Ws, tungstenite::Error> {
    let mut request = format!("ws://{}", server.addr())
        .into_client_request()
        .unwrap();
    if let Some(name) = subprotocol {
        request
            .headers_mut()
            .insert("Sec-WebSocket-Protocol", name.parse().unwrap());
    }
    tungstenite::connect(request).map(|(ws, response)| {
        assert_eq!(
            response.headers()["Sec-WebSocket-Protocol"],
            subprotocol.unwrap()
        );
        ws
    })
}

fn text(ws: &mut Ws) -> serde_json::Value {
    match ws.read().unwrap() {
        Message::Text(t) => serde_json::from_str(t.as_str()).unwrap(),
        other => panic!("not text: {other:?}"),
    }
}

/// A server of [`channels`] on a free loopback port, for `viewers`.
fn server(viewers: usize) -> LiveServer {
    LiveServer::start("127.0.0.1:0".parse().unwrap(), &channels(), &[], viewers).unwrap()
}

/// Waits until `done` holds (the server's threads work beside the test).
fn until(done: impl Fn() -> bool) {
    for _ in 0..400 {
        if done() {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("timed out");
}

#[test]
fn a_viewer_gets_the_channels_and_the_messages_it_subscribed_to() {
    let server = LiveServer::start(
        "127.0.0.1:0".parse().unwrap(),
        &channels(),
        &[("seed".into(), "3".into())],
        MAX_CLIENTS,
    )
    .unwrap();
    let mut ws = viewer(&server, Some("foxglove.websocket.v1")).unwrap();
    let info = text(&mut ws);
    assert_eq!(info["op"], "serverInfo");
    assert_eq!(info["metadata"]["seed"], "3");
    let ad = text(&mut ws);
    assert_eq!(ad["op"], "advertise");
    assert_eq!(ad["channels"][1]["topic"], "/t2");
    // Nothing goes to a viewer before it subscribes.
    assert!(!server.wants(2));
    server.publish(2, 5, Arc::new(b"{}".to_vec()));
    ws.send(Message::text(
        r#"{"op":"subscribe","subscriptions":[{"id":7,"channelId":2}]}"#,
    ))
    .unwrap();
    until(|| server.wants(2));
    assert!(!server.wants(1));
    server.publish(1, 6, Arc::new(b"{\"a\":1}".to_vec()));
    server.publish(2, 1_000_000_007, Arc::new(b"{\"b\":2}".to_vec()));
    server.time(42);
    match ws.read().unwrap() {
        Message::Binary(b) => assert_eq!(
            b.as_ref(),
            protocol::message_frame(7, 1_000_000_007, b"{\"b\":2}")
        ),
        other => panic!("not a message: {other:?}"),
    }
    match ws.read().unwrap() {
        Message::Binary(b) => assert_eq!(b.as_ref(), protocol::time_frame(42)),
        other => panic!("not the time: {other:?}"),
    }
    let stats = server.stop();
    assert_eq!((stats.clients, stats.refused, stats.dropped), (1, 0, 0));
    assert_eq!(stats.sent, 2);
    // The server closed the connection.
    loop {
        match ws.read() {
            Ok(Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
}

#[test]
fn a_client_that_is_not_a_foxglove_viewer_is_refused_and_counted() {
    let server = server(MAX_CLIENTS);
    match viewer(&server, None) {
        Err(tungstenite::Error::Http(response)) => assert_eq!(response.status(), 400),
        other => panic!("not refused: {:?}", other.map(|_| ())),
    }
    until(|| server.stats().refused == 1);
    assert!(viewer(&server, Some("foxglove.sdk.v2")).is_err());
    until(|| server.stats().refused == 2);
    // Garbage instead of a handshake.
    let mut raw = TcpStream::connect(server.addr()).unwrap();
    std::io::Write::write_all(&mut raw, b"\x00\xffnot http\r\n\r\n").unwrap();
    until(|| server.stats().refused == 3);
    assert_eq!(server.stop().clients, 0);
}

#[test]
fn a_viewer_that_does_not_read_loses_messages_and_the_publisher_never_waits() {
    let server = server(MAX_CLIENTS);
    let mut ws = viewer(&server, Some("foxglove.sdk.v1")).unwrap();
    let _ = (text(&mut ws), text(&mut ws));
    ws.send(Message::text(
        r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":1}]}"#,
    ))
    .unwrap();
    until(|| server.wants(1));
    // 1 GB offered to a viewer that reads none of it.
    let data = Arc::new(vec![7u8; 1 << 20]);
    let start = std::time::Instant::now();
    for i in 0..1024 {
        server.publish(1, i, data.clone());
    }
    let offered = start.elapsed();
    let stats = server.stats();
    assert!(stats.dropped > 0, "{stats:?}");
    // What was not dropped is queued or sent: at most the queue's bytes
    // and what the sockets and the write buffer took.
    assert!(stats.dropped <= 1024);
    // Offering is a queue push, not a write: a publisher that waited on
    // this viewer would wait for good.
    assert!(offered < Duration::from_secs(30), "{offered:?}");
    let stopped = std::time::Instant::now();
    let stats = server.stop();
    assert!(stopped.elapsed() < Duration::from_secs(30));
    assert_eq!(stats.clients, 1);
    drop(ws);
}

/// Reads what the server sends until it closes the connection (or 10 s).
fn read_to_close(raw: &mut TcpStream) -> Vec<u8> {
    raw.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut got = Vec::new();
    let _ = std::io::Read::read_to_end(raw, &mut got);
    got
}

#[test]
fn a_request_that_is_not_an_upgrade_gets_a_400_and_bytes_that_are_not_http_are_closed() {
    let server = server(MAX_CLIENTS);
    let mut raw = TcpStream::connect(server.addr()).unwrap();
    std::io::Write::write_all(&mut raw, b"GET / HTTP/1.1\r\nHost: rig\r\n\r\n").unwrap();
    let reply = String::from_utf8(read_to_close(&mut raw)).unwrap();
    assert!(reply.starts_with("HTTP/1.1 400 Bad Request\r\n"), "{reply}");
    let body = reply.split("\r\n\r\n").nth(1).unwrap();
    assert_eq!(body.lines().count(), 1, "{body}");
    assert!(body.contains("Foxglove WebSocket"), "{body}");
    let mut raw = TcpStream::connect(server.addr()).unwrap();
    std::io::Write::write_all(&mut raw, b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\r\n\r\n").unwrap();
    assert_eq!(read_to_close(&mut raw), b"");
    until(|| server.stats().refused == 2);
    assert_eq!(server.stop().clients, 0);
}

#[test]
fn a_handshake_that_trickles_is_cut_at_its_deadline() {
    let server = server(MAX_CLIENTS);
    let mut raw = TcpStream::connect(server.addr()).unwrap();
    let start = std::time::Instant::now();
    // One byte every 100 ms of a request that never ends: each read of
    // the server's gets a byte well inside any per-read timeout.
    let mut writer = raw.try_clone().unwrap();
    let trickle = std::thread::spawn(move || {
        let head = b"GET / HTTP/1.1\r\nHost: rig\r\nX-Slow: ".iter().copied();
        for b in head.chain(std::iter::repeat(b'a')) {
            if std::io::Write::write_all(&mut writer, &[b]).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    });
    let got = read_to_close(&mut raw);
    let took = start.elapsed();
    assert!(got.is_empty(), "{got:?}");
    assert!(took >= HANDSHAKE_DEADLINE, "cut after {took:?}");
    assert!(
        took < HANDSHAKE_DEADLINE + Duration::from_secs(2),
        "cut after {took:?}"
    );
    trickle.join().unwrap();
    until(|| server.stats().refused == 1);
    server.stop();
}

#[test]
fn connections_in_their_handshake_take_no_viewer_slot_and_one_address_has_a_limit() {
    let server = server(2);
    let idle: Vec<TcpStream> = (0..MAX_PER_ADDRESS - 3)
        .map(|_| TcpStream::connect(server.addr()).unwrap())
        .collect();
    until(|| server.shared.clients.lock().unwrap().len() == idle.len());
    // Both viewer slots are free to viewers.
    let mut a = viewer(&server, Some("foxglove.websocket.v1")).unwrap();
    let mut b = viewer(&server, Some("foxglove.websocket.v1")).unwrap();
    assert_eq!(text(&mut a)["op"], "serverInfo");
    assert_eq!(text(&mut b)["op"], "serverInfo");
    // A third viewer finds them taken: its handshake completes, and the
    // server closes it saying why.
    let mut c = viewer(&server, Some("foxglove.websocket.v1")).unwrap();
    match c.read() {
        Ok(Message::Close(Some(frame))) => {
            assert_eq!(
                frame.code,
                tungstenite::protocol::frame::coding::CloseCode::Again
            );
            assert!(frame.reason.contains("viewer slot"), "{}", frame.reason);
        }
        other => panic!("not closed: {other:?}"),
    }
    until(|| server.stats().refused == 1);
    drop(c);
    until(|| {
        server
            .shared
            .clients
            .lock()
            .unwrap()
            .iter()
            .filter(|c| !c.is_closed())
            .count()
            == idle.len() + 2
    });
    // This address now holds its limit (the idle ones and two viewers,
    // with the one just closed): the next connection is closed at once.
    let _last = TcpStream::connect(server.addr()).unwrap();
    let mut over = TcpStream::connect(server.addr()).unwrap();
    assert_eq!(read_to_close(&mut over), b"");
    assert!(server.stats().refused >= 2);
    drop(idle);
    let stats = server.stop();
    assert_eq!(stats.clients, 2);
}
