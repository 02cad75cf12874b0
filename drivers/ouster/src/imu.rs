//! Legacy IMU packets (port 7503, 48 bytes, spec §2.8) -> [`ImuSample`]s in SI units.
//!
//! The packet, little endian (ouster-sdk `packet_format::imu_*`):
//!
//! | bytes | field | unit |
//! |---|---|---|
//! | 0..8 | `sys_ts`, the IMU diagnostic system timestamp | ns, u64 |
//! | 8..16 | accelerometer read time | ns, u64 |
//! | 16..24 | gyroscope read time | ns, u64 |
//! | 24..36 | linear acceleration x, y, z | g, f32 |
//! | 36..48 | angular velocity x, y, z | deg/s, f32 |
//!
//! The axes are the IMU frame's. Every Ouster metadata we have seen, and ouster-sdk's
//! default, gives `imu_to_sensor_transform` an identity rotation (a translation of
//! about 15 mm only), so the IMU axes are the sensor frame's (x forward, y left, z up):
//! the real OS2-128 capture reads +1 g on z at rest. [`imu_in_sensor_frame`] applies
//! the metadata's rotation for a sensor where it is not the identity.

use lidarflow_cloud::{ImuSample, STANDARD_GRAVITY_MPS2};

use crate::format::IMU_PACKET_BYTES;

/// Why a payload is not an IMU sample (small and `Copy`: returned per packet).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ImuError {
    /// The payload is not 48 bytes long (legacy IMU profile).
    #[error("IMU payload is {found} bytes; legacy IMU packets are 48 bytes")]
    WrongLength {
        /// Payload length, bytes.
        found: usize,
    },
    /// An acceleration or angular rate is NaN or infinite (or overflows when converted).
    #[error("IMU packet holds a non-finite acceleration or angular rate")]
    NonFinite,
}

/// A legacy IMU packet's fields as sent, in the sensor's units (g, deg/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuPacket {
    /// IMU diagnostic system timestamp, ns.
    pub sys_ns: u64,
    /// Accelerometer read time, ns.
    pub accel_ns: u64,
    /// Gyroscope read time, ns.
    pub gyro_ns: u64,
    /// Linear acceleration x, y, z, g.
    pub accel_g: [f32; 3],
    /// Angular velocity x, y, z, degrees per second.
    pub gyro_deg_per_s: [f32; 3],
}

impl ImuPacket {
    /// Reads the fields of a 48-byte legacy IMU packet, as they are (NaN included).
    pub fn parse(payload: &[u8]) -> Result<ImuPacket, ImuError> {
        let bytes: &[u8; IMU_PACKET_BYTES] =
            payload.try_into().map_err(|_| ImuError::WrongLength {
                found: payload.len(),
            })?;
        let u64_at = |i: usize| {
            let mut w = [0u8; 8];
            w.copy_from_slice(&bytes[i..i + 8]);
            u64::from_le_bytes(w)
        };
        let f32_at = |i: usize| {
            let mut w = [0u8; 4];
            w.copy_from_slice(&bytes[i..i + 4]);
            f32::from_le_bytes(w)
        };
        Ok(ImuPacket {
            sys_ns: u64_at(0),
            accel_ns: u64_at(8),
            gyro_ns: u64_at(16),
            accel_g: [f32_at(24), f32_at(28), f32_at(32)],
            gyro_deg_per_s: [f32_at(36), f32_at(40), f32_at(44)],
        })
    }

    /// The sample in SI units: g × [`STANDARD_GRAVITY_MPS2`] -> m/s², deg/s -> rad/s
    /// (each computed in f64, rounded once to f32), stamped with the accelerometer read
    /// time; IMU-frame axes as sent.
    pub fn to_sample(&self) -> Result<ImuSample, ImuError> {
        let sample = ImuSample {
            stamp_ns: self.accel_ns,
            gyro_stamp_ns: self.gyro_ns,
            accel_mps2: self
                .accel_g
                .map(|g| (f64::from(g) * STANDARD_GRAVITY_MPS2) as f32),
            gyro_radps: self
                .gyro_deg_per_s
                .map(|w| f64::from(w).to_radians() as f32),
        };
        if sample.is_finite() {
            Ok(sample)
        } else {
            Err(ImuError::NonFinite)
        }
    }
}

/// Decodes a legacy IMU packet (the UDP payload, 48 bytes) into an [`ImuSample`] in
/// m/s² and rad/s, IMU-frame axes (the sensor frame's on every Ouster seen; see
/// [`imu_in_sensor_frame`]). Allocates nothing.
pub fn decode_imu(payload: &[u8]) -> Result<ImuSample, ImuError> {
    ImuPacket::parse(payload)?.to_sample()
}

/// `sample` (IMU axes) rotated into the sensor frame by the rotation part of
/// `imu_to_sensor_transform` (row-major 4×4, [`crate::SensorInfo::imu_to_sensor_transform`]).
///
/// Only the axes turn: the lever arm (the translation, ~15 mm) is not applied. Moving the
/// accelerometer reading to the sensor origin would add `α × r + ω × (ω × r)`, under
/// 1e-3 m/s² for |r| = 15 mm, |ω| < 0.25 rad/s and |α| < 0.05 rad/s², far below the
/// accelerometer's noise (a standard deviation of 0.01-0.15 g per axis on the real
/// OS2-128 capture, whose head spins at 600 rpm).
pub fn imu_in_sensor_frame(sample: &ImuSample, imu_to_sensor_transform: &[f64; 16]) -> ImuSample {
    let t = imu_to_sensor_transform;
    let rotate = |v: [f32; 3]| {
        let v = v.map(f64::from);
        std::array::from_fn(|row| {
            (t[4 * row] * v[0] + t[4 * row + 1] * v[1] + t[4 * row + 2] * v[2]) as f32
        })
    };
    ImuSample {
        accel_mps2: rotate(sample.accel_mps2),
        gyro_radps: rotate(sample.gyro_radps),
        ..*sample
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_identity_rotation_keeps_a_sample() {
        let s = ImuSample {
            stamp_ns: 5,
            gyro_stamp_ns: 6,
            accel_mps2: [0.1, -0.2, 9.8],
            gyro_radps: [0.01, 0.02, -0.03],
        };
        assert_eq!(imu_in_sensor_frame(&s, &crate::DEFAULT_IMU_TO_SENSOR), s);
    }

    #[test]
    fn a_quarter_turn_about_z_turns_x_into_y() {
        let quarter = [
            0.0, -1.0, 0.0, 1.0, //
            1.0, 0.0, 0.0, 2.0, //
            0.0, 0.0, 1.0, 3.0, //
            0.0, 0.0, 0.0, 1.0,
        ];
        let s = ImuSample {
            accel_mps2: [1.0, 0.0, 9.0],
            gyro_radps: [0.0, 2.0, 0.5],
            ..ImuSample::default()
        };
        let r = imu_in_sensor_frame(&s, &quarter);
        assert_eq!(r.accel_mps2, [0.0, 1.0, 9.0]);
        assert_eq!(r.gyro_radps, [-2.0, 0.0, 0.5]);
    }
}
