//! The simulated Ouster's IMU: legacy 48-byte IMU packets (spec §2.8) from the
//! trajectory, what an ideal accelerometer and gyroscope on the sensor read.
//!
//! - The IMU sits where the metadata's `imu_to_sensor_transform`
//!   ([`IMU_TO_SENSOR_TRANSFORM`]) puts it: 6.253, -11.775, 7.645 mm from the sensor
//!   origin, its axes the sensor's (the transform's rotation is the identity).
//! - Acceleration: the IMU's world position `p(t)` twice differentiated by central
//!   differences, `a = (p(t + h) - 2 p(t) + p(t - h)) / h²` with
//!   [`IMU_DIFFERENCE_STEP_S`]; the packet carries the specific force `R(t)ᵀ (a - g)`
//!   with `g = (0, 0, -9.80665)` m/s² (world z up), in g: at rest on level ground it
//!   reads `(0, 0, +1)` g, as a real IMU does. Where the trajectory's acceleration jumps
//!   (a drive from rest reaching its speed) the difference reads the mean of the two
//!   sides within `h` of the jump.
//! - Angular rate: the body rate from the rotations at `t ± h`,
//!   `ω = log(R(t - h)ᵀ R(t + h))^∨ / 2h`, about the sensor axes, in deg/s.
//! - Timestamps: `sys_ts`, accelerometer and gyroscope read times all `time_ns`, the
//!   lidar columns' clock (ns since the Unix epoch).
//!
//! With `h` = 1 ms the differences err by `h² / 12` times the fourth derivative of the
//! path: about 1e-9 m/s² on the street's weave, far below f32's resolution in g.

use lidarflow_cloud::STANDARD_GRAVITY_MPS2;

use crate::ouster::OusterSimulator;
use crate::ouster_meta::IMU_TO_SENSOR_TRANSFORM;
use crate::pose::{rotate, Rotation};

/// Bytes of a legacy IMU packet (spec §2.8).
pub const OUSTER_IMU_PACKET_BYTES: usize = 48;
/// Time between IMU packets, ns: the Ouster IMU's 100 Hz.
pub const OUSTER_IMU_PERIOD_NS: u64 = 10_000_000;
/// Step of the central differences that turn the trajectory into accelerations and
/// angular rates, seconds: small against the weave's 16 s period and the 5 s ramp from
/// rest, large enough that f64 positions (≤ 10 km) lose under 1e-6 m/s² to rounding.
pub const IMU_DIFFERENCE_STEP_S: f64 = 1e-3;

impl OusterSimulator {
    /// Makes the legacy IMU packet the sensor sends for `time_ns` (ns since the Unix
    /// epoch, the lidar columns' clock) into `out`. Allocates nothing.
    pub fn imu_packet(&self, time_ns: u64, out: &mut [u8; OUSTER_IMU_PACKET_BYTES]) {
        let (specific_force_mps2, rate_rad_s) = self.imu_reading(time_ns);
        for k in 0..3 {
            out[8 * k..8 * k + 8].copy_from_slice(&time_ns.to_le_bytes());
        }
        let accel_g = specific_force_mps2.map(|f| (f / STANDARD_GRAVITY_MPS2) as f32);
        let gyro_deg_per_s = rate_rad_s.map(|w| w.to_degrees() as f32);
        for (k, v) in accel_g.iter().chain(&gyro_deg_per_s).enumerate() {
            out[24 + 4 * k..28 + 4 * k].copy_from_slice(&v.to_le_bytes());
        }
    }

    /// The time of IMU packet `index`: [`OusterConfig::start_epoch_ns`] plus `index`
    /// periods of [`OUSTER_IMU_PERIOD_NS`].
    ///
    /// [`OusterConfig::start_epoch_ns`]: crate::OusterConfig::start_epoch_ns
    pub fn imu_time_ns(&self, index: u64) -> u64 {
        self.config()
            .start_epoch_ns
            .saturating_add(index.saturating_mul(OUSTER_IMU_PERIOD_NS))
    }

    /// What the ideal IMU reads at `time_ns`: the specific force (m/s²) and the angular
    /// rate (rad/s), both along the sensor (= IMU) axes.
    pub fn imu_reading(&self, time_ns: u64) -> ([f64; 3], [f64; 3]) {
        let h = IMU_DIFFERENCE_STEP_S;
        let since_start_ns = i128::from(time_ns) - i128::from(self.config().start_epoch_ns);
        let time_s = since_start_ns as f64 * 1e-9;
        let m = &IMU_TO_SENSOR_TRANSFORM;
        let imu_in_sensor_m = [m[3] * 1e-3, m[7] * 1e-3, m[11] * 1e-3];
        let (before, now, after) = (
            self.sensor_pose_at(time_s - h),
            self.sensor_pose_at(time_s),
            self.sensor_pose_at(time_s + h),
        );
        let [p0, p1, p2] = [before, now, after].map(|pose| pose.sensor_to_world(imu_in_sensor_m));
        // Specific force = acceleration - gravity, gravity = (0, 0, -g) in the world.
        let mut force_in_world: [f64; 3] =
            std::array::from_fn(|i| (p2[i] - 2.0 * p1[i] + p0[i]) / (h * h));
        force_in_world[2] += STANDARD_GRAVITY_MPS2;
        let rotation = now.rotation();
        let force_in_sensor = rotate(&transpose(&rotation), force_in_world);
        let (r0, r2) = (before.rotation(), after.rotation());
        let rate_in_sensor = log_so3(&multiply(&transpose(&r0), &r2)).map(|w| w / (2.0 * h));
        (force_in_sensor, rate_in_sensor)
    }
}

fn transpose(r: &Rotation) -> Rotation {
    std::array::from_fn(|i| std::array::from_fn(|j| r[j][i]))
}

fn multiply(a: &Rotation, b: &Rotation) -> Rotation {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

/// The rotation vector (axis × angle, radians) of `r`: `θ / (2 sin θ) (r - rᵀ)^∨`,
/// `cos θ = (tr r - 1) / 2`, with its small-angle limit `(r - rᵀ)^∨ / 2` (angles here
/// are well under a radian: `2h` times a rate).
fn log_so3(r: &Rotation) -> [f64; 3] {
    let vee = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
    let cos = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    let angle = cos.acos();
    let scale = if angle < 1e-6 {
        0.5
    } else {
        angle / (2.0 * angle.sin())
    };
    vee.map(|v| v * scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;

    #[test]
    fn the_rotation_vector_of_a_turn_about_z_is_its_angle_on_z() {
        let pose = Pose {
            yaw_rad: 0.3,
            ..Pose::default()
        };
        let w = log_so3(&pose.rotation());
        assert!((w[2] - 0.3).abs() < 1e-12 && w[0].abs() < 1e-12 && w[1].abs() < 1e-12);
        let tiny = Pose {
            roll_rad: 1e-8,
            ..Pose::default()
        };
        assert!((log_so3(&tiny.rotation())[0] - 1e-8).abs() < 1e-15);
    }
}
