//! The bridge's wire format: a frame's header and points as bytes between two hosts (pure).
//!
//! A `bridge_out` node sends each frame as one message: a [`LinkHeader`] of
//! [`HEADER_BYTES`] little-endian bytes, then every point as [`POINT_BYTES`] bytes
//! (the fields of [`Point`] in order, little-endian), so the receiving `bridge_in` writes
//! them straight into its loaned shared-memory frame. [`LinkGaps`] counts the messages
//! lost on the way from the sender's own message counter, and [`Ping`] turns one
//! request-reply exchange into a round-trip time and a clock offset between the hosts.

use lidarflow_cloud::{FrameHeader, Point};

/// First bytes of every message: the format and its version.
pub const MAGIC: [u8; 4] = *b"LFB1";

/// Bytes of an encoded [`LinkHeader`].
pub const HEADER_BYTES: usize = 76;

/// Bytes of one encoded point.
pub const POINT_BYTES: usize = Point::WIRE_BYTES;

/// Why bytes are not a bridge message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// Shorter than a header.
    #[error("bridge message of {0} bytes is shorter than its {HEADER_BYTES}-byte header")]
    Short(usize),
    /// Another format (or another version of this one).
    #[error("not a lidarflow bridge message (first bytes {0:02x?}, expected \"LFB1\")")]
    Magic([u8; 4]),
    /// The points after the header are not `point_count` whole points.
    #[error("bridge message says {points} points but carries {bytes} bytes of them")]
    Length {
        /// The header's point count.
        points: u32,
        /// Bytes after the header.
        bytes: usize,
    },
}

/// What travels with a frame's points.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkHeader {
    /// The sender's message count from 0: a gap is a message lost on the link.
    pub link_sequence: u64,
    /// The frame's sequence number in the sending graph.
    pub sequence: u64,
    /// Sensor time of the first point, ns since the Unix epoch.
    pub first_point_ns: u64,
    /// Sensor time of the last point, ns since the Unix epoch.
    pub last_point_ns: u64,
    /// The sender's `CLOCK_REALTIME` when it sent the message, ns.
    pub published_realtime_ns: u64,
    /// How old the frame was when sent (source complete -> sent, the sender's monotonic
    /// clock), ns: lets the receiver keep the end-to-end age across the link.
    pub age_at_publish_ns: u64,
    /// The frame's flags.
    pub flags: u32,
    /// Points after the header.
    pub point_count: u32,
    /// The ground plane found upstream (all zero if none).
    pub ground_plane: [f32; 4],
}

impl LinkHeader {
    /// The header of `frame` as message `link_sequence`, sent at `published_realtime_ns`
    /// when the frame was `age_at_publish_ns` old.
    pub fn of_frame(
        frame: &FrameHeader,
        points: usize,
        link_sequence: u64,
        published_realtime_ns: u64,
        age_at_publish_ns: u64,
    ) -> Self {
        Self {
            link_sequence,
            sequence: frame.sequence,
            first_point_ns: frame.first_point_ns,
            last_point_ns: frame.last_point_ns,
            published_realtime_ns,
            age_at_publish_ns,
            flags: frame.flags,
            point_count: u32::try_from(points).unwrap_or(u32::MAX),
            ground_plane: frame.ground_plane,
        }
    }

    /// The header's bytes.
    pub fn encode(&self) -> [u8; HEADER_BYTES] {
        let mut out = [0u8; HEADER_BYTES];
        out[0..4].copy_from_slice(&MAGIC);
        let words = [
            self.link_sequence,
            self.sequence,
            self.first_point_ns,
            self.last_point_ns,
            self.published_realtime_ns,
            self.age_at_publish_ns,
        ];
        for (i, w) in words.iter().enumerate() {
            out[4 + 8 * i..12 + 8 * i].copy_from_slice(&w.to_le_bytes());
        }
        out[52..56].copy_from_slice(&self.flags.to_le_bytes());
        out[56..60].copy_from_slice(&self.point_count.to_le_bytes());
        for (i, v) in self.ground_plane.iter().enumerate() {
            out[60 + 4 * i..64 + 4 * i].copy_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads a header from the first [`HEADER_BYTES`] of `bytes`.
    pub fn decode(bytes: &[u8]) -> Result<Self, LinkError> {
        let Some(b) = bytes.get(..HEADER_BYTES) else {
            return Err(LinkError::Short(bytes.len()));
        };
        let magic = [b[0], b[1], b[2], b[3]];
        if magic != MAGIC {
            return Err(LinkError::Magic(magic));
        }
        let u64_at = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&b[i..i + 8]);
            u64::from_le_bytes(w)
        };
        let u32_at = |i: usize| u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
        let mut ground_plane = [0f32; 4];
        for (i, v) in ground_plane.iter_mut().enumerate() {
            *v = f32::from_bits(u32_at(60 + 4 * i));
        }
        Ok(Self {
            link_sequence: u64_at(4),
            sequence: u64_at(12),
            first_point_ns: u64_at(20),
            last_point_ns: u64_at(28),
            published_realtime_ns: u64_at(36),
            age_at_publish_ns: u64_at(44),
            flags: u32_at(52),
            point_count: u32_at(56),
            ground_plane,
        })
    }

    /// Bytes of points that must follow this header.
    pub fn points_bytes(&self) -> usize {
        self.point_count as usize * POINT_BYTES
    }

    /// Checks that `message_len` (header included) holds exactly the header's points.
    pub fn check_length(&self, message_len: usize) -> Result<(), LinkError> {
        let bytes = message_len.saturating_sub(HEADER_BYTES);
        if bytes == self.points_bytes() {
            Ok(())
        } else {
            Err(LinkError::Length {
                points: self.point_count,
                bytes,
            })
        }
    }
}

/// Writes `header` (its point count set to `points.len()`) and `points` into `out`
/// (cleared first, its capacity reused).
pub fn encode_frame(header: &LinkHeader, points: &[Point], out: &mut Vec<u8>) {
    let header = LinkHeader {
        point_count: u32::try_from(points.len()).unwrap_or(u32::MAX),
        ..*header
    };
    out.clear();
    out.reserve(HEADER_BYTES + header.points_bytes());
    out.extend_from_slice(&header.encode());
    for p in &points[..header.point_count as usize] {
        out.extend_from_slice(&p.to_le_bytes());
    }
}

/// Decodes whole points from `bytes` into `out`, as many as both hold; returns how many.
pub fn decode_points(bytes: &[u8], out: &mut [Point]) -> usize {
    let mut n = 0;
    for (b, p) in bytes.chunks_exact(POINT_BYTES).zip(out.iter_mut()) {
        if let Ok(b) = b.try_into() {
            *p = Point::from_le_bytes(b);
            n += 1;
        }
    }
    n
}

/// What one message's link sequence number says about the messages before it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Gap {
    /// Messages the sender sent since the previous one received that never arrived.
    pub lost: u64,
    /// The counter went back: the sender restarted (nothing is counted lost).
    pub sender_restarted: bool,
}

/// Counts lost messages from gaps in the sender's message counter.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkGaps {
    last: Option<u64>,
}

impl LinkGaps {
    /// Accounts for message `link_sequence`.
    pub fn observe(&mut self, link_sequence: u64) -> Gap {
        let gap = match self.last {
            Some(last) if link_sequence > last => Gap {
                lost: link_sequence - last - 1,
                sender_restarted: false,
            },
            Some(_) => Gap {
                lost: 0,
                sender_restarted: true,
            },
            None => Gap::default(),
        };
        self.last = Some(link_sequence);
        gap
    }
}

/// One round trip: the receiver's clocks when it asked and when the reply came, and the
/// sender's `CLOCK_REALTIME` in the reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ping {
    /// Receiver's realtime clock when the request left, ns.
    pub sent_realtime_ns: u64,
    /// Receiver's realtime clock when the reply arrived, ns.
    pub received_realtime_ns: u64,
    /// Sender's realtime clock when it replied, ns.
    pub sender_realtime_ns: u64,
}

impl Ping {
    /// The round-trip time, ns.
    pub fn round_trip_ns(&self) -> u64 {
        self.received_realtime_ns
            .saturating_sub(self.sent_realtime_ns)
    }

    /// How far the sender's clock is ahead of the receiver's, ns (NTP's estimate: the
    /// reply assumed sent halfway through the round trip, so the error is at most half
    /// the round trip's asymmetry).
    pub fn sender_clock_ahead_ns(&self) -> i64 {
        let mid = self.sent_realtime_ns as i128
            + (self.received_realtime_ns as i128 - self.sent_realtime_ns as i128) / 2;
        let ahead = self.sender_realtime_ns as i128 - mid;
        ahead.clamp(i64::MIN as i128, i64::MAX as i128) as i64
    }
}

/// The one-way latency of a message sent at the sender's `published_realtime_ns` and
/// received at the receiver's `arrival_realtime_ns`, with the sender's clock
/// `sender_clock_ahead_ns` ahead (0 for one host, or clocks synced by NTP/PTP); 0 when
/// the clocks disagree by more than the latency.
pub fn one_way_ns(
    published_realtime_ns: u64,
    arrival_realtime_ns: u64,
    sender_clock_ahead_ns: i64,
) -> u64 {
    let sent_here = published_realtime_ns as i128 - sender_clock_ahead_ns as i128;
    (arrival_realtime_ns as i128 - sent_here).clamp(0, u64::MAX as i128) as u64
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn points() -> Vec<Point> {
        (0..10u16)
            .map(|i| Point {
                x: f32::from(i) * 1.25,
                y: -f32::from(i),
                z: 0.5,
                intensity: i * 300,
                ring: i as u8,
                return_index: (i % 2) as u8,
                time_offset_ns: u32::from(i) * 1000,
                cluster: i * 3,
                label: (i % 4) as u8,
                sensor: 0,
            })
            .collect()
    }

    #[test]
    fn a_frame_round_trips() {
        let frame = FrameHeader {
            sequence: 42,
            first_point_ns: 1_000,
            last_point_ns: 2_000,
            flags: 1,
            ground_plane: [0.0, 0.1, 0.99, -1.7],
            ..FrameHeader::default()
        };
        let header = LinkHeader::of_frame(&frame, 10, 7, 123_456, 789);
        let mut out = Vec::new();
        encode_frame(&header, &points(), &mut out);
        assert_eq!(out.len(), HEADER_BYTES + 10 * POINT_BYTES);
        let back = LinkHeader::decode(&out).unwrap();
        assert_eq!(back, header);
        back.check_length(out.len()).unwrap();
        let mut decoded = vec![Point::default(); 10];
        assert_eq!(decode_points(&out[HEADER_BYTES..], &mut decoded), 10);
        assert_eq!(decoded, points());
    }

    #[test]
    fn bad_messages_are_refused() {
        assert_eq!(LinkHeader::decode(&[0; 10]), Err(LinkError::Short(10)));
        assert!(matches!(
            LinkHeader::decode(&[0; HEADER_BYTES]),
            Err(LinkError::Magic(_))
        ));
        let header = LinkHeader {
            point_count: 3,
            ..LinkHeader::default()
        };
        assert!(header.check_length(HEADER_BYTES + 2 * POINT_BYTES).is_err());
        // Fewer places than points: only those are written.
        let mut out = Vec::new();
        encode_frame(&header, &points(), &mut out);
        let mut two = vec![Point::default(); 2];
        assert_eq!(decode_points(&out[HEADER_BYTES..], &mut two), 2);
    }

    #[test]
    fn gaps_count_lost_messages_and_restarts() {
        let mut gaps = LinkGaps::default();
        assert_eq!(gaps.observe(5), Gap::default());
        assert_eq!(gaps.observe(6).lost, 0);
        assert_eq!(gaps.observe(9).lost, 2);
        let restart = gaps.observe(0);
        assert!(restart.sender_restarted && restart.lost == 0);
        assert_eq!(gaps.observe(1).lost, 0);
    }

    #[test]
    fn a_ping_estimates_the_offset_and_one_way_latency_uses_it() {
        // Sender 5 ms ahead; 2 ms each way.
        let ping = Ping {
            sent_realtime_ns: 100_000_000,
            received_realtime_ns: 104_000_000,
            sender_realtime_ns: 107_000_000,
        };
        assert_eq!(ping.round_trip_ns(), 4_000_000);
        assert_eq!(ping.sender_clock_ahead_ns(), 5_000_000);
        // Sent at the sender's 200 ms (our 195), arrived at our 197: 2 ms.
        assert_eq!(one_way_ns(200_000_000, 197_000_000, 5_000_000), 2_000_000);
        // Uncorrected, the offset would make it negative: clamped to 0.
        assert_eq!(one_way_ns(200_000_000, 197_000_000, 0), 0);
        assert_eq!(one_way_ns(10, 25, 0), 15);
    }
}
