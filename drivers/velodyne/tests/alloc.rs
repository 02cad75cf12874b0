//! Zero allocations per packet in steady state, measured with a counting global allocator.

mod common;

use lidarflow_testkit::{allocations_in, CountingAllocator};

use common::PacketBuilder;
use lidarflow_velodyne::{
    Decoder, DecoderConfig, FrameInfo, FrameSink, Model, Point, PointSink, ReturnMode,
};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// A sink that writes into preallocated storage and recycles it on `finish`, as a node
/// writing into a loaned iceoryx2 sample does; with `offers_room` it also offers that
/// storage for in-place writes (`spare` / `commit`, the decoder's column path).
struct FixedSink {
    points: Vec<Point>,
    len: usize,
    offers_room: bool,
    frames: u64,
    last: Option<FrameInfo>,
}

impl PointSink for FixedSink {
    fn push(&mut self, point: Point) -> bool {
        let Some(slot) = self.points.get_mut(self.len) else {
            return false;
        };
        *slot = point;
        self.len += 1;
        true
    }

    fn spare(&mut self) -> &mut [Point] {
        if self.offers_room {
            &mut self.points[self.len..]
        } else {
            &mut []
        }
    }

    fn commit(&mut self, n: usize) {
        self.len += n;
    }
}

impl FrameSink for FixedSink {
    fn finish(&mut self, frame: &FrameInfo) {
        self.frames += 1;
        self.last = Some(*frame);
        self.len = 0;
    }
}

/// 600 rpm VLP-16 stream, mixed with position packets, a rejected look-alike and packets
/// whose product byte mismatches (warning path).
fn stream(dual: bool, packets: usize) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut az = 0u32;
    for i in 0..packets {
        // 480 counts per packet: 40 per block, or 80 per block pair in dual mode.
        let (mode, per_column) = if dual { (0x39, 80) } else { (0x37, 40) };
        let product = if i % 50 == 7 { 0x21 } else { 0x22 };
        let mut b = PacketBuilder::new(mode, product)
            .toh_us((i as u32) * 1_327)
            .all_channels(1_000 + (i % 500) as u16, 7);
        for block in 0..12 {
            let column = if dual { block / 2 } else { block } as u32;
            b = b.azimuth(block, ((az + per_column * column) % 36_000) as u16);
        }
        out.push(b.build());
        az = (az + 480) % 36_000;
        if i % 14 == 0 {
            out.push(vec![0u8; 512]);
        }
        if i % 100 == 3 {
            out.push(vec![0u8; 1212]);
        }
    }
    out
}

fn steady_state_allocations(config: DecoderConfig, dual: bool, offers_room: bool) -> (u64, u64) {
    let packets = stream(dual, 600);
    let mut decoder = Decoder::new(config).unwrap_or_else(|e| panic!("{e}"));
    let mut sink = FixedSink {
        points: vec![Point::default(); 40_000],
        len: 0,
        offers_room,
        frames: 0,
        last: None,
    };
    let (warm, steady) = packets.split_at(200);
    for (i, p) in warm.iter().enumerate() {
        decoder.push_packet(
            p,
            1_700_000_000_000_000_000 + i as u64 * 1_327_104,
            &mut sink,
        );
    }
    let _ = decoder.take_warning();
    let frames_before = sink.frames;
    let count = allocations_in(|| {
        for (i, p) in steady.iter().enumerate() {
            decoder.push_packet(
                p,
                1_700_000_000_300_000_000 + i as u64 * 1_327_104,
                &mut sink,
            );
            let _ = decoder.take_warning();
        }
        decoder.flush(&mut sink);
    });
    (count, sink.frames - frames_before)
}

#[test]
fn no_allocation_per_packet_in_steady_state() {
    for offers_room in [false, true] {
        let (count, frames) =
            steady_state_allocations(DecoderConfig::new(Model::Vlp16), false, offers_room);
        assert!(
            frames >= 4,
            "the measured stretch must close frames ({frames})"
        );
        assert_eq!(
            count, 0,
            "allocations while decoding 400 single-return packets (room offered: {offers_room})"
        );
    }

    let mut config = DecoderConfig::new(Model::Vlp16);
    config.fov_deg = Some((270.0, 90.0));
    config.cut_azimuth_deg = 180.0;
    config.return_mode = Some(ReturnMode::Dual);
    let (count, frames) = steady_state_allocations(config, true, true);
    assert!(frames >= 4, "{frames}");
    assert_eq!(
        count, 0,
        "allocations while decoding 400 dual-return packets"
    );

    // The counter works: a Vec allocates.
    assert!(allocations_in(|| drop(std::hint::black_box(vec![1u8; 10]))) >= 1);
}
