//! Any bytes through the decoder (every model, both interpolations, a field-of-view
//! window, a sink with and without room: the column path and the per-point one) and
//! the position-packet parser: must never panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use lidarflow_velodyne::{
    parse_position_packet, AzimuthInterpolation, Decoder, DecoderConfig, FrameInfo, FrameSink,
    Point, PointSink, ReturnMode, ALL_MODELS,
};

struct CountSink {
    points: usize,
    /// Offered as `spare` when not empty (reused: only the count matters).
    room: Vec<Point>,
}

fn assert_finite(point: &Point) {
    assert!(point.x.is_finite() && point.y.is_finite() && point.z.is_finite());
}

impl PointSink for CountSink {
    fn push(&mut self, point: Point) -> bool {
        assert_finite(&point);
        self.points += 1;
        self.points < 100_000
    }

    fn spare(&mut self) -> &mut [Point] {
        &mut self.room
    }

    fn commit(&mut self, n: usize) {
        assert!(n <= self.room.len());
        self.room[..n].iter().for_each(assert_finite);
        self.points += n;
    }
}

impl FrameSink for CountSink {
    fn finish(&mut self, _frame: &FrameInfo) {
        self.points = 0;
    }
}

fuzz_target!(|data: &[u8]| {
    // First byte picks the configuration, the next eight the host time; the rest is the
    // payload, also fed split in two to exercise frame state across packets.
    let Some((&selector, rest)) = data.split_first() else {
        return;
    };
    let (time, payload) = rest.split_at(rest.len().min(8));
    let mut host = [0u8; 8];
    host[..time.len()].copy_from_slice(time);
    let host_ns = u64::from_le_bytes(host);
    let mut config = DecoderConfig::new(ALL_MODELS[usize::from(selector % 4)]);
    if selector & 0x04 != 0 {
        config.azimuth_interpolation = AzimuthInterpolation::VeloView2014;
    }
    if selector & 0x08 != 0 {
        config.fov_deg = Some((300.0, 60.0));
        config.cut_azimuth_deg = 180.0;
    }
    if selector & 0x10 != 0 {
        config.return_mode = Some(ReturnMode::Dual);
    }
    let Ok(mut decoder) = Decoder::new(config) else {
        return;
    };
    let room = if selector & 0x20 != 0 { 64 } else { 0 };
    let mut sink = CountSink {
        points: 0,
        room: vec![Point::default(); room],
    };
    let _ = parse_position_packet(payload);
    decoder.push_packet(payload, host_ns, &mut sink);
    decoder.push_packet(payload, host_ns.wrapping_add(1_327_104), &mut sink);
    decoder.flush(&mut sink);
    while decoder.take_warning().is_some() {}
});
