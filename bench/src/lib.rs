//! Helpers the benchmark binaries share: the thread's CPU clock, percentiles and the
//! decoders' timed sink.

use lidarflow_cloud::{Point, PointSink};

/// The decoder benchmarks' sink: the current frame's points in storage allocated once,
/// offered for in-place writes (`spare` / `commit`, as a node's loaned iceoryx2 sample
/// is), read at each frame's end (a consumer that looks at them: a checksum) and reset.
pub struct RoomSink {
    points: Vec<Point>,
    len: usize,
    /// Frames finished.
    pub frames: u64,
    /// Points of the finished frames.
    pub points_total: u64,
    /// Sum of each finished frame's last x, so the work cannot be optimized away.
    pub checksum: f64,
}

impl RoomSink {
    /// Room for `capacity` points per frame.
    pub fn new(capacity: usize) -> Self {
        Self {
            points: vec![Point::default(); capacity],
            len: 0,
            frames: 0,
            points_total: 0,
            checksum: 0.0,
        }
    }

    /// Zero the counts and drop the current frame's points.
    pub fn reset(&mut self) {
        self.len = 0;
        self.frames = 0;
        self.points_total = 0;
        self.checksum = 0.0;
    }

    /// Ends the current frame: counts and reads its points, empties the room.
    fn finish_frame(&mut self) {
        let frame = std::hint::black_box(&self.points[..self.len]);
        if let Some(p) = frame.last() {
            self.checksum += f64::from(p.x);
        }
        self.frames += 1;
        self.points_total += self.len as u64;
        self.len = 0;
    }
}

impl PointSink for RoomSink {
    #[inline]
    fn push(&mut self, point: Point) -> bool {
        match self.points.get_mut(self.len) {
            Some(slot) => {
                *slot = point;
                self.len += 1;
                true
            }
            None => false,
        }
    }

    fn spare(&mut self) -> &mut [Point] {
        &mut self.points[self.len..]
    }

    fn commit(&mut self, n: usize) {
        self.len = (self.len + n).min(self.points.len());
    }
}

impl lidarflow_velodyne::FrameSink for RoomSink {
    fn finish(&mut self, _frame: &lidarflow_velodyne::FrameInfo) {
        self.finish_frame();
    }
}

impl lidarflow_ouster::FrameSink for RoomSink {
    fn finish(&mut self, _frame: &lidarflow_ouster::FrameInfo) {
        self.finish_frame();
    }
}

/// CPU time this thread has run, ns: the scheduler's `sum_exec_runtime` from
/// `/proc/thread-self/schedstat`, brought up to date by a yield (the counter advances at
/// scheduling events). `None` where the kernel does not provide it.
pub fn thread_cpu_ns() -> Option<u64> {
    std::thread::yield_now();
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// The `q` quantile of `values` (any order; NaN left out) by nearest rank, as
/// hdrhistogram and the peers' reports count it; NaN for no values.
pub fn percentile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let v = [5.0, 1.0, f64::NAN, 3.0, 2.0, 4.0];
        assert_eq!(percentile(&v, 0.5), 3.0);
        assert_eq!(percentile(&v, 0.99), 5.0);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert!(percentile(&[], 0.5).is_nan());
    }

    #[test]
    fn the_thread_clock_advances_with_work() {
        let Some(a) = thread_cpu_ns() else { return };
        let mut x = 0u64;
        for i in 0..5_000_000u64 {
            x = x.wrapping_mul(31).wrapping_add(i);
        }
        std::hint::black_box(x);
        let b = thread_cpu_ns().unwrap_or(0);
        assert!(b > a, "{a} -> {b}");
    }
}
