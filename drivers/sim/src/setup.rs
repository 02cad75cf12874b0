//! The simulator set up by name: the scenes `sim://SCENE` and `lidarflow sim` offer, the
//! sensor's path through each, and a VLP-16 simulator driving it.

use crate::{
    ConfigError, PacketSimulator, Room, Scene, StreetDrive, Trajectory, Vlp16Config,
    DEFAULT_START_ACCEL_MPS2,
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
