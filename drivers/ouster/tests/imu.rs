//! IMU packets: exact unit conversions, errors instead of panics, no allocation, and the
//! real OS2-128 capture's IMU packets making physical sense.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{data_dir, load};
use lidarflow_ouster::{
    decode_imu, imu_in_sensor_frame, ImuError, ImuPacket, ImuSample, IMU_PACKET_BYTES,
    STANDARD_GRAVITY_MPS2,
};
use lidarflow_testkit::{allocations_in, CountingAllocator};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// A legacy IMU packet with these fields, laid out as spec §2.8 says.
fn packet(ts: [u64; 3], accel_g: [f32; 3], gyro_deg_per_s: [f32; 3]) -> [u8; 48] {
    let mut out = [0u8; 48];
    for (i, t) in ts.iter().enumerate() {
        out[8 * i..8 * i + 8].copy_from_slice(&t.to_le_bytes());
    }
    for (i, v) in accel_g.iter().chain(&gyro_deg_per_s).enumerate() {
        out[24 + 4 * i..28 + 4 * i].copy_from_slice(&v.to_le_bytes());
    }
    out
}

#[test]
fn a_hand_built_packet_decodes_with_exact_unit_conversions() {
    let bytes = packet(
        [1_000, 2_000_000_123, u64::MAX - 7],
        [0.5, -0.25, 1.0],
        [90.0, -180.0, 0.0],
    );
    let raw = ImuPacket::parse(&bytes).unwrap();
    assert_eq!(
        (raw.sys_ns, raw.accel_ns, raw.gyro_ns),
        (1_000, 2_000_000_123, u64::MAX - 7)
    );
    let s = decode_imu(&bytes).unwrap();
    assert_eq!(s.stamp_ns, 2_000_000_123, "stamp = accelerometer read time");
    assert_eq!(s.gyro_stamp_ns, u64::MAX - 7);
    let g = STANDARD_GRAVITY_MPS2;
    assert_eq!(g, 9.80665);
    assert_eq!(
        s.accel_mps2,
        [(0.5 * g) as f32, (-0.25 * g) as f32, 9.80665_f32]
    );
    assert_eq!(
        s.gyro_radps,
        [std::f32::consts::FRAC_PI_2, -std::f32::consts::PI, 0.0]
    );
    // A value that is not a short binary fraction: one rounding, from f64.
    let s = decode_imu(&packet([0; 3], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0])).unwrap();
    assert_eq!(s.accel_mps2[0], (f64::from(0.1f32) * 9.80665) as f32);
    assert_eq!(s.gyro_radps[0], 1f64.to_radians() as f32);
}

#[test]
fn wrong_lengths_and_non_finite_values_are_errors() {
    let good = packet([1, 2, 3], [0.0, 0.0, 1.0], [0.0; 3]);
    for len in [0, 1, 24, 47, 49, 64, 1500] {
        let mut v = vec![0u8; len];
        let n = len.min(48);
        v[..n].copy_from_slice(&good[..n]);
        assert_eq!(decode_imu(&v), Err(ImuError::WrongLength { found: len }));
        assert_eq!(
            ImuPacket::parse(&v),
            Err(ImuError::WrongLength { found: len })
        );
    }
    for field in 0..6 {
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let mut v = [0.0f32; 6];
            v[field] = bad;
            let bytes = packet([1, 2, 3], [v[0], v[1], v[2]], [v[3], v[4], v[5]]);
            assert_eq!(
                decode_imu(&bytes),
                Err(ImuError::NonFinite),
                "{field} {bad}"
            );
            // The raw fields are still readable, for diagnostics.
            assert!(ImuPacket::parse(&bytes).is_ok());
        }
    }
    // Finite in g but not in m/s² as an f32.
    let bytes = packet([0; 3], [f32::MAX, 0.0, 0.0], [0.0; 3]);
    assert_eq!(decode_imu(&bytes), Err(ImuError::NonFinite));
    // The error says what is wrong, in one line.
    assert_eq!(
        ImuError::WrongLength { found: 47 }.to_string(),
        "IMU payload is 47 bytes; legacy IMU packets are 48 bytes"
    );
}

#[test]
fn random_bytes_never_panic() {
    // splitmix64: deterministic, so a failure reproduces.
    let mut state = 0x1D5E_ED00_u64;
    let mut next = || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    };
    let mut buf = [0u8; 100];
    let (mut ok, mut non_finite, mut wrong_length) = (0, 0, 0);
    for i in 0..200_000u32 {
        for b in buf.iter_mut() {
            *b = next() as u8;
        }
        // Mostly 48 bytes (the interesting case), sometimes any length up to 100.
        let len = if i % 4 == 0 {
            (next() % 101) as usize
        } else {
            IMU_PACKET_BYTES
        };
        match decode_imu(&buf[..len]) {
            Ok(s) => {
                assert!(s.is_finite());
                ok += 1;
            }
            Err(ImuError::NonFinite) => non_finite += 1,
            Err(ImuError::WrongLength { found }) => {
                assert_eq!(found, len);
                assert_ne!(len, IMU_PACKET_BYTES);
                wrong_length += 1;
            }
        }
    }
    println!("random payloads: {ok} decoded, {non_finite} non-finite, {wrong_length} wrong length");
    assert!(ok > 0 && non_finite > 0 && wrong_length > 0);
}

#[test]
fn decoding_allocates_nothing() {
    let packets: Vec<[u8; 48]> = (0..1000u64)
        .map(|k| {
            packet(
                [k, k * 10_000_000, k * 10_000_000 + 5],
                [0.01 * k as f32, -0.02, 1.0],
                [0.5, -0.5, k as f32],
            )
        })
        .collect();
    let mut sum = 0.0f32;
    let allocations = allocations_in(|| {
        for p in &packets {
            let s = decode_imu(p).unwrap();
            let s = imu_in_sensor_frame(&s, &lidarflow_ouster::DEFAULT_IMU_TO_SENSOR);
            sum += s.accel_mps2[2] + s.gyro_radps[2];
        }
        let _ = decode_imu(&packets[0][..47]);
    });
    assert!(sum.is_finite());
    assert_eq!(allocations, 0, "allocations for {} packets", packets.len());
}

/// The accelerometer's documented output rate, Hz (10 IMU packets per 64 lidar packets
/// at 1024x10, spec §2.8).
const IMU_RATE_HZ: f64 = 100.0;

#[test]
fn the_real_os2_capture_imu_packets_make_physical_sense() {
    let Some(dir) = data_dir() else { return };
    let capture = load(&dir, "os2-128_single_RNG19_fw2.3.0_1024x10");
    assert_eq!(capture.info.udp_port_imu, Some(7503));
    let samples: Vec<ImuSample> = capture
        .datagrams
        .iter()
        .filter(|d| d.dst_port == 7503)
        .map(|d| decode_imu(&d.payload).unwrap())
        .collect();
    let n = samples.len();
    assert_eq!(n, 10, "IMU packets in the capture");
    // The metadata's rotation is the identity: the IMU axes are the sensor frame's.
    let t = capture.info.imu_to_sensor_transform;
    for s in &samples {
        assert_eq!(imu_in_sensor_frame(s, &t), *s);
    }

    let norm = |v: [f32; 3]| v.iter().map(|x| f64::from(*x).powi(2)).sum::<f64>().sqrt();
    let mean_accel: [f64; 3] = std::array::from_fn(|i| {
        samples
            .iter()
            .map(|s| f64::from(s.accel_mps2[i]))
            .sum::<f64>()
            / n as f64
    });
    let magnitudes: Vec<f64> = samples.iter().map(|s| norm(s.accel_mps2)).collect();
    let mean_magnitude = magnitudes.iter().sum::<f64>() / n as f64;
    let magnitude_sd = (magnitudes
        .iter()
        .map(|m| (m - mean_magnitude).powi(2))
        .sum::<f64>()
        / (n - 1) as f64)
        .sqrt();
    let mean_of_vector = mean_accel.iter().map(|a| a * a).sum::<f64>().sqrt();
    let max_gyro_deg_s = samples
        .iter()
        .map(|s| norm(s.gyro_radps).to_degrees())
        .fold(0.0, f64::max);
    let mean_gyro_deg_s: [f64; 3] = std::array::from_fn(|i| {
        samples
            .iter()
            .map(|s| f64::from(s.gyro_radps[i]).to_degrees())
            .sum::<f64>()
            / n as f64
    });
    let span_ns = samples[n - 1].stamp_ns - samples[0].stamp_ns;
    let rate_hz = (n - 1) as f64 / (span_ns as f64 * 1e-9);
    let gyro_span_ns = samples[n - 1].gyro_stamp_ns - samples[0].gyro_stamp_ns;
    let gyro_rate_hz = (n - 1) as f64 / (gyro_span_ns as f64 * 1e-9);
    println!(
        "os2-128 IMU, {n} samples: mean accel ({:.4}, {:.4}, {:.4}) m/s² (|mean| {:.4}), \
         mean |a| {mean_magnitude:.4} m/s² = {:.4} g (sd {magnitude_sd:.4} m/s²), \
         mean gyro ({:.3}, {:.3}, {:.3}) deg/s, max |ω| {max_gyro_deg_s:.3} deg/s, \
         accelerometer {rate_hz:.3} Hz, gyroscope {gyro_rate_hz:.3} Hz",
        mean_accel[0],
        mean_accel[1],
        mean_accel[2],
        mean_of_vector,
        mean_magnitude / STANDARD_GRAVITY_MPS2,
        mean_gyro_deg_s[0],
        mean_gyro_deg_s[1],
        mean_gyro_deg_s[2],
    );

    // At rest (the capture is a bench recording): 1 g, on +z (z up), within 2 %.
    let g = STANDARD_GRAVITY_MPS2;
    assert!(
        (mean_magnitude / g - 1.0).abs() < 0.02,
        "mean |a| {mean_magnitude}"
    );
    assert!(
        (mean_of_vector / g - 1.0).abs() < 0.02,
        "|mean a| {mean_of_vector}"
    );
    assert!(mean_accel[2] / mean_of_vector > 0.99, "gravity reads on +z");
    // Still: every angular rate small.
    assert!(max_gyro_deg_s < 5.0, "max |ω| {max_gyro_deg_s} deg/s");
    // Stamps strictly increasing, the gyroscope read after the accelerometer.
    for w in samples.windows(2) {
        assert!(w[1].stamp_ns > w[0].stamp_ns);
        assert!(w[1].gyro_stamp_ns > w[0].gyro_stamp_ns);
    }
    for s in &samples {
        assert!(s.gyro_stamp_ns > s.stamp_ns);
    }
    assert!((rate_hz / IMU_RATE_HZ - 1.0).abs() < 0.01, "{rate_hz} Hz");
    assert!(
        (gyro_rate_hz / IMU_RATE_HZ - 1.0).abs() < 0.01,
        "{gyro_rate_hz} Hz"
    );
}
