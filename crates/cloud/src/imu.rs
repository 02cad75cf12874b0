//! One IMU reading (accelerometer and gyroscope), on a source's `imu` side topic.

#[cfg(feature = "shm")]
use iceoryx2::prelude::ZeroCopySend;

/// Standard gravity, m/s² (ISO 80000-3, CGPM 1901): converts readings in g to m/s².
pub const STANDARD_GRAVITY_MPS2: f64 = 9.80665;

/// One accelerometer and gyroscope reading, in the frame its publisher names (the
/// sensor frame, x forward, y left, z up, for the drivers'). 40 bytes.
///
/// `accel_mps2` is the specific force, what an accelerometer measures: the acceleration
/// minus gravity, so a sensor at rest with z up reads `[0, 0, +9.81]`. `gyro_radps` is
/// the angular velocity of the frame, right-handed (counter-clockwise seen from +z is
/// positive about z).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
#[cfg_attr(
    feature = "shm",
    derive(ZeroCopySend),
    type_name("lidarflow::ImuSample")
)]
pub struct ImuSample {
    /// Accelerometer read time, ns, on the sensor's clock (the clock of its point stamps).
    pub stamp_ns: u64,
    /// Gyroscope read time, ns, on the same clock.
    pub gyro_stamp_ns: u64,
    /// Specific force along x, y, z, m/s² (at rest, z up: `[0, 0, +9.81]`).
    pub accel_mps2: [f32; 3],
    /// Angular velocity about x, y, z, rad/s, right-handed.
    pub gyro_radps: [f32; 3],
}

impl ImuSample {
    /// Whether every acceleration and angular rate is finite.
    pub fn is_finite(&self) -> bool {
        self.accel_mps2
            .iter()
            .chain(&self.gyro_radps)
            .all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_sample_is_40_bytes_without_padding() {
        assert_eq!(std::mem::size_of::<super::ImuSample>(), 40);
        assert_eq!(std::mem::align_of::<super::ImuSample>(), 8);
    }
}
