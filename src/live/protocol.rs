//! The Foxglove WebSocket protocol, the part a viewer of a live run needs:
//! the server's `serverInfo` and `advertise`, the client's `subscribe`
//! and `unsubscribe`, and the binary message and time frames. The spec is
//! the `foxglove/ws-protocol` repository's `docs/spec.md`; everything else
//! a client sends is ignored.
//!
//! The protocol has two names. Foxglove Studio (up to 1.48) and its open
//! forks ask for `foxglove.websocket.v1`; the Foxglove SDK's servers (0.30)
//! speak the same messages, with schemas inline in `advertise`, as
//! `foxglove.sdk.v1`, which newer viewers ask for. The server answers to
//! either.

use serde::Deserialize;
use serde_json::json;

/// The protocol's names, the one the server prefers first.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// The name to answer a client that offered `offered` (the
/// `Sec-WebSocket-Protocol` values, comma-separated lists included), if it
/// offered one the server speaks.
pub fn choose_subprotocol<'a>(offered: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    let offered: Vec<&str> = offered
        .into_iter()
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .collect();
    SUBPROTOCOLS.into_iter().find(|p| offered.contains(p))
}

/// Binary opcode of a message on a subscription.
const MESSAGE_DATA: u8 = 0x01;
/// Binary opcode of the server's time.
const TIME: u8 = 0x02;

/// A channel as the server advertises it.
#[derive(Clone, Debug)]
pub struct ChannelInfo {
    pub id: u32,
    pub topic: String,
    /// The messages' encoding: `json` or `protobuf`.
    pub encoding: String,
    pub schema_name: String,
    /// `jsonschema` or `protobuf`.
    pub schema_encoding: String,
    /// The schema: JSON Schema text, or a protobuf `FileDescriptorSet`.
    pub schema: Vec<u8>,
}

/// The `serverInfo` op: the server's name, that it sends its time, and
/// the run's metadata.
pub fn server_info(name: &str, metadata: &[(String, String)]) -> String {
    let metadata: serde_json::Map<String, serde_json::Value> = metadata
        .iter()
        .map(|(k, v)| (k.clone(), v.clone().into()))
        .collect();
    json!({
        "op": "serverInfo",
        "name": name,
        "capabilities": ["time"],
        "metadata": metadata,
    })
    .to_string()
}

/// The `advertise` op for `channels`. A binary schema (protobuf) goes as
/// base64, a text one as it is, as the protocol says.
pub fn advertise(channels: &[ChannelInfo]) -> String {
    let channels: Vec<_> = channels
        .iter()
        .map(|c| {
            let schema = if c.schema_encoding == "protobuf" {
                base64(&c.schema)
            } else {
                String::from_utf8_lossy(&c.schema).into_owned()
            };
            json!({
                "id": c.id,
                "topic": c.topic,
                "encoding": c.encoding,
                "schemaName": c.schema_name,
                "schemaEncoding": c.schema_encoding,
                "schema": schema,
            })
        })
        .collect();
    json!({ "op": "advertise", "channels": channels }).to_string()
}

/// What a client asks of the server.
#[derive(Debug, PartialEq)]
pub enum ClientOp {
    /// Subscription ids and the channels they are for.
    Subscribe(Vec<(u32, u32)>),
    Unsubscribe(Vec<u32>),
    /// Anything else: an op this server does not offer, or text that is
    /// not an op (ignored; the protocol's clients send several kinds).
    Other,
}

#[derive(Deserialize)]
#[serde(tag = "op", rename_all = "camelCase")]
enum Op {
    Subscribe {
        subscriptions: Vec<Subscription>,
    },
    #[serde(rename_all = "camelCase")]
    Unsubscribe {
        subscription_ids: Vec<u32>,
    },
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

/// Reads a client's text message.
pub fn parse_client_op(text: &str) -> ClientOp {
    match serde_json::from_str::<Op>(text) {
        Ok(Op::Subscribe { subscriptions }) => ClientOp::Subscribe(
            subscriptions
                .into_iter()
                .map(|s| (s.id, s.channel_id))
                .collect(),
        ),
        Ok(Op::Unsubscribe { subscription_ids }) => ClientOp::Unsubscribe(subscription_ids),
        Err(_) => ClientOp::Other,
    }
}

/// A message on a subscription: opcode, subscription id, log time (ns),
/// the message's bytes.
pub fn message_frame(subscription: u32, log_time_ns: u64, data: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(13 + data.len());
    out.push(MESSAGE_DATA);
    out.extend_from_slice(&subscription.to_le_bytes());
    out.extend_from_slice(&log_time_ns.to_le_bytes());
    out.extend_from_slice(data);
    out
}

/// The server's time (ns): the rig clock, so the viewer's timeline
/// follows the run.
pub fn time_frame(time_ns: u64) -> Vec<u8> {
    let mut out = Vec::with_capacity(9);
    out.push(TIME);
    out.extend_from_slice(&time_ns.to_le_bytes());
    out
}

/// Standard base64 with padding (RFC 4648 §4).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            *chunk.get(1).unwrap_or(&0),
            *chunk.get(2).unwrap_or(&0),
        ];
        let n = u32::from(b[0]) << 16 | u32::from(b[1]) << 8 | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * i) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn either_name_of_the_protocol_is_answered() {
        assert_eq!(
            choose_subprotocol(["foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(
            choose_subprotocol(["foxglove.websocket.v1, foxglove.sdk.v1"]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(choose_subprotocol(["foxglove.sdk.v1.1", "chat"]), None);
        assert_eq!(choose_subprotocol([]), None);
    }

    #[test]
    fn base64_is_rfc_4648() {
        // The RFC's own test vectors (§10).
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
        // The protocol spec's example schema: 0xdeadbeef.
        assert_eq!(base64(&[0xde, 0xad, 0xbe, 0xef]), "3q2+7w==");
    }

    #[test]
    fn a_message_frame_is_opcode_subscription_time_and_bytes() {
        let f = message_frame(7, 0x0102_0304_0506_0708, b"hi");
        assert_eq!(
            f,
            [1, 7, 0, 0, 0, 8, 7, 6, 5, 4, 3, 2, 1, b'h', b'i'].to_vec()
        );
        assert_eq!(time_frame(256), [2, 0, 1, 0, 0, 0, 0, 0, 0].to_vec());
    }

    #[test]
    fn client_ops_are_read_and_anything_else_ignored() {
        assert_eq!(
            parse_client_op(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":9}]}"#
            ),
            ClientOp::Subscribe(vec![(0, 3), (1, 9)])
        );
        assert_eq!(
            parse_client_op(r#"{"op":"unsubscribe","subscriptionIds":[1]}"#),
            ClientOp::Unsubscribe(vec![1])
        );
        for other in [
            r#"{"op":"getParameters","parameterNames":[]}"#,
            r#"{"op":"subscribe","subscriptions":[{"id":-1,"channelId":3}]}"#,
            "not json",
            "",
        ] {
            assert_eq!(parse_client_op(other), ClientOp::Other, "{other}");
        }
    }

    #[test]
    fn the_advertisement_carries_text_schemas_as_text_and_binary_ones_as_base64() {
        let channel = |id, encoding: &str, schema: &[u8]| ChannelInfo {
            id,
            topic: format!("/t{id}"),
            encoding: if encoding == "protobuf" {
                "protobuf"
            } else {
                "json"
            }
            .into(),
            schema_name: "s".into(),
            schema_encoding: encoding.into(),
            schema: schema.to_vec(),
        };
        let text = advertise(&[
            channel(1, "jsonschema", br#"{"type":"object"}"#),
            channel(2, "protobuf", &[0xde, 0xad, 0xbe, 0xef]),
        ]);
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["op"], "advertise");
        assert_eq!(v["channels"][0]["schema"], r#"{"type":"object"}"#);
        assert_eq!(v["channels"][1]["schema"], "3q2+7w==");
        assert_eq!(v["channels"][1]["schemaEncoding"], "protobuf");
        assert_eq!(v["channels"][1]["topic"], "/t2");
        let info: serde_json::Value =
            serde_json::from_str(&server_info("saccade", &[("seed".into(), "3".into())])).unwrap();
        assert_eq!(info["capabilities"][0], "time");
        assert_eq!(info["metadata"]["seed"], "3");
    }
}
