//! What a node records about its own frames, and the once-a-second stats it sends.

use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use hdrhistogram::Histogram;
use iceoryx2::prelude::ZeroCopySend;

use crate::new_histogram;

/// At most one budget-miss log line per this many nanoseconds (5 s), so an overloaded
/// stage says so without flooding the log once per frame.
pub const MISS_LOG_INTERVAL_NS: u64 = 5_000_000_000;

/// Counters of one stats interval, sent as the user header of a node's stats sample.
/// The payload is the interval's processing and end-to-end histograms, V2-encoded.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("lidarflow::StatsHeader")]
pub struct StatsHeader {
    /// The node's id in the graph.
    pub node_id: u32,
    /// The node's process id (so a monitor can tell incarnations apart).
    pub pid: u32,
    /// Monotonic time the interval started, nanoseconds.
    pub since_ns: u64,
    /// Monotonic time the interval ended, nanoseconds.
    pub until_ns: u64,
    /// Frames received from the input (sources: frames produced).
    pub frames_in: u64,
    /// Frames finished: published, or for a sink, consumed.
    pub frames_out: u64,
    /// Frames that never reached this node: gaps in the input's sequence numbers.
    pub dropped: u64,
    /// Frames whose processing time exceeded the node's `budget_ms`.
    pub misses: u64,
    /// Frames older than the graph's `end_to_end_budget_ms` when this node finished them.
    pub end_to_end_misses: u64,
    /// Frames the node could not handle (loan or send failures, write errors).
    pub errors: u64,
    /// Source nodes: sensor packets that never arrived (gaps in the packets' time).
    pub lost_packets: u64,
    /// Source nodes: packets that arrived but were not valid data, or came from a
    /// sender other than the configured sensor (counted by reason in the node's log).
    pub bad_packets: u64,
    /// Bytes of the processing histogram at the start of the payload; the end-to-end
    /// histogram follows.
    pub processing_bytes: u32,
    /// Bits of [`stats_flags`].
    pub flags: u32,
}

/// Bits of [`StatsHeader::flags`].
pub mod stats_flags {
    /// A source whose input has ended (a capture replayed to its end, a simulation's
    /// `seconds` done): it stays up, publishing nothing, so its consumers can still
    /// read its last frames, until the launcher stops the graph.
    pub const SOURCE_ENDED: u32 = 1;
}

/// Why stats could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    /// hdrhistogram could not encode a histogram.
    #[error("cannot encode a latency histogram: {0}")]
    Encode(String),
    /// The payload is not two V2-encoded histograms as the header describes.
    #[error("stats payload of node {node_id} is malformed: {reason}")]
    Decode {
        /// The sending node.
        node_id: u32,
        /// What hdrhistogram said.
        reason: String,
    },
}

/// A rate-limited notice that frames missed their budget, for the node's log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissNotice {
    /// Misses since the previous notice (this frame included).
    pub misses: u64,
    /// The worst processing time among them, milliseconds.
    pub worst_ms: f64,
    /// The budget, milliseconds.
    pub budget_ms: f64,
}

/// A node's own latency bookkeeping: histograms, counters, budget misses.
///
/// Everything is allocated at construction; recording a frame allocates nothing.
pub struct StageRecorder {
    budget_ns: Option<u64>,
    end_to_end_budget_ns: Option<u64>,
    processing: Histogram<u64>,
    end_to_end: Histogram<u64>,
    interval: StatsHeader,
    serializer: V2Serializer,
    encoded: Vec<u8>,
    unreported_misses: u64,
    unreported_worst_ns: u64,
    last_notice_ns: Option<u64>,
}

impl StageRecorder {
    /// A recorder for node `node_id` in process `pid`, checking `budget_ns` per frame
    /// and `end_to_end_budget_ns` on each frame's age when the node finishes it.
    pub fn new(
        node_id: u32,
        pid: u32,
        budget_ns: Option<u64>,
        end_to_end_budget_ns: Option<u64>,
        now_ns: u64,
    ) -> Self {
        Self {
            budget_ns,
            end_to_end_budget_ns,
            processing: new_histogram(),
            end_to_end: new_histogram(),
            interval: StatsHeader {
                node_id,
                pid,
                since_ns: now_ns,
                ..StatsHeader::default()
            },
            serializer: V2Serializer::new(),
            encoded: Vec::with_capacity(64 * 1024),
            unreported_misses: 0,
            unreported_worst_ns: 0,
            last_notice_ns: None,
        }
    }

    /// Marks a source as ended ([`stats_flags::SOURCE_ENDED`] in this and every later
    /// interval).
    pub fn source_ended(&mut self) {
        self.interval.flags |= stats_flags::SOURCE_ENDED;
    }

    /// Counts a frame taken from the input.
    pub fn frame_in(&mut self) {
        self.interval.frames_in += 1;
    }

    /// Counts frames lost upstream (a gap in sequence numbers).
    pub fn dropped(&mut self, frames: u64) {
        self.interval.dropped += frames;
    }

    /// Counts a frame the node could not handle.
    pub fn error(&mut self) {
        self.interval.errors += 1;
    }

    /// Counts sensor packets that never arrived (a source's input loss).
    pub fn lost_packets(&mut self, packets: u64) {
        self.interval.lost_packets += packets;
    }

    /// Counts packets that were not valid data or came from the wrong sender.
    pub fn bad_packets(&mut self, packets: u64) {
        self.interval.bad_packets += packets;
    }

    /// Records a finished frame: processing `received_ns -> done_ns`, and its age at
    /// `done_ns`. Returns a notice when the frame missed the budget and a log line is due.
    pub fn frame_done(
        &mut self,
        received_ns: u64,
        done_ns: u64,
        age_ns: u64,
    ) -> Option<MissNotice> {
        let processing_ns = done_ns.saturating_sub(received_ns);
        self.interval.frames_out += 1;
        self.processing.saturating_record(processing_ns.max(1));
        self.end_to_end.saturating_record(age_ns.max(1));
        if self.end_to_end_budget_ns.is_some_and(|b| age_ns > b) {
            self.interval.end_to_end_misses += 1;
        }
        let budget_ns = self.budget_ns?;
        if processing_ns <= budget_ns {
            return None;
        }
        self.interval.misses += 1;
        self.unreported_misses += 1;
        self.unreported_worst_ns = self.unreported_worst_ns.max(processing_ns);
        let due = self
            .last_notice_ns
            .is_none_or(|last| done_ns.saturating_sub(last) >= MISS_LOG_INTERVAL_NS);
        if !due {
            return None;
        }
        let notice = MissNotice {
            misses: self.unreported_misses,
            worst_ms: self.unreported_worst_ns as f64 / 1e6,
            budget_ms: budget_ns as f64 / 1e6,
        };
        self.last_notice_ns = Some(done_ns);
        self.unreported_misses = 0;
        self.unreported_worst_ns = 0;
        Some(notice)
    }

    /// Ends the interval at `now_ns`: returns its counters and encoded histograms, and
    /// starts the next interval from zero.
    pub fn take_interval(&mut self, now_ns: u64) -> Result<(StatsHeader, &[u8]), StatsError> {
        self.encoded.clear();
        let processing_bytes = self
            .serializer
            .serialize(&self.processing, &mut self.encoded)
            .map_err(|e| StatsError::Encode(format!("{e:?}")))?;
        self.serializer
            .serialize(&self.end_to_end, &mut self.encoded)
            .map_err(|e| StatsError::Encode(format!("{e:?}")))?;
        let mut header = self.interval;
        header.until_ns = now_ns;
        header.processing_bytes = processing_bytes as u32;
        self.interval = StatsHeader {
            node_id: header.node_id,
            pid: header.pid,
            since_ns: now_ns,
            flags: header.flags,
            ..StatsHeader::default()
        };
        self.processing.reset();
        self.end_to_end.reset();
        Ok((header, &self.encoded))
    }
}

/// Decodes the two histograms of a stats payload.
pub(crate) fn decode_histograms(
    header: &StatsHeader,
    payload: &[u8],
) -> Result<(Histogram<u64>, Histogram<u64>), StatsError> {
    let fail = |reason: String| StatsError::Decode {
        node_id: header.node_id,
        reason,
    };
    let split = header.processing_bytes as usize;
    if split > payload.len() {
        return Err(fail(format!(
            "header says {split} bytes of processing histogram, payload has {}",
            payload.len()
        )));
    }
    let mut deserializer = Deserializer::new();
    let processing = deserializer
        .deserialize(&mut &payload[..split])
        .map_err(|e| fail(format!("{e:?}")))?;
    let end_to_end = deserializer
        .deserialize(&mut &payload[split..])
        .map_err(|e| fail(format!("{e:?}")))?;
    Ok((processing, end_to_end))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn misses_are_counted_every_time_but_noticed_at_most_every_five_seconds() {
        let mut rec = StageRecorder::new(3, 42, Some(2 * MS), None, 0);
        let mut notices = Vec::new();
        // 100 frames at 10 Hz over 10 s, each taking 3 ms against a 2 ms budget.
        for i in 0..100u64 {
            let start = i * 100 * MS;
            if let Some(n) = rec.frame_done(start, start + 3 * MS, 3 * MS) {
                notices.push(n);
            }
        }
        let (header, _) = rec.take_interval(10_000 * MS).unwrap();
        assert_eq!(header.misses, 100);
        assert_eq!(header.frames_out, 100);
        assert_eq!(notices.len(), 2, "one notice at 0 s, one at 5 s");
        assert_eq!(notices[0].misses, 1);
        assert_eq!(notices[1].misses, 50);
        assert!((notices[1].worst_ms - 3.0).abs() < 1e-9);
    }

    #[test]
    fn frames_within_budget_are_not_misses() {
        let mut rec = StageRecorder::new(0, 1, Some(2 * MS), Some(10 * MS), 0);
        assert!(rec.frame_done(0, 2 * MS, 11 * MS).is_none());
        let (header, _) = rec.take_interval(MS).unwrap();
        assert_eq!(header.misses, 0, "exactly at budget is not a miss");
        assert_eq!(header.end_to_end_misses, 1);
    }

    #[test]
    fn interval_histograms_round_trip_and_reset() {
        let mut rec = StageRecorder::new(7, 9, None, None, 5);
        for ms in 1..=100u64 {
            rec.frame_in();
            rec.frame_done(0, ms * MS, 2 * ms * MS);
        }
        rec.dropped(4);
        let (header, bytes) = rec.take_interval(1_000).unwrap();
        let bytes = bytes.to_vec();
        assert_eq!((header.node_id, header.pid), (7, 9));
        assert_eq!((header.since_ns, header.until_ns), (5, 1_000));
        assert_eq!(
            (header.frames_in, header.frames_out, header.dropped),
            (100, 100, 4)
        );
        let (processing, e2e) = decode_histograms(&header, &bytes).unwrap();
        assert_eq!(processing.len(), 100);
        let p50 = processing.value_at_quantile(0.5) as f64 / MS as f64;
        assert!((p50 - 50.0).abs() < 0.1, "p50 {p50}");
        let e2e_max = e2e.max() as f64 / MS as f64;
        assert!((e2e_max - 200.0).abs() < 0.2, "max {e2e_max}");

        let (next, _) = rec.take_interval(2_000).unwrap();
        assert_eq!((next.frames_out, next.since_ns), (0, 1_000));
    }

    #[test]
    fn a_lying_header_is_a_decode_error_not_a_panic() {
        let header = StatsHeader {
            processing_bytes: 1_000,
            ..StatsHeader::default()
        };
        assert!(decode_histograms(&header, &[1, 2, 3]).is_err());
        let header = StatsHeader {
            processing_bytes: 2,
            ..StatsHeader::default()
        };
        assert!(decode_histograms(&header, &[1, 2, 3, 4]).is_err());
    }
}
