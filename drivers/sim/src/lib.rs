//! A simulated sensor: a scene ray-cast into points, so graphs run without hardware.
//!
//! Three simulators live here, all pure (no files, sockets or clocks; the caller owns
//! I/O and pacing):
//!
//! - [`Scanner`] casts the static [`Room`] into [`lidarflow_cloud::Point`]s directly,
//!   and [`noisy`] perturbs them per frame (the `synthetic` node kind).
//! - [`PacketSimulator`] is a spinning VLP-16: it casts a [`Scene`] (the room, or a
//!   street built from a seed) from a sensor moving along a [`Trajectory`], evaluating
//!   the pose at every laser firing so scans carry real motion skew, adds range noise
//!   and dropouts, and encodes genuine 1206-byte VLP-16 data packets, so everything
//!   downstream runs the real decode path. With each packet it reports the ground truth
//!   of all 384 firings ([`GroundTruth`]: class, object id, whether it returned), and
//!   [`PacketSimulator::pose_at_ns`] gives the sensor trajectory.
//!
//! ```
//! use lidarflow_sim::{GroundTruth, PacketSimulator, Scene, Trajectory, Vlp16Config};
//! let mut sim = PacketSimulator::new(Scene::street(7), Trajectory::street(), Vlp16Config::default())
//!     .expect("the default configuration is valid");
//! let mut packet = [0u8; 1206];
//! let mut truth = [GroundTruth::default(); 384];
//! let stamp = sim.next_packet(&mut packet, &mut truth);
//! assert_eq!(&packet[0..2], &[0xFF, 0xEE]);
//! assert_eq!(stamp.index, 0);
//! ```
//!
//! - [`OusterSimulator`] is a spinning Ouster OS1 (OS1-64 at 1024x10 by default;
//!   16-128 channels, 512/1024/2048 columns at 10 or 20 Hz): it casts the same scenes
//!   for every pixel from the pose at its column's time, and encodes genuine lidar
//!   packets of profile RNG19_RFL8_SIG16_NIR16 (see below), one [`GroundTruth`] per
//!   pixel; [`OusterSimulator::metadata_json`] gives the sensor metadata they decode with.
//!
//! # The simulated Ouster
//!
//! Packets follow spec §2 (`shared/spec/lidar_formats.md`): a STANDARD 32-byte header
//! (packet type 1, frame id u16 wrapping at 65536, init id, serial), 16 columns of
//! (timestamp ns, measurement id, status valid, H pixels of range mm / reflectivity /
//! signal / near-IR), and a 32-byte footer ending in the CRC-64/XZ of the packet when
//! [`OusterConfig::firmware`] is 3.0 or later (the default, "v3.0.1"). Row u looks
//! along altitude `16.6° - 33.2° u / (H - 1)` (top row first) and azimuth offset
//! 3.1°, 1.0°, -1.0°, -3.1° by `u mod 4`; `pixel_shift_by_row` is that offset in
//! columns, rounded. The ray of pixel (row u, measurement id v) is the inverse of §2.7's
//! XYZ: from the beam origin 15.806 mm out from the lidar axis at the encoder angle
//! `2π (1 - v/W)`, through the `lidar_to_sensor_transform` (a half turn about z, lidar
//! origin 36.18 mm above the sensor origin), so ouster-sdk's formula (and
//! `lidarflow-ouster`) turns the range back into the surface point, in the same sensor
//! frame the trajectory poses. Columns are 1 s / (W fps) apart from
//! [`OusterConfig::start_epoch_ns`] (PTP time); the pose is evaluated per column.
//! Noise, dropouts and the maximum range work as for the VLP-16, keyed by
//! (seed, packet, column, row). Truth entry `col H + row` of a packet is pixel (row) of
//! its column `col`; a decoder emits the returns (range > 0) in exactly that order.
//!
//! ```
//! use lidarflow_sim::{GroundTruth, OusterConfig, OusterSimulator, Scene, Trajectory};
//! let mut sim = OusterSimulator::new(Scene::street(7), Trajectory::street(), OusterConfig::default())
//!     .expect("the default configuration is valid");
//! let mut packet = vec![0u8; sim.packet_bytes()];
//! let mut truth = vec![GroundTruth::default(); sim.pixels_per_packet()];
//! let stamp = sim.next_packet(&mut packet, &mut truth).expect("buffers of the right size");
//! assert_eq!((packet.len(), sim.packets_per_frame(), stamp.index), (12_544, 64, 0));
//! assert!(sim.metadata_json().contains("\"lidar_mode\": \"1024x10\""));
//! ```
//!
//! The simulated Ouster's IMU: [`OusterSimulator::imu_packet`] makes the legacy 48-byte
//! IMU packet (spec §2.8, UDP port 7503) for any time, what an ideal IMU on the sensor
//! reads (no noise or bias): the specific force (acceleration minus gravity; at rest on
//! level ground `(0, 0, +1)` g) and the angular rate, along the sensor axes, from the
//! trajectory by central differences over [`IMU_DIFFERENCE_STEP_S`] (1 ms), at the
//! IMU's place in the metadata's `imu_to_sensor_transform` (identity rotation, so IMU
//! axes = sensor axes). A real OS sends one every [`OUSTER_IMU_PERIOD_NS`] (100 Hz):
//! [`OusterSimulator::imu_time_ns`]. On the street the sensor's axes lie in the road
//! plane, so at constant speed on a straight the IMU reads gravity tilted by the 1 %
//! slope and the 2 % crossfall: about (0.098, 0.196, 9.804) m/s², not (0, 0, 9.807).
//!
//! ```
//! use lidarflow_sim::{OusterConfig, OusterSimulator, Scene, Trajectory};
//! let sim = OusterSimulator::new(Scene::street(7), Trajectory::street(), OusterConfig::default())
//!     .expect("the default configuration is valid");
//! let mut imu = [0u8; 48];
//! sim.imu_packet(sim.imu_time_ns(100), &mut imu);
//! let accel_z_g = f32::from_le_bytes([imu[32], imu[33], imu[34], imu[35]]);
//! assert!((accel_z_g - 1.0).abs() < 0.01);
//! ```
//!
//! # Rigs
//!
//! A robot may carry several sensors. Either simulator casts from a sensor mounted on a
//! robot when its configuration has a `base_from_sensor` pose
//! ([`Vlp16Config::base_from_sensor`], [`OusterConfig::base_from_sensor`]): the
//! [`Trajectory`] is then the path of the robot's base frame, and the sensor pose at
//! every firing is `base ∘ base_from_sensor` ([`Pose::compose`]); without one (the
//! default) the trajectory is the sensor's own path and the packets are what they always
//! were. A [`Rig`] names its sensors, each a [`RigModel`] at a mount ([`RigSensor`]:
//! `xyz_m` and `rpy_deg` exactly as a graph node's `mount`, [`RigSensor::mount_toml`]
//! writes it). [`rig_scene_and_base_trajectory`] gives the base's path (the street
//! drive's path on the road surface: base origin on the road, x along the heading, z on
//! the road normal) and [`rig_simulator`] a sensor's simulator on it; sensors built with
//! the same scene, seed and start time see one drive on one clock. A sensor-frame point
//! `p` is `mount.apply(p)` in the robot frame ([`RigSensor::mount`], what a decoder with
//! that mount emits) and `base.sensor_to_world` of that in the world.
//!
//! The built-in [`Rig::two_lidars`] (`two-lidars`, what `lidarflow sim --rig two-lidars`
//! writes): a VLP-16 `roof` at `xyz_m = [0, 0, 1.9]`, level, and an OS1-64 1024x10
//! `front` at the front bumper, `xyz_m = [3.6, 0, 0.6]`, pitched 5° down
//! (`rpy_deg = [0, 5, 0]`).
//!
//! ```
//! use lidarflow_sim::{rig_simulator, Rig, RigSimulator, SimScene, StreetStart};
//! let rig = Rig::two_lidars();
//! let front = rig.sensor("front").expect("two-lidars has a front sensor");
//! assert_eq!(
//!     front.mount_toml(),
//!     "mount = { xyz_m = [3.6, 0.0, 0.6], rpy_deg = [0.0, 5.0, 0.0] }"
//! );
//! let sim = rig_simulator(front, SimScene::Street, 7, 600, 0, StreetStart::default())
//!     .expect("the rig's sensors are valid");
//! assert!(matches!(sim, RigSimulator::Ouster(_)));
//! ```
//!
//! # The street
//!
//! World frame: x along the street, y left, z up. The road is the plane
//! `z = 0.01 x + 0.02 y` between curbs at y = ±5.5 m ([`ROAD_HALF_WIDTH_M`]); the
//! curbs are 0.15 m high with a 0.15 m top stone (class curb); the sidewalks are 3 m
//! wide with a 2 % cross slope; the building line is at |y| = 8.5 m, some buildings set
//! back up to 1.5 m, with 2.5-5 m alleys between some. Buildings have 2-7 floors of
//! 2.9-3.4 m, a grid of window recesses (0.12-0.3 m deep) and a door recess
//! (0.3-1 m deep). Poles (radius 0.07-0.13 m, 5.5-8.5 m tall, some with a
//! retro-reflective sign plate) stand 0.6 m in from the curb line; trees (trunk
//! cylinder, ellipsoid crown) 1.3 m in; cars (body, cabin, four wheels; some vans) are
//! parked in the 2 m parking lanes; three cars drive in the left lane towards -x at
//! 8-11 m/s; sixteen pedestrians (cylinder and head) walk both ways on both sidewalks.
//! The layout repeats every 300 m ([`STREET_TILE_LENGTH_M`]); each repetition's
//! objects are distinct instances. The default drive ([`StreetDrive`]) goes down the
//! right lane at 5 m/s (or starts at rest: [`Trajectory::street_from_rest`]), weaving ±1 m over 80 m, the sensor 1.73 m above the road with
//! its axes in the road plane.
//!
//! # Noise and dropouts
//!
//! Per firing, keyed by (seed, packet, block, channel) with SplitMix64, so any packet
//! can be re-made alone: a dropout with [`Vlp16Config::dropout_probability`] (the
//! packet then carries distance 0, the truth [`Echo::Dropout`]); otherwise the range
//! error of [`RangeNoise`] (uniform, or gaussian by Box-Muller clamped at ±4σ) is added
//! along the ray before the 2 mm quantisation. Surfaces beyond
//! [`Vlp16Config::max_range_m`] give no return ([`Echo::Miss`]).
//!
//! # Ground-truth files
//!
//! **Trajectory: TUM** ([`write_tum_pose`], [`parse_tum_line`]). One text line per
//! pose, `t x y z qx qy qz qw`: t in seconds since the Unix epoch with nine decimals,
//! the sensor origin in the world frame in metres, and the `world_from_sensor`
//! rotation as a unit quaternion (qw >= 0). Lines starting with `#` are comments
//! ([`TUM_HEADER`]). Writing one line per packet, at its first firing time, gives
//! 753.5 Hz.
//!
//! **Labels: LFGT** ([`write_labels_header`], [`write_labels_packet`],
//! [`read_labels_packet`]). Little-endian binary. An 8-byte header: the magic
//! `LFGT`, version u16 = 1, returns per packet u16 = 384. Then one 2320-byte record per
//! packet: packet index u64, first firing time u64 (ns since the epoch), and 384 labels
//! in the packet's (block, channel) order — entry `32 block + channel` — of 6 bytes
//! each: class u8 ([`Class`] value), echo u8 (0 miss, 1 hit, 2 dropout), object id u32
//! (0 = stuff; see [`GroundTruth::object_id`]). A label for every firing, returned or
//! not, keeps records fixed-size and aligned with the packet; a point decoded from
//! (packet, block, channel) finds its label without any search. **Labels: CSV**
//! ([`write_labels_csv_packet`], [`LABELS_CSV_HEADER`]) has one row
//! `packet,block,channel,class,object_id` per returned point only, for eyes and
//! spreadsheets.

pub mod ouster;
mod ouster_config;
mod ouster_imu;
mod ouster_meta;
mod pose;
mod rig;
mod rng;
mod room;
pub mod scene;
mod setup;
mod truth;
pub mod vlp16;

pub use ouster::{
    BeamRay, OusterConfig, OusterConfigError, OusterSimulator, PacketBufferError,
    DEFAULT_OUSTER_CHANNELS, DEFAULT_OUSTER_COLUMNS_PER_FRAME, DEFAULT_OUSTER_FIRMWARE,
    DEFAULT_OUSTER_FPS, DEFAULT_OUSTER_INIT_ID, DEFAULT_OUSTER_SERIAL_NUMBER,
    IMU_DIFFERENCE_STEP_S, OUSTER_IMU_PACKET_BYTES, OUSTER_IMU_PERIOD_NS, OUSTER_IMU_PORT,
    OUSTER_LIDAR_PORT, OUSTER_MAX_ENCODABLE_RANGE_M,
};
pub use pose::{
    LaneChanges, Pose, StreetDrive, Trajectory, DEFAULT_DRIVE_SPEED_MPS,
    DEFAULT_LANE_CHANGE_LENGTH_M, DEFAULT_LANE_CHANGE_OFFSET_M, DEFAULT_LANE_CHANGE_STRAIGHT_M,
    DEFAULT_LANE_Y_M, DEFAULT_MOUNT_HEIGHT_M, DEFAULT_ROOM_YAW_RATE_RAD_S,
    DEFAULT_START_ACCEL_MPS2, DEFAULT_TURNS_LANE_Y_M, DEFAULT_WEAVE_AMPLITUDE_M,
    DEFAULT_WEAVE_WAVELENGTH_M,
};
pub use rig::{
    Rig, RigModel, RigSensor, RIG_NAMES, TWO_LIDARS_FRONT_RPY_DEG, TWO_LIDARS_FRONT_XYZ_M,
    TWO_LIDARS_RIG, TWO_LIDARS_ROOF_XYZ_M,
};
pub use room::{noisy, Aabb, Room, Scanner, MAX_RANGE_M, VLP16_ELEVATION_DEG};
pub use scene::{
    Class, Hit, RoadPlane, Scene, CURB_HEIGHT_M, ROAD_HALF_WIDTH_M, STREET_ROAD,
    STREET_TILE_LENGTH_M,
};
pub use setup::{
    rig_scene_and_base_trajectory, rig_simulator, scene_and_trajectory, vlp16_simulator, RigError,
    RigSimulator, SimScene, StreetStart,
};
pub use truth::{
    parse_tum_line, read_labels_header, read_labels_packet, write_labels_csv_packet,
    write_labels_header, write_labels_packet, write_tum_pose, TumParseError, TumPose,
    LABELS_CSV_HEADER, LABELS_HEADER_BYTES, LABELS_MAGIC, LABELS_VERSION, LABEL_RECORD_BYTES,
    TUM_HEADER,
};
pub use vlp16::{
    firing_offset_ns, ConfigError, Echo, GroundTruth, PacketSimulator, PacketStamp, RangeNoise,
    Vlp16Config, DATA_PACKET_BYTES, POSITION_PACKET_BYTES, RETURNS_PER_PACKET,
};

#[cfg(test)]
mod ouster_tests;
#[cfg(test)]
mod packet_tests;
