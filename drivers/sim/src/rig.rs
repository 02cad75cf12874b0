//! Rigs: several simulated sensors on one robot, each at a known mount.
//!
//! A [`Rig`] names its sensors and says which simulator each is and where it sits in the
//! robot's base frame (REP 103: x forward, y left, z up). The trajectory a rig drives
//! ([`crate::rig_scene_and_base_trajectory`]) is the base's; each sensor casts from
//! `base ∘ mount` (the simulators' `base_from_sensor`), so every sensor sees the same
//! world from its own place, and a sensor-frame point `p` is `mount.apply(p)` in the
//! robot frame, exactly as a graph node with that `mount` emits it.

use lidarflow_cloud::Mount;

use crate::pose::Pose;
use crate::{DEFAULT_OUSTER_CHANNELS, DEFAULT_OUSTER_COLUMNS_PER_FRAME, DEFAULT_OUSTER_FPS};

/// Name of the built-in rig [`Rig::two_lidars`].
pub const TWO_LIDARS_RIG: &str = "two-lidars";

/// The rigs [`Rig::named`] knows.
pub const RIG_NAMES: [&str; 1] = [TWO_LIDARS_RIG];

/// Which simulator a rig's sensor is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigModel {
    /// A VLP-16 ([`crate::PacketSimulator`]).
    Vlp16,
    /// An Ouster OS1 ([`crate::OusterSimulator`]) in this layout.
    Ouster {
        /// Channels (rows): 16, 32, 64 or 128.
        channels: u16,
        /// Columns per rotation: 512, 1024 or 2048.
        columns_per_frame: u16,
        /// Rotations per second: 10 or 20.
        frames_per_second: u16,
    },
}

impl RigModel {
    /// The model as `lidarflow sim --model` spells it: `VLP-16`, `OS1-64`.
    pub fn name(&self) -> String {
        match self {
            Self::Vlp16 => "VLP-16".to_string(),
            Self::Ouster { channels, .. } => format!("OS1-{channels}"),
        }
    }
}

/// One sensor of a rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigSensor {
    /// Short name, unique in the rig: its output folder, and the graph node it suggests.
    pub name: String,
    /// Which simulator it is.
    pub model: RigModel,
    /// The sensor's origin in the robot's base frame, metres (x forward, y left, z up).
    pub xyz_m: [f64; 3],
    /// Its orientation: roll, pitch, yaw in degrees about the base's fixed x, then y,
    /// then z axes (tf2's `setRPY`, a graph node's `rpy_deg`; positive pitch tips the
    /// sensor's forward axis down).
    pub rpy_deg: [f64; 3],
}

impl RigSensor {
    /// The mount as the simulators take it (`base_from_sensor`): the same rotation
    /// `Rz(yaw) Ry(pitch) Rx(roll)` as [`Self::mount`], in radians.
    pub fn base_from_sensor(&self) -> Pose {
        let [roll, pitch, yaw] = self.rpy_deg.map(f64::to_radians);
        Pose {
            position_m: self.xyz_m,
            yaw_rad: yaw,
            pitch_rad: pitch,
            roll_rad: roll,
        }
    }

    /// The mount as a decoder applies it: sensor-frame points to the robot frame.
    pub fn mount(&self) -> Mount {
        Mount::from_rpy_deg(self.rpy_deg, self.xyz_m)
    }

    /// The mount in the graph file's syntax:
    /// `mount = { xyz_m = [x, y, z], rpy_deg = [roll, pitch, yaw] }`.
    pub fn mount_toml(&self) -> String {
        let list = |v: [f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
        format!(
            "mount = {{ xyz_m = {}, rpy_deg = {} }}",
            list(self.xyz_m),
            list(self.rpy_deg)
        )
    }
}

/// Height of the roof VLP-16's origin above the base frame (the road), metres: a car
/// roof (about 1.5 m) plus a mast, near the 1.73 m of the single-sensor drive.
pub const TWO_LIDARS_ROOF_XYZ_M: [f64; 3] = [0.0, 0.0, 1.9];

/// The front OS1-64's origin in the base frame, metres: 3.6 m ahead of the base origin
/// (a car's front bumper, the base origin being under the roof sensor) at bumper height.
pub const TWO_LIDARS_FRONT_XYZ_M: [f64; 3] = [3.6, 0.0, 0.6];

/// The front OS1-64's orientation, degrees (roll, pitch, yaw): pitched 5° down, so its
/// lowest beam (-16.6° - 5°) meets the road about 1.5 m ahead of the bumper, where the
/// roof sensor's lowest beam (-15° from 1.9 m) only reaches 7 m out.
pub const TWO_LIDARS_FRONT_RPY_DEG: [f64; 3] = [0.0, 5.0, 0.0];

/// Several sensors on one robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The rig's name (`two-lidars`).
    pub name: String,
    /// Its sensors, in output order.
    pub sensors: Vec<RigSensor>,
}

impl Rig {
    /// `two-lidars`: a VLP-16 `roof` at [`TWO_LIDARS_ROOF_XYZ_M`], level, and an OS1-64
    /// in 1024x10 `front` at [`TWO_LIDARS_FRONT_XYZ_M`], [`TWO_LIDARS_FRONT_RPY_DEG`].
    /// Both see the road around the car, the roof sensor from 7 m out, the front one
    /// from the bumper on.
    pub fn two_lidars() -> Self {
        Self {
            name: TWO_LIDARS_RIG.to_string(),
            sensors: vec![
                RigSensor {
                    name: "roof".to_string(),
                    model: RigModel::Vlp16,
                    xyz_m: TWO_LIDARS_ROOF_XYZ_M,
                    rpy_deg: [0.0; 3],
                },
                RigSensor {
                    name: "front".to_string(),
                    model: RigModel::Ouster {
                        channels: DEFAULT_OUSTER_CHANNELS,
                        columns_per_frame: DEFAULT_OUSTER_COLUMNS_PER_FRAME,
                        frames_per_second: DEFAULT_OUSTER_FPS,
                    },
                    xyz_m: TWO_LIDARS_FRONT_XYZ_M,
                    rpy_deg: TWO_LIDARS_FRONT_RPY_DEG,
                },
            ],
        }
    }

    /// The built-in rig called `name` (see [`RIG_NAMES`]), if there is one.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            TWO_LIDARS_RIG => Some(Self::two_lidars()),
            _ => None,
        }
    }

    /// The sensor called `name`, if the rig has one.
    pub fn sensor(&self, name: &str) -> Option<&RigSensor> {
        self.sensors.iter().find(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_mount_and_base_from_sensor_are_one_transform() {
        for sensor in Rig::two_lidars().sensors {
            let (mount, pose) = (sensor.mount(), sensor.base_from_sensor());
            for p in [[0.0, 0.0, 0.0], [10.0, -2.0, 0.5], [-3.0, 4.0, -1.0]] {
                let by_mount = mount.apply_xyz(p.map(|v| v as f32));
                let by_pose = pose.sensor_to_world(p);
                for (a, b) in by_mount.iter().zip(by_pose) {
                    assert!((f64::from(*a) - b).abs() < 1e-5, "{}: {p:?}", sensor.name);
                }
            }
        }
    }

    #[test]
    fn the_mount_is_written_in_the_graph_syntax() {
        let rig = Rig::named("two-lidars").unwrap();
        assert_eq!(
            rig.sensor("roof").unwrap().mount_toml(),
            "mount = { xyz_m = [0.0, 0.0, 1.9], rpy_deg = [0.0, 0.0, 0.0] }"
        );
        assert_eq!(
            rig.sensor("front").unwrap().mount_toml(),
            "mount = { xyz_m = [3.6, 0.0, 0.6], rpy_deg = [0.0, 5.0, 0.0] }"
        );
        assert_eq!(rig.sensor("front").unwrap().model.name(), "OS1-64");
        assert!(Rig::named("three-lidars").is_none());
    }
}
