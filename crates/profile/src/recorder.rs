//! What a node records about its own frames, and the once-a-second stats it sends.

use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use hdrhistogram::Histogram;
use iceoryx2::prelude::ZeroCopySend;

use crate::new_histogram;

/// At most one budget-miss log line per this many nanoseconds (5 s), so an overloaded
/// stage says so without flooding the log once per frame.
pub const MISS_LOG_INTERVAL_NS: u64 = 5_000_000_000;

/// Most per-frame records a node keeps per stats interval; a full buffer makes the node
/// send its interval early (see [`StageRecorder::records_full`]), so none is lost.
/// 1024 records are 32 kB: a second's worth of frames at 1 kHz.
pub const MAX_RECORDS_PER_INTERVAL: usize = 1024;

/// Bytes of one [`FrameRecord`] in a stats payload.
pub const FRAME_RECORD_BYTES: usize = 32;

/// Counters of one stats interval, sent as the user header of a node's stats sample.
/// The payload is the interval's processing, end-to-end and queueing histograms
/// (V2-encoded, in that order), then one [`FrameRecord`] per frame finished.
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
    /// Bytes of the processing histogram at the start of the payload.
    pub processing_bytes: u32,
    /// Bits of [`stats_flags`].
    pub flags: u32,
    /// Bytes of the end-to-end histogram, after the processing one.
    pub end_to_end_bytes: u32,
    /// Bytes of the queueing histogram, after the end-to-end one.
    pub queue_bytes: u32,
    /// Per-frame records after the histograms ([`FRAME_RECORD_BYTES`] each).
    pub records: u32,
    /// Reserved, always 0; explicit so the layout has no implicit padding.
    pub reserved: u32,
    /// CPU time (user + system) the node's process has used since it started, ns.
    pub cpu_ns: u64,
    /// Peak resident memory of the node's process so far, kilobytes.
    pub max_rss_kb: u64,
    /// Live UDP sources: datagrams the kernel dropped because the socket's receive
    /// buffer was full (the node fell behind the sensor); most also show as lost.
    pub kernel_drops: u64,
}

/// One frame as one stage saw it: what the launcher needs for timelines and for
/// splitting a frame's end-to-end time into stages (joined by `sequence`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameRecord {
    /// The frame's sequence number (given by the source, kept along the chain).
    pub sequence: u64,
    /// Monotonic clock when the stage finished the frame, ns.
    pub done_ns: u64,
    /// Age of the frame when the stage finished it (source complete -> done), ns.
    pub age_ns: u64,
    /// Processing time (received -> done), ns, saturated at about 4.3 s.
    pub processing_ns: u32,
    /// Time the frame waited between the producer's publish and this stage's receive
    /// (0 for sources), ns, saturated at about 4.3 s.
    pub queue_ns: u32,
}

impl FrameRecord {
    /// Appends the record's little-endian bytes to `out`.
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.sequence.to_le_bytes());
        out.extend_from_slice(&self.done_ns.to_le_bytes());
        out.extend_from_slice(&self.age_ns.to_le_bytes());
        out.extend_from_slice(&self.processing_ns.to_le_bytes());
        out.extend_from_slice(&self.queue_ns.to_le_bytes());
    }

    /// Reads a record from exactly [`FRAME_RECORD_BYTES`] bytes.
    fn decode(bytes: &[u8]) -> Option<Self> {
        let u64_at = |i: usize| Some(u64::from_le_bytes(bytes.get(i..i + 8)?.try_into().ok()?));
        let u32_at = |i: usize| Some(u32::from_le_bytes(bytes.get(i..i + 4)?.try_into().ok()?));
        Some(Self {
            sequence: u64_at(0)?,
            done_ns: u64_at(8)?,
            age_ns: u64_at(16)?,
            processing_ns: u32_at(24)?,
            queue_ns: u32_at(28)?,
        })
    }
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
    queue: Histogram<u64>,
    records: Vec<FrameRecord>,
    pending: FrameRecord,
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
            queue: new_histogram(),
            records: Vec::with_capacity(MAX_RECORDS_PER_INTERVAL),
            pending: FrameRecord::default(),
            interval: StatsHeader {
                node_id,
                pid,
                since_ns: now_ns,
                ..StatsHeader::default()
            },
            serializer: V2Serializer::new(),
            encoded: Vec::with_capacity(16 * 1024 + MAX_RECORDS_PER_INTERVAL * FRAME_RECORD_BYTES),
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

    /// Counts a frame a source produced (`sequence`: its number).
    pub fn frame_in(&mut self, sequence: u64) {
        self.interval.frames_in += 1;
        self.pending = FrameRecord {
            sequence,
            ..FrameRecord::default()
        };
    }

    /// Counts a frame taken from the input after waiting `queue_ns` since its
    /// producer published it (the queueing delay before this stage).
    pub fn frame_received(&mut self, sequence: u64, queue_ns: u64) {
        self.interval.frames_in += 1;
        self.queue.saturating_record(queue_ns.max(1));
        self.pending = FrameRecord {
            sequence,
            queue_ns: saturate_u32(queue_ns),
            ..FrameRecord::default()
        };
    }

    /// Stores the process's resource use, sent with the next interval.
    pub fn process_usage(&mut self, cpu_ns: u64, max_rss_kb: u64) {
        self.interval.cpu_ns = cpu_ns;
        self.interval.max_rss_kb = max_rss_kb;
    }

    /// True when the interval's per-frame records are full: send the interval now.
    pub fn records_full(&self) -> bool {
        self.records.len() >= MAX_RECORDS_PER_INTERVAL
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

    /// Counts datagrams the kernel dropped for a full receive buffer.
    pub fn kernel_drops(&mut self, datagrams: u64) {
        self.interval.kernel_drops += datagrams;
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
        if self.records.len() < MAX_RECORDS_PER_INTERVAL {
            self.records.push(FrameRecord {
                done_ns,
                age_ns,
                processing_ns: saturate_u32(processing_ns),
                ..self.pending
            });
        }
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
        let encode = |e| StatsError::Encode(format!("{e:?}"));
        let processing_bytes = self
            .serializer
            .serialize(&self.processing, &mut self.encoded)
            .map_err(encode)?;
        let end_to_end_bytes = self
            .serializer
            .serialize(&self.end_to_end, &mut self.encoded)
            .map_err(encode)?;
        let queue_bytes = self
            .serializer
            .serialize(&self.queue, &mut self.encoded)
            .map_err(encode)?;
        for record in &self.records {
            record.encode(&mut self.encoded);
        }
        let mut header = self.interval;
        header.until_ns = now_ns;
        header.processing_bytes = processing_bytes as u32;
        header.end_to_end_bytes = end_to_end_bytes as u32;
        header.queue_bytes = queue_bytes as u32;
        header.records = self.records.len() as u32;
        self.interval = StatsHeader {
            node_id: header.node_id,
            pid: header.pid,
            since_ns: now_ns,
            flags: header.flags,
            cpu_ns: header.cpu_ns,
            max_rss_kb: header.max_rss_kb,
            ..StatsHeader::default()
        };
        self.processing.reset();
        self.end_to_end.reset();
        self.queue.reset();
        self.records.clear();
        Ok((header, &self.encoded))
    }
}

/// Clamps nanoseconds into a `u32` record field (about 4.3 s).
fn saturate_u32(ns: u64) -> u32 {
    u32::try_from(ns).unwrap_or(u32::MAX)
}

/// A stats payload, decoded.
pub(crate) struct Decoded {
    pub processing: Histogram<u64>,
    pub end_to_end: Histogram<u64>,
    pub queue: Histogram<u64>,
}

/// Decodes the histograms of a stats payload, and hands each frame record to `record`.
pub(crate) fn decode_payload(
    header: &StatsHeader,
    payload: &[u8],
    mut record: impl FnMut(FrameRecord),
) -> Result<Decoded, StatsError> {
    let fail = |reason: String| StatsError::Decode {
        node_id: header.node_id,
        reason,
    };
    let sizes = [
        header.processing_bytes as usize,
        header.end_to_end_bytes as usize,
        header.queue_bytes as usize,
        header.records as usize * FRAME_RECORD_BYTES,
    ];
    let total: usize = sizes.iter().sum();
    if total != payload.len() {
        return Err(fail(format!(
            "header says {total} bytes (histograms {} + {} + {}, {} records), payload has {}",
            sizes[0],
            sizes[1],
            sizes[2],
            header.records,
            payload.len()
        )));
    }
    let mut deserializer = Deserializer::new();
    let mut rest = payload;
    let mut histogram = |len: usize| {
        let (bytes, tail) = rest.split_at(len);
        rest = tail;
        let h: Histogram<u64> = deserializer
            .deserialize(&mut &bytes[..])
            .map_err(|e| fail(format!("{e:?}")))?;
        Ok::<_, StatsError>(h)
    };
    let decoded = Decoded {
        processing: histogram(sizes[0])?,
        end_to_end: histogram(sizes[1])?,
        queue: histogram(sizes[2])?,
    };
    for bytes in rest.chunks_exact(FRAME_RECORD_BYTES) {
        if let Some(r) = FrameRecord::decode(bytes) {
            record(r);
        }
    }
    Ok(decoded)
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
            rec.frame_received(ms + 40, 3 * ms * MS);
            rec.frame_done(0, ms * MS, 2 * ms * MS);
        }
        rec.dropped(4);
        rec.process_usage(123, 456);
        let (header, bytes) = rec.take_interval(1_000).unwrap();
        let bytes = bytes.to_vec();
        assert_eq!((header.node_id, header.pid), (7, 9));
        assert_eq!((header.since_ns, header.until_ns), (5, 1_000));
        assert_eq!(
            (header.frames_in, header.frames_out, header.dropped),
            (100, 100, 4)
        );
        assert_eq!((header.cpu_ns, header.max_rss_kb), (123, 456));
        let mut records = Vec::new();
        let decoded = decode_payload(&header, &bytes, |r| records.push(r)).unwrap();
        let (processing, e2e) = (decoded.processing, decoded.end_to_end);
        assert_eq!(processing.len(), 100);
        let q_max = decoded.queue.max() as f64 / MS as f64;
        assert!((q_max - 300.0).abs() < 0.3, "queue max {q_max}");
        assert_eq!(records.len(), 100);
        let r = records[9];
        assert_eq!(
            (r.sequence, r.done_ns, r.age_ns, r.processing_ns, r.queue_ns),
            (50, 10 * MS, 20 * MS, 10 * MS as u32, 30 * MS as u32)
        );
        let p50 = processing.value_at_quantile(0.5) as f64 / MS as f64;
        assert!((p50 - 50.0).abs() < 0.1, "p50 {p50}");
        let e2e_max = e2e.max() as f64 / MS as f64;
        assert!((e2e_max - 200.0).abs() < 0.2, "max {e2e_max}");

        let (next, payload) = rec.take_interval(2_000).unwrap();
        assert_eq!(
            (next.frames_out, next.since_ns, next.records),
            (0, 1_000, 0)
        );
        assert_eq!(next.cpu_ns, 123, "usage carries over until refreshed");
        assert!(!payload.is_empty());
    }

    #[test]
    fn a_full_record_buffer_asks_for_an_early_interval() {
        let mut rec = StageRecorder::new(0, 1, None, None, 0);
        for i in 0..MAX_RECORDS_PER_INTERVAL as u64 {
            assert!(!rec.records_full());
            rec.frame_in(i);
            rec.frame_done(i, i + 1, 1);
        }
        assert!(rec.records_full());
        let (header, _) = rec.take_interval(10).unwrap();
        assert_eq!(header.records as usize, MAX_RECORDS_PER_INTERVAL);
        assert!(!rec.records_full());
    }

    #[test]
    fn long_times_saturate_in_records_instead_of_wrapping() {
        let mut rec = StageRecorder::new(0, 1, None, None, 0);
        rec.frame_received(3, 10_000_000_000);
        rec.frame_done(0, 5_000_000_000, 7);
        let (header, bytes) = rec.take_interval(10).unwrap();
        let bytes = bytes.to_vec();
        let mut got = Vec::new();
        decode_payload(&header, &bytes, |r| got.push(r)).unwrap();
        assert_eq!(
            (got[0].processing_ns, got[0].queue_ns),
            (u32::MAX, u32::MAX)
        );
    }

    #[test]
    fn a_lying_header_is_a_decode_error_not_a_panic() {
        let header = StatsHeader {
            processing_bytes: 1_000,
            ..StatsHeader::default()
        };
        assert!(decode_payload(&header, &[1, 2, 3], |_| {}).is_err());
        let header = StatsHeader {
            processing_bytes: 2,
            end_to_end_bytes: 2,
            ..StatsHeader::default()
        };
        assert!(decode_payload(&header, &[1, 2, 3, 4], |_| {}).is_err());
        let header = StatsHeader {
            records: u32::MAX,
            ..StatsHeader::default()
        };
        assert!(decode_payload(&header, &[0; 64], |_| {}).is_err());
    }
}
