//! The simulated Ouster's calibration (beam angles, origin offset, transforms), its
//! metadata JSON, and the CRC-64 of its packets.

use std::fmt::Write;

use crate::ouster_config::OusterConfig;

/// Highest beam altitude, degrees: the OS1's 33.2° vertical field of view is
/// +16.6°..-16.6°, spread evenly over the rows (gen-1 OS1-64 "uniform" beams).
pub const OS1_MAX_ALTITUDE_DEG: f64 = 16.6;
/// Beam azimuth offsets of rows 0, 1, 2, 3 (repeating every four rows), degrees: the
/// OS1's four columns of lasers, like a real unit's 3.1 / 1.0 / -1.0 / -3.1.
pub const OS1_AZIMUTH_PATTERN_DEG: [f64; 4] = [3.1, 1.0, -1.0, -3.1];
/// Distance from the lidar origin to the beam origin, mm: ouster-sdk's OS-1 default
/// (sensor_info.cpp; spec §2.6).
pub const BEAM_ORIGIN_MM: f64 = 15.806;
/// `lidar_to_sensor_transform`, row-major, mm: a half turn about z and the lidar
/// origin 36.18 mm above the sensor origin (ouster-sdk's default, spec §2.6).
pub const LIDAR_TO_SENSOR_TRANSFORM: [f64; 16] = [
    -1.0, 0.0, 0.0, 0.0, //
    0.0, -1.0, 0.0, 0.0, //
    0.0, 0.0, 1.0, 36.18, //
    0.0, 0.0, 0.0, 1.0,
];
/// `imu_to_sensor_transform`, row-major, mm: ouster-sdk's default, an identity rotation
/// (the IMU axes are the sensor's) and the IMU 6.253, -11.775, 7.645 mm from the sensor
/// origin, where the simulated IMU sits.
pub const IMU_TO_SENSOR_TRANSFORM: [f64; 16] = [
    1.0, 0.0, 0.0, 6.253, //
    0.0, 1.0, 0.0, -11.775, //
    0.0, 0.0, 1.0, 7.645, //
    0.0, 0.0, 0.0, 1.0,
];
/// UDP port of lidar packets (spec §2: 7502).
pub const OUSTER_LIDAR_PORT: u16 = 7502;
/// UDP port of IMU packets (spec §2: 7503).
pub const OUSTER_IMU_PORT: u16 = 7503;

/// One row's beam.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Beam {
    pub(crate) altitude_deg: f64,
    pub(crate) azimuth_deg: f64,
    pub(crate) pixel_shift: i32,
    pub(crate) cos_altitude: f64,
    pub(crate) sin_altitude: f64,
    pub(crate) cos_azimuth: f64,
    pub(crate) sin_azimuth: f64,
}

/// The beams of `rows` rows (top first) at `columns` columns per frame. Angles are
/// rounded to 0.001° so the metadata's decimal text is exactly the geometry used.
pub(crate) fn beam_tables(rows: usize, columns: usize) -> Vec<Beam> {
    let step = if rows > 1 {
        2.0 * OS1_MAX_ALTITUDE_DEG / (rows - 1) as f64
    } else {
        0.0
    };
    let millidegrees = |x: f64| (x * 1000.0).round() / 1000.0;
    (0..rows)
        .map(|u| {
            let altitude_deg = millidegrees(OS1_MAX_ALTITUDE_DEG - step * u as f64);
            let azimuth_deg = OS1_AZIMUTH_PATTERN_DEG[u % 4];
            let (sin_altitude, cos_altitude) = altitude_deg.to_radians().sin_cos();
            let (sin_azimuth, cos_azimuth) = azimuth_deg.to_radians().sin_cos();
            Beam {
                altitude_deg,
                azimuth_deg,
                // The row looks azimuth·W/360° columns ahead of its encoder column
                // (§2.7: θ_enc + θ_az = 2π (1 - (v + azimuth W / 360°) / W)); destaggering
                // moves it there (§2.5).
                pixel_shift: (azimuth_deg * columns as f64 / 360.0).round() as i32,
                cos_altitude,
                sin_altitude,
                cos_azimuth,
                sin_azimuth,
            }
        })
        .collect()
}

/// (major, minor, patch) of a build revision `vMAJOR.MINOR.PATCH[(-|+)suffix]`, the
/// suffix of letters, digits and `.-+_`; `None` otherwise.
pub(crate) fn firmware_version(text: &str) -> Option<[u32; 3]> {
    let rest = text.strip_prefix('v')?;
    let end = rest.find(['-', '+']).unwrap_or(rest.len());
    let (triple, suffix) = rest.split_at(end);
    let clean = suffix
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b"._-+".contains(&b));
    let mut parts = triple.split('.');
    let mut version = [0u32; 3];
    for slot in &mut version {
        let part = parts.next()?;
        if part.is_empty() || part.len() > 6 || !part.bytes().all(|b| b.is_ascii_digit()) {
            return None;
        }
        *slot = part.parse().ok()?;
    }
    (parts.next().is_none() && clean).then_some(version)
}

/// Whether firmware `text` sends the CRC-64 footer (FW >= 3.0, spec §2.2); `None` if
/// `text` is not a build revision.
pub(crate) fn firmware_sends_crc(text: &str) -> Option<bool> {
    firmware_version(text).map(|v| v[0] >= 3)
}

/// Reflected ECMA-182 polynomial of CRC-64/XZ (spec §2.2).
const CRC64_POLY: u64 = 0xC96C_5795_D787_0F42;

/// `CRC64_TABLE[b]`: the register after shifting byte `b` through (reflected,
/// byte-at-a-time table: Sarwate, "Computation of CRC using table lookup", CACM 1988).
static CRC64_TABLE: [u64; 256] = {
    let mut table = [0u64; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = i as u64;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ CRC64_POLY
            } else {
                crc >> 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
};

/// CRC-64/XZ of `bytes`: init and xorout all ones, reflected (spec §2.2).
pub(crate) fn crc64_xz(bytes: &[u8]) -> u64 {
    let crc = bytes.iter().fold(!0u64, |crc, &b| {
        CRC64_TABLE[((crc ^ u64::from(b)) & 0xFF) as usize] ^ (crc >> 8)
    });
    !crc
}

/// `values` as a JSON array.
fn array<T: std::fmt::Display>(values: impl IntoIterator<Item = T>) -> String {
    let items: Vec<String> = values.into_iter().map(|v| v.to_string()).collect();
    format!("[{}]", items.join(", "))
}

/// The sensor metadata JSON in the current layout (FW 2.4+: `sensor_info`,
/// `config_params`, `lidar_data_format`, `beam_intrinsics`, `lidar_intrinsics`,
/// `imu_intrinsics`; spec §2.6).
pub(crate) fn metadata_json(config: &OusterConfig, beams: &[Beam]) -> String {
    let mode = config.lidar_mode();
    let w = config.columns_per_frame;
    let version = firmware_version(&config.firmware).unwrap_or([0; 3]);
    // FW 3.2 names the header layout; earlier firmware does not (spec §2.2).
    let header_type = if version >= [3, 2, 0] {
        "\n    \"header_type\": \"STANDARD\","
    } else {
        ""
    };
    let mut beam_to_lidar = [0.0f64; 16];
    for i in 0..4 {
        beam_to_lidar[i * 5] = 1.0;
    }
    beam_to_lidar[3] = BEAM_ORIGIN_MM;
    let profile = "RNG19_RFL8_SIG16_NIR16";
    let mut out = String::new();
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        r#"{{
  "sensor_info": {{
    "prod_line": "OS-1-{h}",
    "prod_sn": "{sn}",
    "build_rev": "{fw}",
    "image_rev": "ousteros-image-prod-aries-{fw}+lidarflow-sim",
    "initialization_id": {init},
    "status": "RUNNING"
  }},
  "config_params": {{
    "lidar_mode": "{mode}",
    "columns_per_packet": {cpp},
    "udp_profile_lidar": "{profile}",
    "udp_profile_imu": "LEGACY",{header_type}
    "udp_dest": "255.255.255.255",
    "udp_port_lidar": {lidar_port},
    "udp_port_imu": {imu_port},
    "timestamp_mode": "TIME_FROM_PTP_1588",
    "azimuth_window": [0, 360000],
    "operating_mode": "NORMAL",
    "multipurpose_io_mode": "OFF",
    "signal_multiplier": 1,
    "phase_lock_enable": false,
    "phase_lock_offset": 0
  }},
  "lidar_data_format": {{
    "columns_per_frame": {w},
    "columns_per_packet": {cpp},
    "pixels_per_column": {h},
    "pixel_shift_by_row": {shift},
    "column_window": [0, {last}],
    "udp_profile_lidar": "{profile}",
    "udp_profile_imu": "LEGACY",{header_type}
    "fps": {fps}
  }},
  "beam_intrinsics": {{
    "beam_altitude_angles": {altitude},
    "beam_azimuth_angles": {azimuth},
    "beam_to_lidar_transform": {b2l},
    "lidar_origin_to_beam_origin_mm": {origin}
  }},
  "lidar_intrinsics": {{
    "lidar_to_sensor_transform": {l2s}
  }},
  "imu_intrinsics": {{
    "imu_to_sensor_transform": {i2s}
  }},
  "calibration_status": {{
    "reflectivity": {{"valid": true, "timestamp": "2023-11-14T22:13:20"}}
  }}
}}
"#,
        h = config.channels,
        sn = config.serial_number,
        fw = config.firmware,
        init = config.init_id,
        cpp = config.columns_per_packet,
        lidar_port = OUSTER_LIDAR_PORT,
        imu_port = OUSTER_IMU_PORT,
        shift = array(beams.iter().map(|b| b.pixel_shift)),
        last = w.saturating_sub(1),
        fps = config.frames_per_second,
        altitude = array(beams.iter().map(|b| b.altitude_deg)),
        azimuth = array(beams.iter().map(|b| b.azimuth_deg)),
        b2l = array(beam_to_lidar),
        origin = BEAM_ORIGIN_MM,
        l2s = array(LIDAR_TO_SENSOR_TRANSFORM),
        i2s = array(IMU_TO_SENSOR_TRANSFORM),
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bit-at-a-time CRC-64/XZ, straight from the definition.
    fn crc64_bitwise(bytes: &[u8]) -> u64 {
        let mut crc = !0u64;
        for &b in bytes {
            crc ^= u64::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ CRC64_POLY
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }

    #[test]
    fn crc_has_the_catalogue_check_value() {
        // spec §3.1 item 6.
        assert_eq!(crc64_xz(b"123456789"), 0x995D_C9BB_DF19_39FA);
        assert_eq!(crc64_xz(b""), 0);
        let data: Vec<u8> = (0..1000u32).map(|i| ((i * 37) ^ 0xA5) as u8).collect();
        for end in [1, 7, 8, 9, 100, 1000] {
            assert_eq!(crc64_xz(&data[..end]), crc64_bitwise(&data[..end]));
        }
    }

    #[test]
    fn firmware_revisions() {
        assert_eq!(firmware_version("v3.0.1"), Some([3, 0, 1]));
        assert_eq!(firmware_version("v2.2.0-rc.2-17-gbc0879e"), Some([2, 2, 0]));
        assert_eq!(firmware_version("v3.1.0+build_7"), Some([3, 1, 0]));
        for bad in [
            "3.0.1",
            "v3.0",
            "v3.0.1.2",
            "v3..1",
            "v3.0.1 x",
            "v3.0.1-\"",
            "",
            "v",
        ] {
            assert_eq!(firmware_version(bad), None, "{bad:?}");
        }
        assert_eq!(firmware_sends_crc("v2.5.3"), Some(false));
        assert_eq!(firmware_sends_crc("v3.0.0"), Some(true));
    }

    #[test]
    fn beams_span_the_field_of_view_and_shift_with_their_offsets() {
        let beams = beam_tables(64, 1024);
        assert_eq!(beams[0].altitude_deg, 16.6);
        assert_eq!(beams[63].altitude_deg, -16.6);
        assert!(beams
            .windows(2)
            .all(|w| w[0].altitude_deg > w[1].altitude_deg));
        let shifts: Vec<i32> = beams[..4].iter().map(|b| b.pixel_shift).collect();
        // 3.1° of 360° at 1024 columns is 8.8 columns, 1.0° is 2.8.
        assert_eq!(shifts, [9, 3, -3, -9]);
        let shifts: Vec<i32> = beam_tables(16, 2048)[..4]
            .iter()
            .map(|b| b.pixel_shift)
            .collect();
        assert_eq!(shifts, [18, 6, -6, -18]);
        assert_eq!(beam_tables(1, 512)[0].altitude_deg, 16.6);
    }
}
