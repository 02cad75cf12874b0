//! Where a sensor sits on the robot: the rigid transform robot <- sensor that a source
//! applies to its points, so they leave it in the robot's frame.
//!
//! Conventions (ROS REP 103 and tf2's): the robot frame is x forward, y left, z up; the
//! rotation is given either as roll, pitch, yaw in degrees, turned about the robot's
//! fixed x, then y, then z axes (so `R = Rz(yaw) * Ry(pitch) * Rx(roll)`, tf2's
//! `setRPY`), or as a unit quaternion `[x, y, z, w]`; the translation is the sensor's
//! origin in the robot frame, metres. A point `p` in the sensor's frame is `R p + t` in
//! the robot's.

use crate::Point;

/// A sensor's mounting: `robot = rotation * sensor + translation_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// Rotation robot <- sensor, row-major.
    pub rotation: [[f32; 3]; 3],
    /// The sensor's origin in the robot frame, metres.
    pub translation_m: [f32; 3],
}

impl Default for Mount {
    /// The sensor at the robot's origin, axes aligned.
    fn default() -> Self {
        Self {
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_m: [0.0; 3],
        }
    }
}

impl Mount {
    /// From roll, pitch, yaw in degrees (about fixed x, y, z) and a translation.
    pub fn from_rpy_deg(rpy_deg: [f64; 3], translation_m: [f64; 3]) -> Self {
        let [r, p, y] = rpy_deg.map(f64::to_radians);
        let (sr, cr) = r.sin_cos();
        let (sp, cp) = p.sin_cos();
        let (sy, cy) = y.sin_cos();
        let rotation = [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ];
        Self::from_matrix(rotation, translation_m)
    }

    /// From a quaternion `[x, y, z, w]` (normalised here; `None` when it is nearly
    /// zero) and a translation.
    pub fn from_quaternion_xyzw(q: [f64; 4], translation_m: [f64; 3]) -> Option<Self> {
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm.is_nan() || norm <= 1e-9 {
            return None;
        }
        let [x, y, z, w] = q.map(|c| c / norm);
        let rotation = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - z * w),
                2.0 * (x * z + y * w),
            ],
            [
                2.0 * (x * y + z * w),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - x * w),
            ],
            [
                2.0 * (x * z - y * w),
                2.0 * (y * z + x * w),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        Some(Self::from_matrix(rotation, translation_m))
    }

    fn from_matrix(rotation: [[f64; 3]; 3], translation_m: [f64; 3]) -> Self {
        Self {
            rotation: rotation.map(|row| row.map(|v| v as f32)),
            translation_m: translation_m.map(|v| v as f32),
        }
    }

    /// `rotation * [x, y, z] + translation_m`.
    #[inline]
    pub fn apply_xyz(&self, [x, y, z]: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        let t = &self.translation_m;
        [
            r[0][0] * x + r[0][1] * y + r[0][2] * z + t[0],
            r[1][0] * x + r[1][1] * y + r[1][2] * z + t[1],
            r[2][0] * x + r[2][1] * y + r[2][2] * z + t[2],
        ]
    }

    /// The rotation alone, for a direction (no translation).
    #[inline]
    pub fn rotate(&self, [x, y, z]: [f32; 3]) -> [f32; 3] {
        let r = &self.rotation;
        [
            r[0][0] * x + r[0][1] * y + r[0][2] * z,
            r[1][0] * x + r[1][1] * y + r[1][2] * z,
            r[2][0] * x + r[2][1] * y + r[2][2] * z,
        ]
    }

    /// The rotation as a unit quaternion `[x, y, z, w]` with `w >= 0` (Shepperd's
    /// method: from the largest of the four squared components, so no division by a
    /// small number), for transforms that carry quaternions (Foxglove, tf2).
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let r = self.rotation.map(|row| row.map(f64::from));
        let trace = r[0][0] + r[1][1] + r[2][2];
        let q = if trace > 0.0 {
            let s = (trace + 1.0).sqrt() * 2.0;
            [
                (r[2][1] - r[1][2]) / s,
                (r[0][2] - r[2][0]) / s,
                (r[1][0] - r[0][1]) / s,
                s / 4.0,
            ]
        } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
            let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
            [
                s / 4.0,
                (r[0][1] + r[1][0]) / s,
                (r[0][2] + r[2][0]) / s,
                (r[2][1] - r[1][2]) / s,
            ]
        } else if r[1][1] > r[2][2] {
            let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
            [
                (r[0][1] + r[1][0]) / s,
                s / 4.0,
                (r[1][2] + r[2][1]) / s,
                (r[0][2] - r[2][0]) / s,
            ]
        } else {
            let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
            [
                (r[0][2] + r[2][0]) / s,
                (r[1][2] + r[2][1]) / s,
                s / 4.0,
                (r[1][0] - r[0][1]) / s,
            ]
        };
        let norm = q
            .iter()
            .map(|c| c * c)
            .sum::<f64>()
            .sqrt()
            .max(f64::MIN_POSITIVE);
        let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
        q.map(|c| sign * c / norm)
    }

    /// Moves `point` from the sensor's frame into the robot's.
    #[inline]
    pub fn apply(&self, point: &mut Point) {
        [point.x, point.y, point.z] = self.apply_xyz([point.x, point.y, point.z]);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn close(a: [f32; 3], b: [f32; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn the_quaternion_of_a_rotation_gives_the_same_rotation_back() {
        // Every branch of Shepperd's method: small angles (trace > 0) and half turns
        // about each axis (the largest diagonal term on x, y or z).
        let cases = [
            [10.0, -20.0, 30.0],
            [180.0, 0.0, 0.0],
            [0.0, 180.0, 0.0],
            [0.0, 0.0, 180.0],
            [170.0, 5.0, -100.0],
            [0.0, 5.0, 0.0],
        ];
        for rpy in cases {
            let m = Mount::from_rpy_deg(rpy, [1.0, 2.0, 3.0]);
            let q = m.quaternion_xyzw();
            let norm: f64 = q.iter().map(|c| c * c).sum();
            assert!((norm - 1.0).abs() < 1e-6 && q[3] >= 0.0, "{rpy:?}: {q:?}");
            let back = Mount::from_quaternion_xyzw(q, [1.0, 2.0, 3.0]).unwrap();
            for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -0.2, 0.9]] {
                let (a, b) = (m.apply_xyz(v), back.apply_xyz(v));
                assert!(
                    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5),
                    "{rpy:?}: {a:?} vs {b:?}"
                );
            }
        }
        // 5 degrees of pitch: sin(2.5°) on y.
        let q = Mount::from_rpy_deg([0.0, 5.0, 0.0], [0.0; 3]).quaternion_xyzw();
        assert!((q[1] - 2.5f64.to_radians().sin()).abs() < 1e-6, "{q:?}");
    }

    #[test]
    fn yaw_90_turns_forward_into_left_and_the_translation_follows() {
        let m = Mount::from_rpy_deg([0.0, 0.0, 90.0], [1.0, 2.0, 3.0]);
        assert!(close(m.apply_xyz([1.0, 0.0, 0.0]), [1.0, 3.0, 3.0]));
        assert!(close(m.apply_xyz([0.0, 1.0, 0.0]), [0.0, 2.0, 3.0]));
    }

    #[test]
    fn roll_pitch_and_yaw_turn_about_fixed_x_then_y_then_z() {
        // Roll 90 (y -> z), then pitch 90 about the fixed y (z -> x): y ends on x.
        let m = Mount::from_rpy_deg([90.0, 90.0, 0.0], [0.0; 3]);
        assert!(close(m.apply_xyz([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0]));
        // Pitch 90 alone points a sensor's forward axis down.
        let down = Mount::from_rpy_deg([0.0, 90.0, 0.0], [0.0; 3]);
        assert!(close(down.apply_xyz([1.0, 0.0, 0.0]), [0.0, 0.0, -1.0]));
    }

    #[test]
    fn a_quaternion_is_the_same_turn_as_its_rpy_and_is_normalised() {
        let (r, p, y) = (10f64.to_radians(), -20f64.to_radians(), 135f64.to_radians());
        let (sr, cr) = (r / 2.0).sin_cos();
        let (sp, cp) = (p / 2.0).sin_cos();
        let (sy, cy) = (y / 2.0).sin_cos();
        let q = [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ];
        let from_q = Mount::from_quaternion_xyzw(q.map(|c| c * 3.0), [0.5, 0.0, 1.8]).unwrap();
        let from_rpy = Mount::from_rpy_deg([10.0, -20.0, 135.0], [0.5, 0.0, 1.8]);
        for v in [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, -2.0, 5.0]] {
            assert!(close(from_q.apply_xyz(v), from_rpy.apply_xyz(v)), "{v:?}");
        }
        assert!(Mount::from_quaternion_xyzw([0.0; 4], [0.0; 3]).is_none());
    }

    #[test]
    fn the_default_mount_leaves_points_where_they_are() {
        let mut p = Point::at(1.5, -2.0, 0.25);
        Mount::default().apply(&mut p);
        assert_eq!((p.x, p.y, p.z), (1.5, -2.0, 0.25));
    }
}
