//! Sensor poses and the smooth paths the simulated sensor follows through its scene.
//!
//! A [`Pose`] is `world_from_sensor`: the sensor origin in the world frame and the
//! rotation taking sensor-frame vectors (x forward, y left, z up) to world vectors.
//! Rotations are intrinsic Z-Y-X Euler angles (yaw, then pitch, then roll), the
//! aerospace convention: `R = Rz(yaw) * Ry(pitch) * Rx(roll)` (Diebel 2006, eq. 288 with
//! the angles in the same order). Positive pitch tips the nose down, positive roll
//! lifts the left side.

use crate::scene::RoadPlane;

/// A 3x3 rotation matrix, row major.
pub(crate) type Rotation = [[f64; 3]; 3];

/// Where the sensor is and which way it looks: `world_from_sensor`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Sensor origin in the world frame, metres.
    pub position_m: [f64; 3],
    /// Heading about world z, radians, counter-clockwise from world +x.
    pub yaw_rad: f64,
    /// Rotation about the (yawed) y axis, radians; positive tips the nose down.
    pub pitch_rad: f64,
    /// Rotation about the sensor's x axis, radians; positive lifts the left side.
    pub roll_rad: f64,
}

impl Pose {
    /// The rotation matrix `Rz(yaw) Ry(pitch) Rx(roll)`: sensor vectors to world vectors.
    pub(crate) fn rotation(&self) -> Rotation {
        let (sy, cy) = self.yaw_rad.sin_cos();
        let (sp, cp) = self.pitch_rad.sin_cos();
        let (sr, cr) = self.roll_rad.sin_cos();
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    }

    /// The orientation as a unit quaternion `[qx, qy, qz, qw]` (Hamilton, qw >= 0), the
    /// order TUM files use: the Z-Y-X Euler to quaternion product of half angles.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let (sy, cy) = (self.yaw_rad / 2.0).sin_cos();
        let (sp, cp) = (self.pitch_rad / 2.0).sin_cos();
        let (sr, cr) = (self.roll_rad / 2.0).sin_cos();
        let q = [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ];
        if q[3] < 0.0 {
            q.map(|c| -c)
        } else {
            q
        }
    }

    /// A sensor-frame point (metres) expressed in the world frame.
    pub fn sensor_to_world(&self, point_in_sensor: [f64; 3]) -> [f64; 3] {
        let r = self.rotation();
        let rotated = rotate(&r, point_in_sensor);
        add(rotated, self.position_m)
    }

    /// The pose of a frame attached to this one: with `self` as `world_from_base` and
    /// `base_from_sensor` a sensor's mount on that base (its origin and axes in the
    /// base frame), `world_from_sensor = world_from_base ∘ base_from_sensor`: position
    /// `R_wb t_bs + t_wb`, rotation `R_wb R_bs` (read back as Z-Y-X angles; at pitch
    /// ±90° the roll is folded into the yaw).
    pub fn compose(&self, base_from_sensor: &Pose) -> Pose {
        let outer = self.rotation();
        let inner = base_from_sensor.rotation();
        let product: Rotation = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| outer[i][k] * inner[k][j]).sum())
        });
        Pose::from_rotation(&product, self.sensor_to_world(base_from_sensor.position_m))
    }

    /// The pose at `position_m` with rotation `r` (`Rz(yaw) Ry(pitch) Rx(roll)`), its
    /// Z-Y-X angles read back from the matrix: `pitch = atan2(-r20, hypot(r00, r10))`,
    /// `yaw = atan2(r10, r00)`, `roll = atan2(r21, r22)`; at pitch ±90° (gimbal lock)
    /// roll is 0 and yaw `atan2(-r01, r11)`.
    pub(crate) fn from_rotation(r: &Rotation, position_m: [f64; 3]) -> Pose {
        let cos_pitch = r[0][0].hypot(r[1][0]);
        let pitch_rad = (-r[2][0]).atan2(cos_pitch);
        let (yaw_rad, roll_rad) = if cos_pitch > 1e-12 {
            (r[1][0].atan2(r[0][0]), r[2][1].atan2(r[2][2]))
        } else {
            ((-r[0][1]).atan2(r[1][1]), 0.0)
        };
        Pose {
            position_m,
            yaw_rad,
            pitch_rad,
            roll_rad,
        }
    }

    /// Whether every coordinate and angle is finite.
    pub fn is_finite(&self) -> bool {
        self.position_m.iter().all(|v| v.is_finite())
            && [self.yaw_rad, self.pitch_rad, self.roll_rad]
                .iter()
                .all(|a| a.is_finite())
    }

    /// A world-frame point (metres) expressed in the sensor frame.
    pub fn world_to_sensor(&self, point_in_world: [f64; 3]) -> [f64; 3] {
        let r = self.rotation();
        let d = sub(point_in_world, self.position_m);
        // The inverse of a rotation is its transpose.
        [
            r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
            r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
            r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
        ]
    }
}

/// `r * v`.
pub(crate) fn rotate(r: &Rotation, v: [f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Street drive speed, m/s: 18 km/h, a cautious urban pace; at 600 rpm the sensor moves
/// 0.5 m during one revolution, so uncompensated scans are visibly skewed.
pub const DEFAULT_DRIVE_SPEED_MPS: f64 = 5.0;

/// Acceleration of a drive that starts at rest ([`Trajectory::street_from_rest`]),
/// m/s²: a gentle urban start (0 to 18 km/h in 5 s, 12.5 m), well inside what a car
/// does, so the odometry sees standstill, acceleration and cruise in one drive.
pub const DEFAULT_START_ACCEL_MPS2: f64 = 1.0;

/// Lateral position of the drive, metres: the centre of the right-hand driving lane of
/// [`crate::Scene::street`] (lanes are 3.5 m wide either side of y = 0).
pub const DEFAULT_LANE_Y_M: f64 = -1.75;

/// Amplitude of the drive's lateral weave, metres: keeps the car inside its lane
/// (±1 m of the lane centre) while making the heading change.
pub const DEFAULT_WEAVE_AMPLITUDE_M: f64 = 1.0;

/// Wavelength of the weave, metres: with the 1 m amplitude the heading swings ±4.5° and
/// the tightest curve has a 162 m radius (`1 / (A k²)`, k = 2π/λ): a gentle curve.
pub const DEFAULT_WEAVE_WAVELENGTH_M: f64 = 80.0;

/// Lateral centre of the lane-change drive's outer position, metres: 3 m right of the
/// centre line, inside the right driving lane (-3.5..0 m) and clear of the parked cars.
pub const DEFAULT_TURNS_LANE_Y_M: f64 = -3.0;

/// Lateral offset of each lane change, metres: from y = -3 to y = -0.5 and back, never
/// across the centre line (the oncoming cars drive at y = +1.75).
pub const DEFAULT_LANE_CHANGE_OFFSET_M: f64 = 2.5;

/// Length along x of one lane change, metres: the half-cosine over 9 m at 5 m/s turns at
/// up to 0.76 rad/s (`A π² v / (2 L²)`) with a heading of up to 24° (`A π / 2L`), a hard
/// swerve.
pub const DEFAULT_LANE_CHANGE_LENGTH_M: f64 = 9.0;

/// Straight between lane changes, metres: 1.2 s at 5 m/s, so the yaw rate jumps from
/// about 0.76 rad/s to 0 and back within one sample of a 10 Hz lidar.
pub const DEFAULT_LANE_CHANGE_STRAIGHT_M: f64 = 6.0;

/// Height of the sensor origin above the road, metres: the KITTI car's Velodyne mount.
pub const DEFAULT_MOUNT_HEIGHT_M: f64 = 1.73;

/// Yaw rate of the sensor in the room, rad/s: slow enough that a frame looks static
/// (0.6° per 100 ms revolution) while the heading still changes over a run.
pub const DEFAULT_ROOM_YAW_RATE_RAD_S: f64 = 0.1;

/// A car driving along the street (world +x) on the road surface, weaving gently.
///
/// Position at time t: `x = start_x + d(t)`, with `d = speed t` when the drive starts at
/// speed and, with `accel_mps2 > 0`, `d = a t² / 2` until the speed is reached
/// (`T = speed / a`) and `speed T / 2 + speed (t - T)` after (at rest for t < 0); `y = lane_y + A sin(2π x / λ)`,
/// `z = road(x, y) + mount_height`. Heading follows the path tangent
/// (`yaw = atan(dy/dx)`), and pitch and roll put the sensor's z axis on the road normal:
/// `pitch = -atan(g·h)`, `roll = atan(cos(pitch) g·l)` with g the road gradient and h, l
/// the horizontal forward and left directions (the Z-Y-X solution of "x and y axes lie
/// in the road plane").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreetDrive {
    /// World x at t = 0, metres.
    pub start_x_m: f64,
    /// Speed along world x, m/s.
    pub speed_mps: f64,
    /// Acceleration from rest at t = 0 up to `speed_mps`, m/s²; 0 = already at speed.
    pub accel_mps2: f64,
    /// Lateral centre of the path, metres.
    pub lane_y_m: f64,
    /// Lateral weave amplitude, metres (0 = straight).
    pub weave_amplitude_m: f64,
    /// Weave wavelength along x, metres.
    pub weave_wavelength_m: f64,
    /// Height of the sensor origin vertically above the road surface, metres.
    pub mount_height_m: f64,
    /// The road surface the car drives on; must be the scene's
    /// ([`crate::scene::STREET_ROAD`] for [`crate::Scene::street`]).
    pub road: RoadPlane,
    /// Hard lane changes added to the path (`None`: none, the default).
    pub lane_changes: Option<LaneChanges>,
}

/// A slalom of lane changes, repeating along x with period `2 (straight + change)`:
/// straight at the lane centre, a half-cosine change of `offset_m` to the left,
/// straight, the change back. The offset `o(s) = A (1 - cos πs) / 2` over a change
/// (`s` from 0 to 1 along its length L) keeps the heading continuous, while the
/// curvature `o'' = A π² cos(πs) / (2 L²)` jumps from 0 to its maximum where a change
/// begins and back where it ends: the yaw rate changes abruptly, as in a hard swerve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChanges {
    /// Lateral offset of a change, metres, to the left (+y) of `lane_y_m`.
    pub offset_m: f64,
    /// Length along x of one change, metres (> 0).
    pub change_length_m: f64,
    /// Straight between changes, metres (>= 0).
    pub straight_length_m: f64,
}

impl Default for LaneChanges {
    fn default() -> Self {
        Self {
            offset_m: DEFAULT_LANE_CHANGE_OFFSET_M,
            change_length_m: DEFAULT_LANE_CHANGE_LENGTH_M,
            straight_length_m: DEFAULT_LANE_CHANGE_STRAIGHT_M,
        }
    }
}

impl LaneChanges {
    /// The lateral offset (metres) and its slope `do/dx` at `x_m`.
    fn offset_at(&self, x_m: f64) -> (f64, f64) {
        let (a, l, straight) = (
            self.offset_m,
            self.change_length_m,
            self.straight_length_m.max(0.0),
        );
        if l.is_nan() || l <= 0.0 {
            return (0.0, 0.0);
        }
        let period = 2.0 * (straight + l);
        let u = x_m.rem_euclid(period);
        let pi = std::f64::consts::PI;
        if u < straight {
            (0.0, 0.0)
        } else if u < straight + l {
            let s = (u - straight) / l;
            (
                a * (1.0 - (pi * s).cos()) / 2.0,
                a * pi * (pi * s).sin() / (2.0 * l),
            )
        } else if u < 2.0 * straight + l {
            (a, 0.0)
        } else {
            let s = (u - 2.0 * straight - l) / l;
            (
                a * (1.0 + (pi * s).cos()) / 2.0,
                -a * pi * (pi * s).sin() / (2.0 * l),
            )
        }
    }
}

impl Default for StreetDrive {
    fn default() -> Self {
        Self {
            start_x_m: 0.0,
            speed_mps: DEFAULT_DRIVE_SPEED_MPS,
            accel_mps2: 0.0,
            lane_y_m: DEFAULT_LANE_Y_M,
            weave_amplitude_m: DEFAULT_WEAVE_AMPLITUDE_M,
            weave_wavelength_m: DEFAULT_WEAVE_WAVELENGTH_M,
            mount_height_m: DEFAULT_MOUNT_HEIGHT_M,
            road: crate::scene::STREET_ROAD,
            lane_changes: None,
        }
    }
}

/// A smooth sensor path: the pose as a function of time since the simulation started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Trajectory {
    /// Standing at `pose`, turning about world z at a constant rate.
    Turning {
        /// The pose at t = 0.
        pose: Pose,
        /// Yaw rate, rad/s, counter-clockwise seen from above (0 = static).
        yaw_rate_rad_s: f64,
    },
    /// Level, in a straight line at constant speed.
    Straight {
        /// Position at t = 0, metres.
        start_m: [f64; 3],
        /// Heading, radians; the sensor looks and moves this way.
        yaw_rad: f64,
        /// Speed, m/s.
        speed_mps: f64,
    },
    /// Driving down the street.
    Street(StreetDrive),
}

impl Trajectory {
    /// The room's default: standing at the room centre at the height [`crate::Room`]
    /// places its sensor, turning slowly.
    pub fn room(room: &crate::Room) -> Self {
        Self::Turning {
            pose: Pose {
                position_m: [0.0, 0.0, f64::from(room.floor_depth_m)],
                ..Pose::default()
            },
            yaw_rate_rad_s: DEFAULT_ROOM_YAW_RATE_RAD_S,
        }
    }

    /// The street's default: [`StreetDrive::default`].
    pub fn street() -> Self {
        Self::Street(StreetDrive::default())
    }

    /// The street's default drive, but starting at rest and accelerating at
    /// [`DEFAULT_START_ACCEL_MPS2`]: what a recorded drive looks like.
    pub fn street_from_rest() -> Self {
        Self::Street(StreetDrive {
            accel_mps2: DEFAULT_START_ACCEL_MPS2,
            ..StreetDrive::default()
        })
    }

    /// The street at speed with hard turns: no weave, a slalom of [`LaneChanges::default`]
    /// between y = -3 m and -0.5 m (yaw rates up to 0.76 rad/s that switch on and off
    /// within a frame), for measuring a motion prediction against constant velocity.
    pub fn street_turns() -> Self {
        Self::Street(StreetDrive {
            lane_y_m: DEFAULT_TURNS_LANE_Y_M,
            weave_amplitude_m: 0.0,
            lane_changes: Some(LaneChanges::default()),
            ..StreetDrive::default()
        })
    }

    /// The sensor pose `time_s` seconds after the simulation started.
    pub fn pose_at(&self, time_s: f64) -> Pose {
        match *self {
            Self::Turning {
                pose,
                yaw_rate_rad_s,
            } => Pose {
                yaw_rad: wrap_pi(pose.yaw_rad + yaw_rate_rad_s * time_s),
                ..pose
            },
            Self::Straight {
                start_m,
                yaw_rad,
                speed_mps,
            } => {
                let (s, c) = yaw_rad.sin_cos();
                let d = speed_mps * time_s;
                Pose {
                    position_m: [start_m[0] + c * d, start_m[1] + s * d, start_m[2]],
                    yaw_rad,
                    ..Pose::default()
                }
            }
            Self::Street(drive) => drive.pose_at(time_s),
        }
    }
}

impl StreetDrive {
    /// Distance driven along x by `time_s`.
    fn distance_m(&self, time_s: f64) -> f64 {
        let v = self.speed_mps;
        if self.accel_mps2.is_nan() || self.accel_mps2 <= 0.0 || v == 0.0 {
            return v * time_s;
        }
        let ramp_s = v.abs() / self.accel_mps2;
        let t = time_s.max(0.0);
        if t < ramp_s {
            0.5 * (v / ramp_s) * t * t
        } else {
            0.5 * v * ramp_s + v * (t - ramp_s)
        }
    }

    fn pose_at(&self, time_s: f64) -> Pose {
        let x = self.start_x_m + self.distance_m(time_s);
        let (mut y, mut dy_dx) = (self.lane_y_m, 0.0);
        if self.weave_wavelength_m > 0.0 {
            let k = std::f64::consts::TAU / self.weave_wavelength_m;
            let (s, c) = (k * x).sin_cos();
            y += self.weave_amplitude_m * s;
            dy_dx = self.weave_amplitude_m * k * c;
        }
        if let Some(changes) = &self.lane_changes {
            let (offset, slope) = changes.offset_at(x);
            y += offset;
            dy_dx += slope;
        }
        // Driving backwards (negative speed) still faces +x: the car reverses.
        let yaw = dy_dx.atan();
        let (sy, cy) = yaw.sin_cos();
        let (gx, gy) = (self.road.slope, self.road.crossfall);
        let pitch = -(gx * cy + gy * sy).atan();
        let roll = (pitch.cos() * (-gx * sy + gy * cy)).atan();
        let z = self.road.height_m(x, y) + self.mount_height_m;
        Pose {
            position_m: [x, y, z],
            yaw_rad: yaw,
            pitch_rad: pitch,
            roll_rad: roll,
        }
    }
}

/// `a` wrapped into (-π, π].
pub(crate) fn wrap_pi(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let w = a - tau * (a / tau).round();
    if w <= -std::f64::consts::PI {
        w + tau
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < tol)
    }

    #[test]
    fn a_drive_from_rest_accelerates_then_cruises() {
        let Trajectory::Street(drive) = Trajectory::street_from_rest() else {
            unreachable!()
        };
        let x = |t: f64| drive.pose_at(t).position_m[0];
        let v = |t: f64| (x(t + 1e-4) - x(t - 1e-4)) / 2e-4;
        assert_eq!(x(-1.0), x(0.0));
        assert!(v(0.0).abs() < 1e-3, "starts at rest: {}", v(0.0));
        let ramp_s = drive.speed_mps / drive.accel_mps2;
        assert!((v(ramp_s / 2.0) - drive.speed_mps / 2.0).abs() < 1e-6);
        assert!((v(ramp_s + 3.0) - drive.speed_mps).abs() < 1e-6);
        // Continuous where the ramp ends.
        assert!((x(ramp_s + 1e-9) - x(ramp_s - 1e-9)).abs() < 1e-6);
        assert!((x(ramp_s) - 0.5 * drive.speed_mps * ramp_s).abs() < 1e-9);
    }

    #[test]
    fn quaternion_and_matrix_agree() {
        let pose = Pose {
            position_m: [1.0, 2.0, 3.0],
            yaw_rad: 0.7,
            pitch_rad: -0.2,
            roll_rad: 0.3,
        };
        let [qx, qy, qz, qw] = pose.quaternion_xyzw();
        assert!((qx * qx + qy * qy + qz * qz + qw * qw - 1.0).abs() < 1e-12);
        // Rotate v by q: v' = v + 2 qw (u x v) + 2 u x (u x v), u = (qx, qy, qz).
        let v = [0.3, -1.2, 0.5];
        let u = [qx, qy, qz];
        let cross = |a: [f64; 3], b: [f64; 3]| {
            [
                a[1] * b[2] - a[2] * b[1],
                a[2] * b[0] - a[0] * b[2],
                a[0] * b[1] - a[1] * b[0],
            ]
        };
        let uv = cross(u, v);
        let uuv = cross(u, uv);
        let by_q = [0, 1, 2].map(|i| v[i] + 2.0 * qw * uv[i] + 2.0 * uuv[i]);
        assert!(close(by_q, rotate(&pose.rotation(), v), 1e-12));
    }

    #[test]
    fn composing_a_mount_maps_sensor_points_through_the_base() {
        let world_from_base = Pose {
            position_m: [10.0, -3.0, 0.2],
            yaw_rad: 0.4,
            pitch_rad: -0.02,
            roll_rad: 0.01,
        };
        let base_from_sensor = Pose {
            position_m: [3.6, 0.0, 0.6],
            yaw_rad: -0.3,
            pitch_rad: 0.1,
            roll_rad: 0.05,
        };
        let world_from_sensor = world_from_base.compose(&base_from_sensor);
        for p in [[0.0, 0.0, 0.0], [5.0, -1.0, 2.0], [-3.0, 4.0, -0.5]] {
            let twice = world_from_base.sensor_to_world(base_from_sensor.sensor_to_world(p));
            assert!(close(world_from_sensor.sensor_to_world(p), twice, 1e-12));
        }
        // Angles round-trip through the matrix, also at gimbal lock.
        let back = Pose::from_rotation(&base_from_sensor.rotation(), [0.0; 3]);
        assert!((back.yaw_rad - base_from_sensor.yaw_rad).abs() < 1e-12);
        assert!((back.pitch_rad - base_from_sensor.pitch_rad).abs() < 1e-12);
        assert!((back.roll_rad - base_from_sensor.roll_rad).abs() < 1e-12);
        let down = Pose {
            pitch_rad: std::f64::consts::FRAC_PI_2,
            yaw_rad: 0.3,
            ..Pose::default()
        };
        let locked = Pose::from_rotation(&down.rotation(), [0.0; 3]);
        let v = [1.0, 2.0, 3.0];
        assert!(close(
            locked.sensor_to_world(v),
            down.sensor_to_world(v),
            1e-12
        ));
    }

    #[test]
    fn world_to_sensor_inverts_sensor_to_world() {
        let pose = Pose {
            position_m: [10.0, -3.0, 1.5],
            yaw_rad: 2.0,
            pitch_rad: 0.1,
            roll_rad: -0.05,
        };
        let p = [4.0, 5.0, -1.0];
        assert!(close(
            pose.world_to_sensor(pose.sensor_to_world(p)),
            p,
            1e-12
        ));
        // Yaw alone: the sensor's forward axis points along the heading.
        let yawed = Pose {
            yaw_rad: std::f64::consts::FRAC_PI_2,
            ..Pose::default()
        };
        assert!(close(
            yawed.sensor_to_world([1.0, 0.0, 0.0]),
            [0.0, 1.0, 0.0],
            1e-12
        ));
    }

    #[test]
    fn street_drive_sits_on_the_road_plane_with_axes_in_it() {
        let drive = StreetDrive::default();
        for i in 0..100 {
            let t = f64::from(i) * 0.37;
            let pose = Trajectory::Street(drive).pose_at(t);
            let [x, y, z] = pose.position_m;
            assert!((x - drive.speed_mps * t).abs() < 1e-9);
            assert!((y - drive.lane_y_m).abs() <= drive.weave_amplitude_m + 1e-9);
            assert!((z - drive.road.height_m(x, y) - drive.mount_height_m).abs() < 1e-9);
            // The sensor's forward and left axes have the slope of the road plane.
            let r = pose.rotation();
            for axis in [0, 1] {
                let v = [r[0][axis], r[1][axis], r[2][axis]];
                let rise = drive.road.slope * v[0] + drive.road.crossfall * v[1];
                assert!((v[2] - rise).abs() < 1e-12, "axis {axis} at t {t}");
            }
        }
        // The heading follows the weave: yaw is the path tangent.
        let a = Trajectory::Street(drive).pose_at(1.0);
        let b = Trajectory::Street(drive).pose_at(1.001);
        let tangent = (b.position_m[1] - a.position_m[1]).atan2(b.position_m[0] - a.position_m[0]);
        assert!(
            (tangent - a.yaw_rad).abs() < 1e-3,
            "{tangent} vs {}",
            a.yaw_rad
        );
    }

    #[test]
    fn straight_and_turning_move_as_described() {
        let line = Trajectory::Straight {
            start_m: [-5.0, 0.0, 1.8],
            yaw_rad: 0.0,
            speed_mps: 10.0,
        };
        assert!(close(line.pose_at(0.5).position_m, [0.0, 0.0, 1.8], 1e-12));
        let turn = Trajectory::Turning {
            pose: Pose::default(),
            yaw_rate_rad_s: 1.0,
        };
        assert!((turn.pose_at(0.25).yaw_rad - 0.25).abs() < 1e-12);
        assert!(wrap_pi(turn.pose_at(7.0).yaw_rad - 7.0).abs() < 1e-9);
    }

    #[test]
    fn the_lane_change_drive_stays_on_the_road_and_turns_hard() {
        let turns = Trajectory::street_turns();
        let Trajectory::Street(drive) = turns else {
            unreachable!()
        };
        let yaw_rate = |t: f64| {
            wrap_pi(turns.pose_at(t + 1e-4).yaw_rad - turns.pose_at(t - 1e-4).yaw_rad) / 2e-4
        };
        let (mut max_rate, mut max_jump, mut min_y, mut max_y) = (0.0f64, 0.0f64, 0.0f64, -10.0f64);
        for i in 0..6000 {
            let t = f64::from(i) * 0.01;
            let pose = turns.pose_at(t);
            let [x, y, z] = pose.position_m;
            // In the right driving lane, never across the centre line: |y| < 4 m.
            assert!(y > -3.0 - 1e-9 && y < -0.5 + 1e-9, "y {y} at t {t}");
            assert!((z - drive.road.height_m(x, y) - drive.mount_height_m).abs() < 1e-9);
            assert!(
                pose.yaw_rad.abs() < 0.5,
                "heading {} at t {t}",
                pose.yaw_rad
            );
            min_y = min_y.min(y);
            max_y = max_y.max(y);
            let rate = yaw_rate(t);
            max_rate = max_rate.max(rate.abs());
            max_jump = max_jump.max((yaw_rate(t + 0.1) - rate).abs());
        }
        assert!(min_y < -2.99 && max_y > -0.51, "{min_y}..{max_y}");
        // Up to 0.76 rad/s (A π² v / 2L² over the change, less the 1 / (1 + o'²)
        // of a heading at 0), switching on within one 10 Hz frame.
        assert!(max_rate > 0.7 && max_rate < 0.8, "{max_rate}");
        assert!(max_jump > 0.6, "{max_jump}");
        // The existing drives are untouched.
        assert_eq!(StreetDrive::default().lane_changes, None);
    }
}
