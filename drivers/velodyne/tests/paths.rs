//! A sink that offers room (`spare` / `commit`, as a loaned iceoryx2 sample does) gets
//! single-return columns decoded a column at a time; a sink that only takes `push` gets
//! them point by point. Both must see the same frames, the same points bit for bit and
//! the same counters, on synthetic streams and on the real captures.

mod common;

use common::{bits, data_dir, read_pcap, CollectSink, PacketBuilder, RoomSink};
use lidarflow_velodyne::{AzimuthInterpolation, Decoder, DecoderConfig, Model, Mount};

/// Decodes `packets` into a push-only sink and into a room sink, both refusing points
/// beyond `capacity` per frame, and asserts they agree; returns the points compared.
fn assert_paths_agree(
    config: &DecoderConfig,
    packets: &[(u64, Vec<u8>)],
    capacity: usize,
) -> usize {
    let new = || Decoder::new(config.clone()).unwrap_or_else(|e| panic!("{e}"));
    let (mut by_point, mut by_column) = (new(), new());
    let mut push_sink = CollectSink {
        capacity: Some(capacity),
        ..CollectSink::default()
    };
    let mut room_sink = RoomSink::new(capacity);
    for (time_ns, payload) in packets {
        let a = by_point.push_packet(payload, *time_ns, &mut push_sink);
        let b = by_column.push_packet(payload, *time_ns, &mut room_sink);
        assert_eq!(a, b, "outcome of the packet at {time_ns}");
    }
    by_point.flush(&mut push_sink);
    by_column.flush(&mut room_sink);
    assert_eq!(by_point.counters(), by_column.counters());
    assert_eq!(push_sink.frames.len(), room_sink.frames.len());
    let mut points = 0;
    for ((info_a, a), (info_b, b)) in push_sink.frames.iter().zip(&room_sink.frames) {
        assert_eq!(info_a, info_b);
        assert_eq!(bits(a), bits(b), "frame {}", info_a.index);
        points += a.len();
    }
    points
}

/// Two revolutions at an uneven rate with a jump, ranges varying per channel (some 0,
/// some beyond the range limits), single return.
fn stream() -> Vec<(u64, Vec<u8>)> {
    let mut out = Vec::new();
    let mut az = 35_000u32;
    for i in 0..170u32 {
        let step = 40 + (i % 5) * 4;
        let mut b = PacketBuilder::new(0x37, 0x22).toh_us(i * 1_327);
        for block in 0..12 {
            b = b.azimuth(block, ((az + step * block as u32) % 36_000) as u16);
            for channel in 0..32 {
                let raw = (i * 53 + block as u32 * 17 + channel as u32 * 997) % 65_000;
                let raw = if (i + channel as u32).is_multiple_of(13) {
                    0
                } else {
                    raw as u16
                };
                b = b.channel(block, channel, raw, (channel * 5 + i as usize) as u8);
            }
        }
        out.push((
            1_700_000_000_000_000_000 + u64::from(i) * 1_327_104,
            b.build(),
        ));
        az = (az + 12 * step) % 36_000;
        if i == 100 {
            az = (az + 12_000) % 36_000;
        }
    }
    out
}

#[test]
fn room_and_push_sinks_get_the_same_points_on_synthetic_streams() {
    let packets = stream();
    for model in [Model::Vlp16, Model::PuckHiRes, Model::Vlp32c, Model::Hdl32e] {
        for interpolation in [
            AzimuthInterpolation::PerFiring,
            AzimuthInterpolation::VeloView2014,
        ] {
            for mount in [
                None,
                Some(Mount::from_rpy_deg([1.0, -2.0, 30.0], [0.1, 0.2, 1.5])),
            ] {
                let mut config = DecoderConfig::new(model);
                config.azimuth_interpolation = interpolation;
                config.min_range_m = 0.9;
                config.max_range_m = 90.0;
                config.mount = mount;
                let what = format!("{model:?} {interpolation:?} mount {}", mount.is_some());
                // Room for every point, and room that runs out mid-column (overflow).
                let all = assert_paths_agree(&config, &packets, 100_000);
                assert!(all > 20_000, "{what}: {all} points");
                let some = assert_paths_agree(&config, &packets, 5_001);
                assert!(some < all, "{what}: the small room overflowed");
            }
        }
    }
}

#[test]
fn room_and_push_sinks_get_the_same_points_on_the_real_captures() {
    let Some(dir) = data_dir() else {
        return; // the captures are not in a clone of the repository: said above
    };
    for (name, model) in [
        ("vlp16_1200rpm_50frames.pcap", Model::Vlp16),
        ("vlp16_strongest_2018.pcap", Model::Vlp16),
        ("hdl32e_monterey_first100.pcap", Model::Hdl32e),
    ] {
        let path = dir.join(name);
        assert!(
            path.is_file(),
            "{} is missing from the capture folder",
            path.display()
        );
        let packets: Vec<(u64, Vec<u8>)> = read_pcap(&path)
            .into_iter()
            .map(|r| (r.time_ns, r.payload))
            .collect();
        let points = assert_paths_agree(&DecoderConfig::new(model), &packets, 200_000);
        assert!(points > 30_000, "{name}: {points} points");
        println!("{name}: {points} points agree");
    }
}
