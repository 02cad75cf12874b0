//! The simulator set up by name: the scenes `sim://SCENE` and `lidarflow sim` offer, the
//! sensor's path through each, and a VLP-16 simulator driving it; for a [`crate::Rig`],
//! the robot base's path and a simulator per mounted sensor.

use crate::{
    ConfigError, OusterConfig, OusterConfigError, OusterSimulator, PacketSimulator, Pose, RigModel,
    RigSensor, Room, Scene, StreetDrive, Trajectory, Vlp16Config, DEFAULT_START_ACCEL_MPS2,
};

/// The built-in scenes of `sim://`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SimScene {
    /// A street: road, sidewalks, facades, poles, trees, parked and moving cars, people.
    Street,
    /// The indoor room.
    Room,
}

/// Where and how the simulated street drive starts.
#[derive(Debug, Clone, Copy, Default)]
pub struct StreetStart {
    /// Start at rest and accelerate (instead of at 5 m/s from the first packet).
    pub from_rest: bool,
    /// World x of the start, metres along the street.
    pub start_x_m: f64,
}

/// The scene `scene` (street objects from `seed`) and the sensor's path through it.
pub fn scene_and_trajectory(scene: SimScene, seed: u64, start: StreetStart) -> (Scene, Trajectory) {
    match scene {
        SimScene::Street => {
            let mut drive = StreetDrive {
                start_x_m: start.start_x_m,
                ..StreetDrive::default()
            };
            if start.from_rest {
                drive.accel_mps2 = DEFAULT_START_ACCEL_MPS2;
            }
            (Scene::street(seed), Trajectory::Street(drive))
        }
        SimScene::Room => {
            let room = Room::default();
            (Scene::room(&room), Trajectory::room(&room))
        }
    }
}

/// A VLP-16 simulator at `rpm` in `scene`, its clock starting at `start_epoch_ns`.
pub fn vlp16_simulator(
    scene: SimScene,
    seed: u64,
    rpm: u32,
    start_epoch_ns: u64,
    start: StreetStart,
) -> Result<PacketSimulator, ConfigError> {
    let (scene, trajectory) = scene_and_trajectory(scene, seed, start);
    let config = Vlp16Config {
        rpm,
        seed,
        start_epoch_ns,
        ..Vlp16Config::default()
    };
    PacketSimulator::new(scene, trajectory, config)
}

/// The scene `scene` and the path of a robot's base frame through it, for sensors
/// mounted on the robot ([`rig_simulator`]): the path of [`scene_and_trajectory`]
/// lowered onto the ground. In the street the base origin is on the road surface under
/// the drive's path (the single-sensor drive's sensor was 1.73 m above it), its x axis
/// along the heading and z on the road normal; in the room it is on the floor at the
/// room centre, turning as the single sensor does.
pub fn rig_scene_and_base_trajectory(
    scene: SimScene,
    seed: u64,
    start: StreetStart,
) -> (Scene, Trajectory) {
    let (scene, trajectory) = scene_and_trajectory(scene, seed, start);
    let base = match trajectory {
        Trajectory::Street(drive) => Trajectory::Street(StreetDrive {
            mount_height_m: 0.0,
            ..drive
        }),
        Trajectory::Turning {
            pose,
            yaw_rate_rad_s,
        } => Trajectory::Turning {
            pose: Pose {
                position_m: [pose.position_m[0], pose.position_m[1], 0.0],
                ..pose
            },
            yaw_rate_rad_s,
        },
        other => other,
    };
    (scene, base)
}

/// The simulator of one rig sensor.
#[derive(Debug, Clone)]
pub enum RigSimulator {
    /// A VLP-16.
    Vlp16(Box<PacketSimulator>),
    /// An Ouster.
    Ouster(Box<OusterSimulator>),
}

/// Why [`rig_simulator`] could not set a sensor up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    /// The VLP-16 refused its configuration.
    #[error("VLP-16: {0}")]
    Vlp16(ConfigError),
    /// The Ouster refused its configuration.
    #[error("Ouster: {0}")]
    Ouster(OusterConfigError),
}

/// The simulator of `sensor` on a robot driving [`rig_scene_and_base_trajectory`] in
/// `scene` (street objects, noise and dropouts from `seed`), its clock starting at
/// `start_epoch_ns`: every sensor of a rig built with the same arguments sees the same
/// drive from its mount, on the same clock. `rpm` is the VLP-16's rotation rate (an
/// Ouster's rate is in its [`RigModel`]).
pub fn rig_simulator(
    sensor: &RigSensor,
    scene: SimScene,
    seed: u64,
    rpm: u32,
    start_epoch_ns: u64,
    start: StreetStart,
) -> Result<RigSimulator, RigError> {
    let (scene, base) = rig_scene_and_base_trajectory(scene, seed, start);
    let base_from_sensor = Some(sensor.base_from_sensor());
    match sensor.model {
        RigModel::Vlp16 => {
            let config = Vlp16Config {
                rpm,
                seed,
                start_epoch_ns,
                base_from_sensor,
                ..Vlp16Config::default()
            };
            PacketSimulator::new(scene, base, config)
                .map(|sim| RigSimulator::Vlp16(Box::new(sim)))
                .map_err(RigError::Vlp16)
        }
        RigModel::Ouster {
            channels,
            columns_per_frame,
            frames_per_second,
        } => {
            let config = OusterConfig {
                channels,
                columns_per_frame,
                frames_per_second,
                seed,
                start_epoch_ns,
                base_from_sensor,
                ..OusterConfig::default()
            };
            OusterSimulator::new(scene, base, config)
                .map(|sim| RigSimulator::Ouster(Box::new(sim)))
                .map_err(RigError::Ouster)
        }
    }
}
