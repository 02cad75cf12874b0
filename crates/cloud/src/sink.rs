//! Where sensor drivers write points, and what they did with a packet: one trait and one
//! outcome type shared by every driver, so a sink (shared memory, a file, a test) is
//! written once for all of them.

use crate::Point;

/// Where a driver writes the points of the frame it is assembling. It never blocks: a
/// full sink refuses points.
///
/// Protocol: the points of the current frame, in the driver's order, offered with
/// [`push`](Self::push) or [`push_slice`](Self::push_slice), or written into
/// [`spare`](Self::spare) room and [`commit`](Self::commit)ted when the sink offers
/// room; the driver's own frame trait (e.g. `lidarflow_velodyne::FrameSink`) then ends
/// the frame, and the next point belongs to the next frame. A sink need only implement
/// `push`.
pub trait PointSink {
    /// Offer a point of the current frame. Return `false` if the frame is full: the
    /// point is dropped and counted as overflow.
    fn push(&mut self, point: Point) -> bool;
    /// Offer several points of the current frame at once (e.g. one column at a time);
    /// return how many were taken, from the front. The default calls
    /// [`push`](Self::push) for each until one is refused; a sink backed by contiguous
    /// storage should copy the slice.
    fn push_slice(&mut self, points: &[Point]) -> usize {
        for (i, p) in points.iter().enumerate() {
            if !self.push(*p) {
                return i;
            }
        }
        points.len()
    }
    /// Writable room at the end of the sink's storage for the current frame (e.g. the
    /// rest of a loaned iceoryx2 sample), so the driver writes points in place and then
    /// calls [`commit`](Self::commit): no copy. The default offers none, and the driver
    /// uses [`push_slice`](Self::push_slice) or [`push`](Self::push).
    fn spare(&mut self) -> &mut [Point] {
        &mut []
    }
    /// The first `n` points of the slice the last [`spare`](Self::spare) returned are now
    /// part of the frame.
    fn commit(&mut self, _n: usize) {}
}

/// What a driver's `push_packet` did with a payload, so callers count packets alike for
/// every sensor. `R` is the driver's reason for rejecting a packet, `D` its reason for
/// dropping a valid one (none by default).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PacketOutcome<R, D = core::convert::Infallible> {
    /// A packet of points, decoded into its frame.
    Points {
        /// Points the sink accepted during this call, for the caller's point counts.
        points: u32,
        /// Frames this call closed (the driver's `finish` calls), to count frames.
        frames_finished: u32,
    },
    /// The sensor's other packet (Velodyne position, Ouster IMU): counted and skipped.
    Auxiliary,
    /// A valid packet that was not used (e.g. late or duplicate): counted by reason.
    Dropped(D),
    /// Not a valid packet: counted by reason and skipped.
    Rejected(R),
}
