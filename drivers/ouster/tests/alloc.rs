//! Zero allocations per packet in steady state, measured with a counting global allocator.
#![allow(clippy::unwrap_used)]

mod common;

use lidarflow_testkit::{allocations_in, CountingAllocator};

use common::synth::{self, frame_packets};
use lidarflow_ouster::{
    Decoder, DecoderConfig, FrameFields, FrameInfo, FrameSink, Point, PointSink, Profile,
    SensorInfo,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// Writes into preallocated storage and recycles it on `finish`, as a node writing into
/// a loaned iceoryx2 sample does; reads the fields too.
struct FixedSink {
    points: Vec<Point>,
    frames: u64,
    range_sum: u64,
}

impl PointSink for FixedSink {
    fn push(&mut self, point: Point) -> bool {
        if self.points.len() == self.points.capacity() {
            return false;
        }
        self.points.push(point);
        true
    }

    fn push_slice(&mut self, points: &[Point]) -> usize {
        let n = points.len().min(self.points.capacity() - self.points.len());
        self.points.extend_from_slice(&points[..n]);
        n
    }
}

impl FrameSink for FixedSink {
    fn fields(&mut self, fields: &FrameFields, _frame: &FrameInfo) {
        self.range_sum += fields.value(lidarflow_ouster::Field::Range, 3, 100) as u64;
    }

    fn finish(&mut self, _frame: &FrameInfo) {
        self.frames += 1;
        self.points.clear();
    }
}

/// Ten frames with packets reordered across frame boundaries, a lost packet, a late
/// duplicate, a corrupted CRC, IMU packets and a foreign datagram.
fn stream(info: &SensorInfo, crc: bool) -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = Vec::new();
    for k in 0..10u64 {
        let mut frame = frame_packets(info, 65_530 + k as u32, k, crc);
        if k % 3 == 1 {
            frame.remove(7);
        }
        if k % 4 == 2 {
            frame.swap(0, 5);
        }
        if crc && k == 5 {
            frame[3][200] ^= 1;
        }
        let last = frame.pop().unwrap();
        let insert_at = out.len().saturating_sub(1);
        out.extend(frame);
        out.insert(insert_at.max(1), last); // last packet of this frame a little early/late
        out.push(vec![0u8; 48]);
        out.push(vec![1u8; 1206]);
    }
    out
}

fn steady_state_allocations(info: &SensorInfo, crc: bool) -> (u64, u64) {
    let packets = stream(info, crc);
    let mut decoder = Decoder::new(info, DecoderConfig::default()).unwrap();
    let mut sink = FixedSink {
        points: Vec::with_capacity(200_000),
        frames: 0,
        range_sum: 0,
    };
    let (warm, steady) = packets.split_at(packets.len() / 3);
    for (i, p) in warm.iter().enumerate() {
        decoder.push_packet(p, i as u64, &mut sink);
    }
    while decoder.take_warning().is_some() {}
    let frames_before = sink.frames;
    let count = allocations_in(|| {
        for (i, p) in steady.iter().enumerate() {
            decoder.push_packet(p, i as u64, &mut sink);
            while decoder.take_warning().is_some() {}
        }
        decoder.flush(&mut sink);
    });
    (count, sink.frames - frames_before)
}

#[test]
fn no_allocation_per_packet_in_steady_state() {
    for (profile, h, firmware) in [
        (Profile::Rng19Rfl8Sig16Nir16, 128, "v2.3.0"),
        (Profile::Rng19Rfl8Sig16Nir16Dual, 32, "v3.0.2"),
        (Profile::Legacy, 64, "v2.1.1"),
        (Profile::FusaRng15Rfl8Nir8Dual, 16, "v3.1.0"),
    ] {
        let info =
            SensorInfo::from_json(&synth::metadata(profile, h, "1024x10", (0, 1023), firmware))
                .unwrap();
        let crc = firmware.starts_with("v3") && profile != Profile::FusaRng15Rfl8Nir8Dual;
        let (count, frames) = steady_state_allocations(&info, crc);
        assert!(
            frames >= 5,
            "{profile}: the measured stretch must close frames ({frames})"
        );
        assert_eq!(count, 0, "{profile}: allocations while decoding");
    }
    // The counter works: a Vec allocates.
    assert!(allocations_in(|| drop(std::hint::black_box(vec![1u8; 10]))) >= 1);
}
