//! `bridge_out` and `bridge_in`: a topic carried between two graphs on two computers over
//! Zenoh (TCP), in `lidarflow-link`'s format.
//!
//! `bridge_out` puts each frame of its input on `lidarflow/<graph>/<input>/points`, and
//! answers pings on that key's `/ping` with its realtime clock. `bridge_in` subscribes to
//! the sending graph's key and writes each message's points once, straight into a loaned
//! frame of its own topic. Frames lost on the link (gaps in the sender's message counter)
//! are counted as the receiver's `dropped`; the link's one-way latency (the sender's send
//! stamp to the arrival, on the realtime clocks) is recorded as the receiver's queueing
//! time, so it shows in the report's `queueing` and the table's `queue99`. The two
//! computers' clocks differ: with `clock = "synced"` (one computer, or NTP/PTP) the
//! stamps are taken as they are; with `clock = "estimate"` they are corrected by the
//! offset a ping once a second estimates (NTP's method). The round-trip time of those
//! pings goes to the log every 10 s.
//!
//! Zenoh takes ownership of each message's bytes, so `bridge_out` allocates one buffer
//! per frame (the sized `Vec` the frame is encoded into); `bridge_in` reads the message
//! through Zenoh's reader into a small stack buffer and allocates nothing per frame.

mod params;
pub use params::*;

// Its parameters are always built, so `lidarflow check` reads the table of every kind;
// the stage, which needs Zenoh, only with the `zenoh` feature.
#[cfg(feature = "zenoh")]
mod stage;
#[cfg(feature = "zenoh")]
pub use stage::*;
