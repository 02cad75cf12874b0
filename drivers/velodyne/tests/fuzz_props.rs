//! Random bytes of random lengths through `push_packet`: never a panic, every payload is
//! accounted for exactly once, and a sink with room (the column path) sees what a
//! push-only sink sees.

mod common;

use common::{bits, CollectSink, PacketBuilder, RoomSink};
use lidarflow_velodyne::{
    parse_position_packet, AzimuthInterpolation, Calibration, Decoder, DecoderConfig,
    PacketOutcome, ReturnMode, ALL_MODELS,
};

/// xorshift64*: a small deterministic PRNG (no extra dependency).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn fill(&mut self, bytes: &mut [u8]) {
        for b in bytes {
            *b = self.next() as u8;
        }
    }
}

fn configs() -> Vec<DecoderConfig> {
    let mut out = Vec::new();
    for model in ALL_MODELS {
        out.push(DecoderConfig::new(model));
        out.push(DecoderConfig {
            return_mode: Some(ReturnMode::Dual),
            cut_azimuth_deg: 123.4,
            fov_deg: Some((300.0, 20.0)),
            min_range_m: 1.0,
            max_range_m: 80.0,
            max_frame_span_ns: 1,
            azimuth_interpolation: AzimuthInterpolation::VeloView2014,
            calibration: Some(Calibration::builtin(model)),
            ..DecoderConfig::new(model)
        });
    }
    out
}

/// A payload that is random, or a valid header with random contents, or a valid packet
/// with a few corrupted bytes, with lengths around the interesting ones.
fn payload(rng: &mut Rng) -> Vec<u8> {
    match rng.below(6) {
        0 => {
            let mut p = vec![0u8; rng.below(1500) as usize];
            rng.fill(&mut p);
            p
        }
        1 => {
            let len = [1205, 1206, 1207, 511, 512, 513, 1212, 0][rng.below(8) as usize];
            let mut p = vec![0u8; len];
            rng.fill(&mut p);
            p
        }
        2 | 3 => {
            // Valid flags, random azimuths/returns/timestamp/factory bytes.
            let mut p = PacketBuilder::new(0x37, 0x22).build();
            let flags: Vec<[u8; 2]> = (0..12).map(|b| [p[b * 100], p[b * 100 + 1]]).collect();
            rng.fill(&mut p);
            for (b, f) in flags.iter().enumerate() {
                p[b * 100..b * 100 + 2].copy_from_slice(f);
                if rng.below(4) != 0 {
                    let az = (rng.below(36_001)) as u16;
                    p[b * 100 + 2..b * 100 + 4].copy_from_slice(&az.to_le_bytes());
                }
            }
            if rng.below(2) == 0 {
                p[1200..1204].copy_from_slice(&((rng.next() % 3_600_000_000) as u32).to_le_bytes());
            }
            p[1204] = [0x37, 0x38, 0x39, rng.next() as u8][rng.below(4) as usize];
            p
        }
        _ => {
            // A plausible rotating packet with a few flipped bytes.
            let start = rng.below(36_000) as u32;
            let mut p = PacketBuilder::new([0x37, 0x38, 0x39][rng.below(3) as usize], 0x22)
                .azimuths(start, rng.below(200) as u32)
                .all_channels(rng.next() as u16, rng.next() as u8)
                .toh_us((rng.next() % 3_600_000_000) as u32)
                .build();
            for _ in 0..rng.below(4) {
                let i = rng.below(p.len() as u64) as usize;
                p[i] = rng.next() as u8;
            }
            p
        }
    }
}

#[test]
fn random_payloads_never_panic_and_are_all_counted() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    for config in configs() {
        let mut decoder = Decoder::new(config.clone()).unwrap_or_else(|e| panic!("{e}"));
        let mut sink = CollectSink {
            capacity: Some(5_000),
            ..CollectSink::default()
        };
        let mut by_column = Decoder::new(config.clone()).unwrap_or_else(|e| panic!("{e}"));
        let mut room = RoomSink::new(5_000);
        let mut pushed = 0u64;
        for _ in 0..2_000 {
            let p = payload(&mut rng);
            let host_ns = match rng.below(4) {
                0 => 0,
                1 => u64::MAX - rng.below(1_000_000),
                _ => 1_700_000_000_000_000_000 + rng.below(10_000_000_000),
            };
            let outcome = decoder.push_packet(&p, host_ns, &mut sink);
            assert_eq!(by_column.push_packet(&p, host_ns, &mut room), outcome);
            pushed += 1;
            if let PacketOutcome::Points { points, .. } = outcome {
                assert!(points <= 384 * 2);
            }
            let _ = parse_position_packet(&p);
            if rng.below(300) == 0 {
                decoder.flush(&mut sink);
                by_column.flush(&mut room);
            }
            while decoder.take_warning().is_some() {}
            while by_column.take_warning().is_some() {}
        }
        decoder.flush(&mut sink);
        by_column.flush(&mut room);
        assert_eq!(by_column.counters(), decoder.counters());
        assert_eq!(room.frames.len(), sink.frames.len(), "{:?}", config.model);
        for ((info_room, room), (info_push, push)) in room.frames.iter().zip(&sink.frames) {
            assert_eq!(info_room, info_push, "{:?}", config.model);
            assert_eq!(bits(room), bits(push), "{:?}", config.model);
        }
        let c = decoder.counters();
        assert_eq!(
            c.data_packets + c.position_packets + c.rejected.total(),
            pushed,
            "{:?}",
            config.model
        );
        // The generator reaches every stage: decoding, rejection, frames.
        assert!(
            c.data_packets > 500 && c.rejected.total() > 100 && c.position_packets > 0,
            "{c:?}"
        );
        assert!(c.points > 0 && c.frames > 0, "{c:?}");
        for (info, points) in &sink.frames {
            assert!(info.first_point_ns <= info.last_point_ns);
            for p in points {
                assert!(
                    p.x.is_finite() && p.y.is_finite() && p.z.is_finite(),
                    "{p:?}"
                );
                assert!(
                    u64::from(p.time_offset_ns) <= info.last_point_ns - info.first_point_ns
                        || info.overflow_points > 0
                );
            }
        }
    }
}
