//! `foxglove`: a Foxglove WebSocket server (`foxglove.sdk.v1` / `foxglove.websocket.v1`) that streams each
//! frame's points, the boxes of the nearest cluster node upstream and the poses of the
//! nearest mapper upstream, as the well-known Foxglove schemas (`lidarflow-foxglove`).
//!
//! Why not the Foxglove SDK's own server: it runs on a tokio runtime, copies each message
//! into a fresh buffer per client, and drops messages for a slow client without saying
//! how many, while this node must count what a viewer missed. The protocol a publishing
//! server needs is four messages (`lidarflow_foxglove::ws`); the SDK still supplies the
//! schemas and message types.
//!
//! Threads: the node's own thread encodes each frame once, into a pooled buffer, and puts
//! it in every subscribed client's one-slot outbox (replacing a frame the client has not
//! taken yet: counted as dropped). A named thread accepts connections, and each client
//! has a named thread that reads its subscriptions and writes its outbox. A slow client
//! therefore only loses frames; it never slows the node, let alone its producer.

mod params;
pub use params::*;

// Its parameters are always built, so `lidarflow check` reads the table of every kind;
// the stage, which needs the Foxglove SDK's schemas, only with the `viewer` feature.
#[cfg(feature = "viewer")]
mod stage;
#[cfg(feature = "viewer")]
pub use stage::*;
