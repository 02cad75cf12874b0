//! The Foxglove WebSocket protocol (`foxglove.sdk.v1`, formerly `foxglove.websocket.v1`), the part a server that
//! only publishes needs: `serverInfo` and `advertise` out, `subscribe` and `unsubscribe`
//! in, `messageData` frames out. Spec: github.com/foxglove/ws-protocol, `docs/spec.md`.

use base64::Engine as _;
use serde::{Deserialize, Serialize};

use crate::{MessageKind, MESSAGE_ENCODING};

/// The WebSocket subprotocols this server speaks, preferred first. `foxglove.sdk.v1` is
/// what the Foxglove SDK's own servers negotiate (its `websocket/handshake.rs`) and the
/// current app offers: the same messages as the retired spec's `foxglove.websocket.v1`
/// (schemas inline in `advertise`), which older clients and `@foxglove/ws-protocol`
/// offer. Not `foxglove.sdk.v1.1`: its `advertise` refers to a schema table instead.
pub const SUBPROTOCOLS: [&str; 2] = ["foxglove.sdk.v1", "foxglove.websocket.v1"];

/// The subprotocol to confirm to a client that offered `offered` (the comma-separated
/// items of its `Sec-WebSocket-Protocol` headers, in any order): the first of
/// [`SUBPROTOCOLS`] among them, compared exactly; `None` when it offers neither.
pub fn select_subprotocol<'a>(offered: impl IntoIterator<Item = &'a str>) -> Option<&'static str> {
    let offered: Vec<&str> = offered.into_iter().map(str::trim).collect();
    SUBPROTOCOLS.into_iter().find(|ours| offered.contains(ours))
}

/// Opcode of a binary `messageData` frame.
pub const MESSAGE_DATA_OPCODE: u8 = 0x01;

/// Bytes before a `messageData` payload: opcode, subscription id (u32), log time (u64).
pub const MESSAGE_DATA_HEADER_LEN: usize = 13;

/// One channel the server advertises.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel {
    /// The server's id of the channel.
    pub id: u32,
    /// Topic name, e.g. `/lidar/points`.
    pub topic: String,
    /// Its messages' schema.
    pub kind: MessageKind,
}

#[derive(Serialize)]
#[serde(rename_all = "camelCase")]
struct ServerInfo<'a> {
    op: &'static str,
    name: &'a str,
    capabilities: [&'static str; 0],
    supported_encodings: [&'static str; 0],
    metadata: serde_json::Map<String, serde_json::Value>,
    session_id: &'a str,
}

#[derive(Serialize)]
#[serde(rename_all = "camelCase")]
struct AdvertisedChannel<'a> {
    id: u32,
    topic: &'a str,
    encoding: &'static str,
    schema_name: String,
    schema: String,
    schema_encoding: String,
}

#[derive(Serialize)]
struct Advertise<'a> {
    op: &'static str,
    channels: Vec<AdvertisedChannel<'a>>,
}

#[derive(Serialize)]
struct Status<'a> {
    op: &'static str,
    level: u8,
    message: &'a str,
}

/// The `serverInfo` message: the first the server sends, naming itself; no optional
/// capabilities (the server only publishes).
pub fn server_info(name: &str, session_id: &str) -> String {
    let info = ServerInfo {
        op: "serverInfo",
        name,
        capabilities: [],
        supported_encodings: [],
        metadata: serde_json::Map::new(),
        session_id,
    };
    serde_json::to_string(&info).unwrap_or_default()
}

/// The `advertise` message for `channels`, each with its schema (base64, as the
/// protocol wants binary schemas).
pub fn advertise(channels: &[Channel]) -> String {
    let channels = channels
        .iter()
        .map(|c| {
            let schema = c.kind.schema();
            AdvertisedChannel {
                id: c.id,
                topic: &c.topic,
                encoding: MESSAGE_ENCODING,
                schema_name: schema.name,
                schema: base64::engine::general_purpose::STANDARD.encode(&schema.data),
                schema_encoding: schema.encoding,
            }
        })
        .collect();
    let message = Advertise {
        op: "advertise",
        channels,
    };
    serde_json::to_string(&message).unwrap_or_default()
}

/// Levels of a `status` message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusLevel {
    /// Information.
    Info = 0,
    /// A warning.
    Warning = 1,
    /// An error.
    Error = 2,
}

/// A `status` message: a line the viewer shows in its problems list.
pub fn status(level: StatusLevel, message: &str) -> String {
    let status = Status {
        op: "status",
        level: level as u8,
        message,
    };
    serde_json::to_string(&status).unwrap_or_default()
}

/// The header of a `messageData` frame for subscription `subscription_id`, at
/// `log_time_ns`; the payload (an encoded message) follows it.
pub fn message_data_header(
    subscription_id: u32,
    log_time_ns: u64,
) -> [u8; MESSAGE_DATA_HEADER_LEN] {
    let mut header = [0u8; MESSAGE_DATA_HEADER_LEN];
    header[0] = MESSAGE_DATA_OPCODE;
    header[1..5].copy_from_slice(&subscription_id.to_le_bytes());
    header[5..13].copy_from_slice(&log_time_ns.to_le_bytes());
    header
}

/// A message from a client, as far as a publishing server cares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ClientMessage {
    /// Subscribe: (subscription id chosen by the client, channel id) pairs.
    Subscribe(Vec<(u32, u32)>),
    /// Unsubscribe these subscription ids.
    Unsubscribe(Vec<u32>),
    /// A valid message of an operation this server does not offer (`op` named).
    Unsupported(String),
}

/// Why a client's text message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseError {
    /// Not JSON, or not the shape its `op` requires.
    #[error("not a valid client message: {0}")]
    Invalid(String),
}

#[derive(Deserialize)]
struct Op {
    op: String,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Subscription {
    id: u32,
    channel_id: u32,
}

#[derive(Deserialize)]
struct Subscribe {
    subscriptions: Vec<Subscription>,
}

#[derive(Deserialize)]
#[serde(rename_all = "camelCase")]
struct Unsubscribe {
    subscription_ids: Vec<u32>,
}

/// Parses a client's text message.
pub fn parse_client_message(text: &str) -> Result<ClientMessage, ParseError> {
    let invalid = |e: serde_json::Error| ParseError::Invalid(e.to_string());
    let op: Op = serde_json::from_str(text).map_err(invalid)?;
    match op.op.as_str() {
        "subscribe" => {
            let s: Subscribe = serde_json::from_str(text).map_err(invalid)?;
            Ok(ClientMessage::Subscribe(
                s.subscriptions
                    .into_iter()
                    .map(|s| (s.id, s.channel_id))
                    .collect(),
            ))
        }
        "unsubscribe" => {
            let u: Unsubscribe = serde_json::from_str(text).map_err(invalid)?;
            Ok(ClientMessage::Unsubscribe(u.subscription_ids))
        }
        _ => Ok(ClientMessage::Unsupported(op.op)),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_sdks_subprotocol_is_preferred_and_v1_1_is_not_spoken() {
        assert_eq!(
            select_subprotocol([
                "foxglove.sdk.v1.1",
                " foxglove.sdk.v1",
                "foxglove.websocket.v1"
            ]),
            Some("foxglove.sdk.v1")
        );
        assert_eq!(
            select_subprotocol(["foxglove.websocket.v1"]),
            Some("foxglove.websocket.v1")
        );
        assert_eq!(select_subprotocol(["foxglove.sdk.v1.1"]), None);
        assert_eq!(select_subprotocol(["foxglove.sdk.v1x", ""]), None);
        assert_eq!(select_subprotocol([]), None);
    }

    #[test]
    fn advertise_carries_each_schema_in_base64() {
        let text = advertise(&[Channel {
            id: 1,
            topic: "/lidar/points".into(),
            kind: MessageKind::PointCloud,
        }]);
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["op"], "advertise");
        let c = &v["channels"][0];
        assert_eq!(c["id"], 1);
        assert_eq!(c["topic"], "/lidar/points");
        assert_eq!(c["encoding"], "protobuf");
        assert_eq!(c["schemaName"], "foxglove.PointCloud");
        assert_eq!(c["schemaEncoding"], "protobuf");
        let schema = base64::engine::general_purpose::STANDARD
            .decode(c["schema"].as_str().unwrap())
            .unwrap();
        assert_eq!(schema, MessageKind::PointCloud.schema().data);
    }

    #[test]
    fn server_info_names_the_server() {
        let v: serde_json::Value = serde_json::from_str(&server_info("lidarflow", "42")).unwrap();
        assert_eq!(v["op"], "serverInfo");
        assert_eq!(v["name"], "lidarflow");
        assert_eq!(v["sessionId"], "42");
        assert!(v["capabilities"].as_array().unwrap().is_empty());
    }

    #[test]
    fn client_messages_parse_and_bad_ones_are_errors() {
        assert_eq!(
            parse_client_message(
                r#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":1}]}"#
            ),
            Ok(ClientMessage::Subscribe(vec![(0, 3), (1, 1)]))
        );
        assert_eq!(
            parse_client_message(r#"{"op":"unsubscribe","subscriptionIds":[1]}"#),
            Ok(ClientMessage::Unsubscribe(vec![1]))
        );
        assert_eq!(
            parse_client_message(r#"{"op":"getParameters","parameterNames":[]}"#),
            Ok(ClientMessage::Unsupported("getParameters".into()))
        );
        for bad in [
            "",
            "[]",
            "{\"op\":\"subscribe\"}",
            "{\"op\":\"subscribe\",\"subscriptions\":[{\"id\":-1,\"channelId\":0}]}",
        ] {
            assert!(parse_client_message(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn message_data_header_is_opcode_id_and_time_little_endian() {
        let h = message_data_header(0x0102_0304, 0x1122_3344_5566_7788);
        assert_eq!(h[0], 1);
        assert_eq!(&h[1..5], &[4, 3, 2, 1]);
        assert_eq!(&h[5..13], &[0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11]);
    }
}
