//! The decoder's per-point loop runs under `lidarflow_cloud::simd::run` (AVX2 or NEON
//! when the CPU has it): its points must be the baseline build's, bit for bit, on the
//! column path (single return into a sink with room) and the per-point one (dual).

mod common;

use common::{bits, PacketBuilder, RoomSink};
use lidarflow_velodyne::{AzimuthInterpolation, Counters, Decoder, DecoderConfig, Model};

/// Two revolutions at an uneven rate, with a field-of-view jump, ranges and
/// reflectivities varying per channel and packet; single (0x37) or dual (0x39) return.
fn stream(dual: bool) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut az = 1_234u32;
    for i in 0..160u32 {
        let (mode, per_column) = if dual { (0x39, 80) } else { (0x37, 40) };
        let step = per_column + (i % 7) * 3;
        let mut b = PacketBuilder::new(mode, 0x22).toh_us(i * 1_327 + (i % 3));
        for block in 0..12 {
            let column = if dual { block / 2 } else { block } as u32;
            b = b.azimuth(block, ((az + step * column) % 36_000) as u16);
            for channel in 0..32 {
                let raw = 300 + ((i * 37 + block as u32 * 11 + channel as u32 * 101) % 40_000);
                let raw = if (i + channel as u32).is_multiple_of(29) {
                    0
                } else {
                    raw as u16
                };
                let second = if dual && block % 2 == 1 && channel % 4 == 0 {
                    raw / 2
                } else {
                    raw
                };
                b = b.channel(block, channel, second, (channel * 7 + i as usize) as u8);
            }
        }
        out.push(b.build());
        az = (az + 12 * step / if dual { 2 } else { 1 }) % 36_000;
        if i == 90 {
            az = (az + 9_000) % 36_000; // a jump, as at the edge of a limited field of view
        }
    }
    out
}

fn decode(config: &DecoderConfig, packets: &[Vec<u8>], baseline: bool) -> (RoomSink, Counters) {
    lidarflow_cloud::simd::force_baseline(baseline);
    let mut decoder = Decoder::new(config.clone()).unwrap_or_else(|e| panic!("{e}"));
    let mut sink = RoomSink::new(100_000);
    for (i, p) in packets.iter().enumerate() {
        decoder.push_packet(
            p,
            1_700_000_000_000_000_000 + i as u64 * 1_327_104,
            &mut sink,
        );
    }
    decoder.flush(&mut sink);
    lidarflow_cloud::simd::force_baseline(false);
    (sink, *decoder.counters())
}

#[test]
fn the_dispatched_decoder_gives_the_baseline_points_bit_for_bit() {
    // On a CPU without AVX2 (or NEON) this compares the baseline with itself: say which.
    println!("comparing {} with baseline", lidarflow_cloud::simd::level());
    for model in [Model::Vlp16, Model::Vlp32c, Model::Hdl32e] {
        for interpolation in [
            AzimuthInterpolation::PerFiring,
            AzimuthInterpolation::VeloView2014,
        ] {
            for dual in [false, true] {
                let mut config = DecoderConfig::new(model);
                config.azimuth_interpolation = interpolation;
                let packets = stream(dual);
                let (fast, fast_counters) = decode(&config, &packets, false);
                let (base, base_counters) = decode(&config, &packets, true);
                assert_eq!(fast_counters, base_counters);
                let what = format!("{model:?} {interpolation:?} dual {dual}");
                assert!(fast.frames.len() >= 2, "{what}");
                assert_eq!(fast.frames.len(), base.frames.len(), "{what}");
                let mut points = 0;
                for ((fast_info, fast), (base_info, base)) in fast.frames.iter().zip(&base.frames) {
                    assert_eq!(fast_info, base_info, "{what}");
                    assert_eq!(bits(fast), bits(base), "{what}");
                    points += fast.len();
                }
                assert!(points > 10_000, "{what}: {points} points");
            }
        }
    }
}
