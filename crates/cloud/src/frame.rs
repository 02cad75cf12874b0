//! The frame header: a frame's identity and the history of every stage it passed.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// How many stage stamps a header holds: the longest source-to-sink chain a graph may
/// have (the graph validator refuses deeper chains, so no stamp is ever lost).
pub const MAX_STAGES: usize = 16;

/// When one stage had a frame: what it appends to the header before publishing.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
#[cfg_attr(
    feature = "shm",
    derive(ZeroCopySend),
    type_name("lidarflow::StageStamp")
)]
pub struct StageStamp {
    /// The stage's node id (its index in the validated graph).
    pub node_id: u32,
    /// How many frames this stage had published before this one (wrapping). A gap
    /// seen by the next stage is a frame lost on that hop alone, whereas a gap in the
    /// frame's `sequence` may have happened anywhere upstream.
    pub output_index: u32,
    /// Monotonic clock when the stage took the frame from its input, nanoseconds
    /// (`CLOCK_MONOTONIC`, shared by every process on the machine). Equal to
    /// `published_ns` minus the work for a source.
    pub received_ns: u64,
    /// Monotonic clock when the stage sent its output, nanoseconds.
    pub published_ns: u64,
}

impl StageStamp {
    /// The stage's processing time (received -> published), nanoseconds.
    pub fn processing_ns(&self) -> u64 {
        self.published_ns.saturating_sub(self.received_ns)
    }
}

/// The iceoryx2 user header of every point topic.
///
/// A frame carries its own history: any subscriber can compute each stage's
/// processing time, the queueing delay between stages and the end-to-end age of the
/// frame without a central collector.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "shm",
    derive(ZeroCopySend),
    type_name("lidarflow::FrameHeader")
)]
pub struct FrameHeader {
    /// Frame sequence number given by the source, unique in the graph, counting from 0
    /// and incremented by one per frame: a gap seen downstream is a dropped frame.
    pub sequence: u64,
    /// Sensor time of the first point, nanoseconds since the Unix epoch.
    pub first_point_ns: u64,
    /// Sensor time of the last point, nanoseconds since the Unix epoch.
    pub last_point_ns: u64,
    /// Monotonic clock when the frame was complete at its source, nanoseconds.
    pub source_complete_ns: u64,
    /// Number of points in the payload slice.
    pub point_count: u32,
    /// Number of valid entries in `stages`.
    pub stage_count: u32,
    /// Properties of the frame, bits of [`frame_flags`].
    pub flags: u32,
    /// Reserved, always 0; explicit so the layout has no implicit padding.
    pub reserved: u32,
    /// The ground plane a ground segmenter found, `[a, b, c, d]` with
    /// `a x + b y + c z + d = 0` in the sensor frame (unit normal pointing up); all
    /// zero until a ground stage has seen the frame.
    pub ground_plane: [f32; 4],
    /// One stamp per stage the frame passed, source first.
    pub stages: [StageStamp; MAX_STAGES],
}

/// Bits of [`FrameHeader::flags`].
pub mod frame_flags {
    /// Not one whole revolution: the first frame of a stream (it began mid-revolution),
    /// the last one at the end of a capture, or a frame cut short by a gap in the stream.
    pub const PARTIAL: u32 = 1;
    /// A merge sent it without one or more of its inputs (late or dead sensors).
    pub const INCOMPLETE: u32 = 2;
    /// Its points are in the robot's frame (its source has a `mount`, or a merge of
    /// such sources); without it they are in the frame of the sensor that made them,
    /// the source node of `stages[0]`.
    pub const ROBOT_FRAME: u32 = 4;
}

impl FrameHeader {
    /// True when the source flagged the frame [`frame_flags::PARTIAL`].
    pub fn is_partial(&self) -> bool {
        self.flags & frame_flags::PARTIAL != 0
    }

    /// True when the points are in the robot frame ([`frame_flags::ROBOT_FRAME`]).
    pub fn in_robot_frame(&self) -> bool {
        self.flags & frame_flags::ROBOT_FRAME != 0
    }

    /// True when a merge flagged the frame [`frame_flags::INCOMPLETE`].
    pub fn is_incomplete(&self) -> bool {
        self.flags & frame_flags::INCOMPLETE != 0
    }

    /// The stamps filled so far, source first.
    pub fn stamps(&self) -> &[StageStamp] {
        let len = (self.stage_count as usize).min(MAX_STAGES);
        &self.stages[..len]
    }

    /// The last stage's stamp, if any stage has stamped the frame.
    pub fn last_stamp(&self) -> Option<&StageStamp> {
        self.stamps().last()
    }

    /// Appends a stage's stamp; returns false (and changes nothing) when the header is
    /// full, which a validated graph never causes.
    pub fn push_stamp(&mut self, stamp: StageStamp) -> bool {
        let len = self.stage_count as usize;
        if len >= MAX_STAGES {
            return false;
        }
        self.stages[len] = stamp;
        self.stage_count += 1;
        true
    }

    /// Age of the frame at `now_ns` (monotonic), counted from when its source completed it.
    pub fn age_ns(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.source_complete_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_append_in_order_and_stop_when_full() {
        let mut header = FrameHeader::default();
        for id in 0..MAX_STAGES as u32 {
            assert!(header.push_stamp(StageStamp {
                node_id: id,
                received_ns: u64::from(id) * 10,
                published_ns: u64::from(id) * 10 + 3,
                ..StageStamp::default()
            }));
        }
        assert!(!header.push_stamp(StageStamp::default()));
        assert_eq!(header.stamps().len(), MAX_STAGES);
        assert_eq!(header.stamps()[5].node_id, 5);
        assert_eq!(header.stamps()[5].processing_ns(), 3);
        assert_eq!(header.last_stamp().map(|s| s.node_id), Some(15));
    }

    #[test]
    fn age_never_underflows() {
        let header = FrameHeader {
            source_complete_ns: 100,
            ..FrameHeader::default()
        };
        assert_eq!(header.age_ns(150), 50);
        assert_eq!(header.age_ns(50), 0);
    }

    #[test]
    fn a_corrupt_stage_count_cannot_read_past_the_array() {
        let header = FrameHeader {
            stage_count: 999,
            ..FrameHeader::default()
        };
        assert_eq!(header.stamps().len(), MAX_STAGES);
    }
}
