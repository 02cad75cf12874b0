//! Golden checks on the real captures in `shared/data/velodyne` (spec §3.1, data README).
//! Each test prints "SKIPPED: … not found" and passes when the folder is absent.

mod common;

use std::path::Path;

use common::{data_file, read_pcap, CollectSink};
use lidarflow_velodyne::{
    parse_position_packet, AzimuthInterpolation, Calibration, DataPacket, Decoder, DecoderConfig,
    FrameEnd, Model, PacketError, PacketOutcome, PpsStatus, Warning, RETURN_INDEX_STRONGEST,
};

/// Expected values read from a VeloView `.test` ground-truth file.
#[derive(Default, Debug)]
struct GroundTruth {
    frame_count: usize,
    /// (frame, point count)
    counts: Vec<(usize, usize)>,
    /// (frame, point index, [x, y, z] in VeloView's frame, intensity)
    points: Vec<(usize, usize, [f64; 3], u16)>,
}

fn read_ground_truth(path: &Path) -> GroundTruth {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut truth = GroundTruth::default();
    let mut frame = None;
    for line in text.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        let num = |i: usize| -> f64 {
            fields[i]
                .parse()
                .unwrap_or_else(|e| panic!("{line:?}: {e}"))
        };
        match fields.first() {
            Some(&"frame_count") => truth.frame_count = num(1) as usize,
            Some(&"frame") => frame = Some(num(1) as usize),
            Some(&"point_count") => {
                let f = frame.unwrap_or_else(|| panic!("point_count before frame"));
                let n = num(1) as usize;
                if !truth.counts.contains(&(f, n)) {
                    truth.counts.push((f, n));
                }
            }
            Some(&"point_values") => {
                let f = frame.unwrap_or_else(|| panic!("point_values before frame"));
                truth
                    .points
                    .push((f, num(1) as usize, [num(2), num(3), num(4)], num(5) as u16));
            }
            _ => {}
        }
    }
    truth
}

/// Decode a whole capture (data and position packets, by capture time) and flush.
fn decode_capture(decoder: &mut Decoder, pcap: &Path) -> CollectSink {
    let mut sink = CollectSink::default();
    for record in read_pcap(pcap) {
        decoder.push_packet(&record.payload, record.time_ns, &mut sink);
    }
    decoder.flush(&mut sink);
    sink
}

fn veloview_config(model: Model, xml: &Path) -> DecoderConfig {
    let text = std::fs::read_to_string(xml).unwrap_or_else(|e| panic!("{}: {e}", xml.display()));
    let calibration =
        Calibration::from_veloview_xml(&text).unwrap_or_else(|e| panic!("{}: {e}", xml.display()));
    DecoderConfig {
        calibration: Some(calibration),
        azimuth_interpolation: AzimuthInterpolation::VeloView2014,
        ..DecoderConfig::new(model)
    }
}

/// Compare decoded frames with VeloView's ground truth: frame count, point counts, sample
/// points to 1e-4 m (VeloView's frame: X = −y, Y = x, Z = z) and intensities.
fn check_against_ground_truth(sink: &CollectSink, truth: &GroundTruth) {
    assert_eq!(sink.frames.len(), truth.frame_count, "frame count");
    for &(frame, count) in &truth.counts {
        assert_eq!(
            sink.frames[frame].0.points, count,
            "points in frame {frame}"
        );
    }
    for &(frame, index, expected, intensity) in &truth.points {
        let p = sink.frames[frame].1[index];
        let got = [-f64::from(p.y), f64::from(p.x), f64::from(p.z)];
        for axis in 0..3 {
            assert!(
                (got[axis] - expected[axis]).abs() < 1e-4,
                "frame {frame} point {index}: got {got:?}, VeloView {expected:?}"
            );
        }
        assert_eq!(
            p.intensity, intensity,
            "frame {frame} point {index} intensity"
        );
    }
    // Partial first and last frames are flagged, the full ones are not.
    let last = sink.frames.len() - 1;
    for (i, (info, _)) in sink.frames.iter().enumerate() {
        assert_eq!(info.index, i as u64);
        assert_eq!(info.partial, i == 0 || i == last, "frame {i}: {info:?}");
    }
    assert!(sink.frames[0].0.started_mid_revolution);
    assert_eq!(sink.frames[last].0.end, FrameEnd::EndOfInput);
    assert!(sink.frames[1..last]
        .iter()
        .all(|(f, _)| f.end == FrameEnd::Cut && !f.started_mid_revolution));
}

#[test]
fn veloview_vlp16_1200rpm_ground_truth() {
    let (Some(pcap), Some(xml), Some(truth)) = (
        data_file("vlp16_1200rpm_50frames.pcap"),
        data_file("vlp16_veloview_calib.xml"),
        data_file("vlp16_1200rpm_50frames.groundtruth.test"),
    ) else {
        return;
    };
    let truth = read_ground_truth(&truth);
    // Spec §3.1: 52 frames; frame0 5736, frame2 13898, frame16 13860, frame51 274.
    assert_eq!(truth.frame_count, 52);
    assert_eq!(
        truth.counts,
        vec![(0, 5736), (2, 13898), (16, 13860), (51, 274)]
    );
    assert_eq!(truth.points.len(), 2);

    let mut decoder =
        Decoder::new(veloview_config(Model::Vlp16, &xml)).unwrap_or_else(|e| panic!("{e}"));
    let sink = decode_capture(&mut decoder, &pcap);
    check_against_ground_truth(&sink, &truth);

    let c = decoder.counters();
    assert_eq!(
        (c.data_packets, c.position_packets, c.rejected.total()),
        (1902, 367, 0)
    );
    // Early firmware: factory bytes 0x37 0x21 claim an HDL-32E. Warned once, every
    // packet counted, decoded as the configured VLP-16.
    assert_eq!(c.product_id_mismatches, 1902);
    assert_eq!(
        decoder.take_warning(),
        Some(Warning::ProductIdMismatch {
            configured: Model::Vlp16,
            expected_id: 0x22,
            packet_id: 0x21
        })
    );
    assert_eq!(
        decoder.take_warning(),
        None,
        "the mismatch is reported once"
    );
}

#[test]
fn veloview_hdl32e_monterey_ground_truth() {
    let (Some(pcap), Some(xml), Some(truth)) = (
        data_file("hdl32e_monterey_first100.pcap"),
        data_file("hdl32e_veloview_calib.xml"),
        data_file("hdl32e_monterey_first100.groundtruth.test"),
    ) else {
        return;
    };
    let truth = read_ground_truth(&truth);
    // Spec §3.1: 19 frames; frame0 27649, f2 49485, f8 49737, f11 49778, f18 396.
    assert_eq!(truth.frame_count, 19);
    assert_eq!(
        truth.counts,
        vec![(0, 27649), (2, 49485), (8, 49737), (11, 49778), (18, 396)]
    );
    assert_eq!(truth.points.len(), 4);

    let mut decoder =
        Decoder::new(veloview_config(Model::Hdl32e, &xml)).unwrap_or_else(|e| panic!("{e}"));
    let sink = decode_capture(&mut decoder, &pcap);
    check_against_ground_truth(&sink, &truth);
    let c = decoder.counters();
    assert_eq!(
        (c.data_packets, c.position_packets, c.rejected.total()),
        (2702, 299, 0)
    );
    assert_eq!(
        decoder.take_warning(),
        None,
        "HDL-32E packets carry the HDL-32E id"
    );
}

#[test]
fn gadomski_single_packet_values() {
    let Some(pcap) = data_file("vlp16_single_packet.pcap") else {
        return;
    };
    let records = read_pcap(&pcap);
    assert_eq!(records.len(), 1);
    let record = &records[0];
    assert_eq!(record.dst_port, 2368);
    let packet = DataPacket::parse(&record.payload).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(packet.azimuth_cdeg[0], 22_970, "block 0 azimuth 229.70°");
    assert_eq!(packet.azimuth_cdeg[11], 23_408, "block 11 azimuth 234.08°");
    assert_eq!(packet.toh_us, 2_467_108_343);
    let unit = Model::Vlp16.spec().distance_unit_m;
    let (d0, r0) = packet.channel(0, 0);
    assert!(
        (f64::from(d0) * unit - 6.524).abs() < 1e-9 && r0 == 4,
        "block 0 ch 0: {d0} {r0}"
    );
    let (d1, r1) = packet.channel(11, 28);
    assert!(
        (f64::from(d1) * unit - 51.470).abs() < 1e-9 && r1 == 9,
        "block 11 ch 28: {d1} {r1}"
    );

    // Through the decoder, built-in VLP-16 tables (with vertical beam offsets).
    let mut decoder =
        Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap_or_else(|e| panic!("{e}"));
    let mut sink = CollectSink::default();
    let outcome = decoder.push_packet(&record.payload, record.time_ns, &mut sink);
    let Some(frame) = decoder.flush(&mut sink) else {
        panic!("no frame from {outcome:?}")
    };
    let points = &sink.frames[0].1;
    assert_eq!(
        outcome,
        PacketOutcome::Points {
            points: points.len() as u32,
            frames_finished: 0
        }
    );
    assert!(frame.partial && frame.started_mid_revolution && frame.end == FrameEnd::EndOfInput);
    assert_eq!(decoder.take_warning(), None, "product 0x22 is the VLP-16's");

    // Block 0 channel 0 is laser 0 (−15°, ring 0), first in the packet, at the packet time.
    let p = points[0];
    let laser0 = Model::Vlp16.spec();
    let vo = laser0.vertical_offset_mm[0] / 1000.0;
    let w = laser0.elevation_deg[0].to_radians();
    let horizontal = 6.524 * w.cos();
    let z = 6.524 * w.sin() + vo;
    assert!(
        (f64::from(p.x).hypot(f64::from(p.y)) - horizontal).abs() < 1e-5,
        "{p:?}"
    );
    assert!((f64::from(p.z) - z).abs() < 1e-5, "{p:?}");
    assert!(
        common::angle_diff_deg(common::azimuth_deg(&p), 229.70).abs() < 1e-4,
        "{p:?}"
    );
    assert_eq!(
        (p.intensity, p.ring, p.return_index, p.time_offset_ns),
        (4, 0, RETURN_INDEX_STRONGEST, 0)
    );
    // Absolute time: the capture's hour plus 2467.108343 s past it.
    let hour_ns = record.time_ns - record.time_ns % 3_600_000_000_000;
    assert_eq!(frame.first_point_ns, hour_ns + 2_467_108_343_000);

    // Block 11 channel 28 is laser 12 (−3°), the firing 55.296·(22+1) + 2.304·12 µs later.
    let expected_ns = 55_296 * 23 + 2_304 * 12;
    let p = points
        .iter()
        .find(|p| p.time_offset_ns == expected_ns && p.intensity == 9)
        .unwrap_or_else(|| panic!("no point for block 11 channel 28"));
    let w = (-3.0f64).to_radians();
    let vo = laser0.vertical_offset_mm[12] / 1000.0;
    assert!(
        (f64::from(p.z) - (51.470 * w.sin() + vo)).abs() < 1e-4,
        "{p:?}"
    );
    // Interpolated azimuth of that firing lies between block 11 and the next block.
    let a = common::azimuth_deg(p);
    assert!(a > 234.08 && a < 234.08 + 0.4, "{a}");
}

#[test]
fn position_packet_is_parsed_and_never_taken_for_data() {
    let Some(pcap) = data_file("vlp16_position_packet.pcap") else {
        return;
    };
    let records = read_pcap(&pcap);
    assert_eq!(records.len(), 1);
    let record = &records[0];
    assert_eq!((record.dst_port, record.payload.len()), (8308, 512));
    let position = parse_position_packet(&record.payload).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(position.pps, PpsStatus::Locked);
    assert_eq!(position.toh_us, 2_467_110_195);
    assert!(!position.thermal_shutdown);
    assert_eq!(
        position.nmea,
        Some("$GPRMC,214106,A,3707.8178,N,12139.2690,W,010.3,188.2,230715,013.8,E,D*05")
    );

    let mut decoder =
        Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap_or_else(|e| panic!("{e}"));
    let mut sink = CollectSink::default();
    assert_eq!(
        decoder.push_packet(&record.payload, record.time_ns, &mut sink),
        PacketOutcome::Auxiliary
    );
    assert_eq!(decoder.flush(&mut sink), None);
    let c = decoder.counters();
    assert_eq!(
        (
            c.position_packets,
            c.data_packets,
            c.points,
            c.rejected.total()
        ),
        (1, 0, 0, 0)
    );
}

#[test]
fn the_1212_byte_look_alike_is_rejected_with_its_reason() {
    let Some(pcap) = data_file("not_velodyne_1212_byte_packet.pcap") else {
        return;
    };
    let records = read_pcap(&pcap);
    assert_eq!(records.len(), 1);
    assert_eq!(
        (records[0].dst_port, records[0].payload.len()),
        (2368, 1212)
    );
    let mut decoder =
        Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap_or_else(|e| panic!("{e}"));
    let mut sink = CollectSink::default();
    let outcome = decoder.push_packet(&records[0].payload, records[0].time_ns, &mut sink);
    assert_eq!(
        outcome,
        PacketOutcome::Rejected(PacketError::WrongLength { len: 1212 })
    );
    assert_eq!(
        outcome_message(outcome),
        "payload is 1212 bytes, expected 1206 (data) or 512 (position)"
    );
    let c = decoder.counters();
    assert_eq!(
        (c.rejected.wrong_length, c.rejected.total(), c.data_packets),
        (1, 1, 0)
    );
    assert_eq!(decoder.flush(&mut sink), None);
}

fn outcome_message(outcome: PacketOutcome) -> String {
    match outcome {
        PacketOutcome::Rejected(e) => e.to_string(),
        other => format!("{other:?}"),
    }
}

#[test]
fn vlp16_strongest_2018_decodes_with_one_wrap() {
    let Some(pcap) = data_file("vlp16_strongest_2018.pcap") else {
        return;
    };
    let mut decoder =
        Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap_or_else(|e| panic!("{e}"));
    let sink = decode_capture(&mut decoder, &pcap);
    let c = *decoder.counters();
    assert_eq!(
        (c.data_packets, c.rejected.total(), c.azimuth_jumps),
        (84, 0, 0)
    );
    assert_eq!(decoder.take_warning(), None);
    // One azimuth wrap: a partial frame before it, a partial frame after it.
    assert_eq!(sink.frames.len(), 2);
    let (first, second) = (&sink.frames[0], &sink.frames[1]);
    assert!(first.0.partial && first.0.end == FrameEnd::Cut && first.0.started_mid_revolution);
    assert!(
        second.0.partial
            && second.0.end == FrameEnd::EndOfInput
            && !second.0.started_mid_revolution
    );
    assert_eq!(first.0.points + second.0.points, c.points as usize);
    assert_eq!(c.points + c.zero_range_points, 84 * 384);
    // The wrap: the first frame ends just below 360°, the second starts just above 0°.
    let end = common::azimuth_deg(first.1.last().unwrap_or_else(|| panic!("empty")));
    let start = common::azimuth_deg(&second.1[0]);
    assert!(end > 359.0 && start < 1.0, "{end} {start}");
    // Times within a frame never decrease, and frames follow each other.
    for (info, points) in &sink.frames {
        assert!(points
            .windows(2)
            .all(|w| w[0].time_offset_ns <= w[1].time_offset_ns));
        let span = u64::from(points.last().map_or(0, |p| p.time_offset_ns));
        assert_eq!(info.first_point_ns + span, info.last_point_ns);
    }
    assert!(second.0.first_point_ns > first.0.last_point_ns);
}

/// Points of the velodyne_decoder package (PyPI 3.1.0, `ScanDecoder`, model VLP16, default
/// calibration, ranges 0..1000 m) for single packets of `vlp16_strongest_2018.pcap`:
/// (packet, point index within the packet, [x, y, z] m, intensity, ring). Its azimuths
/// go through a 0.01° lookup table (≤ 0.005° rounding, 0.4 mm at 5 m) and it derives the
/// vertical offsets as 41.91 mm · tan(−ω) instead of the manual's 0.1 mm table.
const VELODYNE_DECODER_POINTS: [(usize, usize, [f64; 3], u16, u8); 7] = [
    (0, 0, [-2.700466, 3.749804, -1.226961], 48, 0),
    (0, 1, [-2.688308, 3.734295, 0.079584], 23, 8),
    (0, 200, [-2.602473, 3.960377, 0.743935], 45, 12),
    (26, 10, [4.112930, 0.105547, -0.356287], 31, 5),
    (26, 370, [4.755312, -0.256706, 0.579583], 42, 11),
    (50, 100, [-1.698151, -3.726252, 0.641940], 76, 12),
    (83, 362, [0.548324, 5.445399, 1.455239], 21, 15),
];

#[test]
fn vlp16_strongest_2018_agrees_with_velodyne_decoder() {
    let Some(pcap) = data_file("vlp16_strongest_2018.pcap") else {
        return;
    };
    let records = read_pcap(&pcap);
    let mut decoder =
        Decoder::new(DecoderConfig::new(Model::Vlp16)).unwrap_or_else(|e| panic!("{e}"));
    for &(packet, index, expected, intensity, ring) in &VELODYNE_DECODER_POINTS {
        // One packet at a time, as the reference was produced.
        let mut sink = CollectSink::default();
        decoder.push_packet(&records[packet].payload, records[packet].time_ns, &mut sink);
        decoder.flush(&mut sink);
        let points: Vec<_> = sink.frames.into_iter().flat_map(|(_, p)| p).collect();
        let p = points[index];
        let got = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
        for axis in 0..3 {
            assert!(
                (got[axis] - expected[axis]).abs() < 1e-3,
                "packet {packet} point {index}: {got:?} vs {expected:?}"
            );
        }
        assert_eq!(
            (p.intensity, p.ring),
            (intensity, ring),
            "packet {packet} point {index}"
        );
    }
}
