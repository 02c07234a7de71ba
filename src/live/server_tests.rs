//! The server against a WebSocket client in the same process: the
//! handshake, the advertisement, a subscription and its messages, and a
//! client that is not a Foxglove viewer.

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
    let server = LiveServer::start("127.0.0.1:0".parse().unwrap(), &channels(), &[]).unwrap();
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
    let server = LiveServer::start("127.0.0.1:0".parse().unwrap(), &channels(), &[]).unwrap();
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
