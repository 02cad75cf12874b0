//! A simulated VLP-16: the scene ray-cast at every laser firing from the pose at that
//! instant, encoded as genuine 1206-byte data packets (and, optionally, 512-byte
//! position packets).
//!
//! Layout, angles and timing follow `shared/spec/lidar_formats.md` §1 and nothing else
//! (this encoder is the independent cross-check of the decoder):
//!
//! - data packet (§1.1): 12 blocks of 100 bytes — flag `FF EE`, azimuth u16 LE in
//!   0.01° of the block's first firing, 32 × (distance u16 LE in 2 mm, 0 = no return;
//!   reflectivity u8) — then the u32 LE timestamp of the packet's first firing in µs
//!   past the top of the hour, return mode `0x37` (strongest) and product id `0x22`.
//! - channels (§1.2): channels 0-15 are firing sequence 1 and 16-31 sequence 2 of the
//!   block; laser = channel mod 16 with elevation [`ELEVATION_DEG`], beam origin
//!   [`VERTICAL_OFFSET_MM`] above the sensor origin.
//! - timing (§1.3): block b, channel c fires `55.296 (2b + c/16) + 2.304 (c mod 16)` µs
//!   after the packet's first firing; a packet covers 24 sequences (1327.104 µs), and
//!   packets follow each other without gaps, so packet n starts n × 1327.104 µs after
//!   the simulation start.
//! - geometry (§1.6, ROS frame): a return at distance R from laser k at azimuth α is at
//!   `x = R cos ω cos α, y = -R cos ω sin α, z = R sin ω + vertical_offset_k`. The head
//!   turns clockwise seen from above at the configured rpm; the azimuth is continuous in
//!   time, so a decoder's per-firing interpolation (§1.4) recovers it to within the
//!   0.01° quantisation of the block azimuths.

use crate::pose::{add, rotate, wrap_pi, Pose, Trajectory};
use crate::rng::{splitmix64, standard_normal, unit_f64};
use crate::scene::{Candidate, Class, Ray, Scene, Sweep};

/// Bytes in a data packet's UDP payload.
pub const DATA_PACKET_BYTES: usize = 1206;
/// Bytes in a position (telemetry) packet's UDP payload (§1.7, port 8308).
pub const POSITION_PACKET_BYTES: usize = 512;
/// Firing blocks per data packet.
pub const BLOCKS_PER_PACKET: usize = 12;
/// Bytes per firing block: flag, azimuth, 32 channels of 3 bytes.
pub const BLOCK_BYTES: usize = 100;
/// Channels (returns) per block: two firing sequences of the 16 lasers.
pub const CHANNELS_PER_BLOCK: usize = 32;
/// Returns per data packet, in (block, channel) order: the ground-truth buffer's length.
pub const RETURNS_PER_PACKET: usize = BLOCKS_PER_PACKET * CHANNELS_PER_BLOCK;
/// Lasers of a VLP-16.
pub const LASERS: usize = 16;
/// The block flag as it appears on the wire (u16 LE `0xEEFF`).
pub const BLOCK_FLAG: [u8; 2] = [0xFF, 0xEE];
/// Factory byte 1204: strongest-return mode.
pub const RETURN_MODE_STRONGEST: u8 = 0x37;
/// Factory byte 1205: VLP-16 / Puck LITE.
pub const PRODUCT_ID_VLP16: u8 = 0x22;
/// Distance resolution of a VLP-16, metres per count.
pub const DISTANCE_UNIT_M: f64 = 0.002;
/// Time between two lasers of one firing sequence, ns (2.304 µs).
pub const FIRING_PERIOD_NS: u64 = 2_304;
/// Time of one firing sequence: 16 firings plus the 18.432 µs recharge, ns (55.296 µs).
pub const SEQUENCE_PERIOD_NS: u64 = 55_296;
/// Time one data packet covers: 24 firing sequences, ns (1327.104 µs).
pub const PACKET_PERIOD_NS: u64 = 24 * SEQUENCE_PERIOD_NS;
/// Elevation ω of lasers 0..15, degrees (VLP16db.yaml, VeloView VLP-16.xml).
pub const ELEVATION_DEG: [f64; LASERS] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];
/// Height of each laser's beam origin above the sensor origin, mm (VLP-16 manual
/// Table 9-1; = 41.91 mm · tan(-ω)).
pub const VERTICAL_OFFSET_MM: [f64; LASERS] = [
    11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7, -11.2,
];
/// The largest distance a 2 mm u16 can carry, metres.
pub const MAX_ENCODABLE_RANGE_M: f64 = 65_535.0 * DISTANCE_UNIT_M;

/// Rotation rate, rpm: the VLP-16's factory setting (a 10 Hz frame rate).
pub const DEFAULT_RPM: u32 = 600;
/// Slowest rotation rate the VLP-16 accepts, rpm.
pub const MIN_RPM: u32 = 300;
/// Fastest rotation rate the VLP-16 accepts, rpm.
pub const MAX_RPM: u32 = 1200;
/// Capture time of the simulation start, ns since the Unix epoch: a fixed instant
/// (2023-11-14T22:13:20Z) so runs are reproducible byte for byte; 13 min past the hour,
/// far from the hourly wrap of the packet timestamp.
pub const DEFAULT_START_EPOCH_NS: u64 = 1_700_000_000_000_000_000;
/// Range noise standard deviation, metres: the data sheet's "±3 cm typical" accuracy
/// read as a 2σ bound.
pub const DEFAULT_RANGE_SIGMA_M: f64 = 0.015;
/// Probability that a return which should be there is missing: real scans lose about
/// one in a hundred (dark, wet or specular surfaces); enough to exercise hole handling
/// without thinning the cloud.
pub const DEFAULT_DROPOUT_PROBABILITY: f64 = 0.01;
/// Farthest return, metres: the VLP-16's specified 100 m.
pub const DEFAULT_MAX_RANGE_M: f64 = 100.0;
/// Noise draws are clamped to ±this many standard deviations, so a gaussian error is
/// bounded (and a range never turns negative) without visibly changing the spread.
pub const GAUSSIAN_CLAMP_SIGMAS: f64 = 4.0;

/// Per-firing range noise, added along the ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RangeNoise {
    /// Exact ranges (up to the 2 mm quantisation).
    None,
    /// Uniform error in ±`half_width_m`.
    Uniform {
        /// Largest error, metres.
        half_width_m: f64,
    },
    /// Gaussian error with standard deviation `sigma_m`, clamped to
    /// ±[`GAUSSIAN_CLAMP_SIGMAS`] σ.
    Gaussian {
        /// Standard deviation, metres.
        sigma_m: f64,
    },
}

/// How the simulated VLP-16 is set up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vlp16Config {
    /// Rotation rate, rpm, [`MIN_RPM`]..=[`MAX_RPM`].
    pub rpm: u32,
    /// Time of the first firing of packet 0, ns since the Unix epoch.
    pub start_epoch_ns: u64,
    /// Head azimuth at the first firing of packet 0, degrees clockwise from forward.
    pub start_azimuth_deg: f64,
    /// Range noise.
    pub range_noise: RangeNoise,
    /// Probability in [0, 1] that a return within range is dropped (distance 0).
    pub dropout_probability: f64,
    /// Returns beyond this range are not reported, metres (at most
    /// [`MAX_ENCODABLE_RANGE_M`]).
    pub max_range_m: f64,
    /// Whether each beam starts at its [`VERTICAL_OFFSET_MM`] above the sensor origin,
    /// as on the real sensor. Off puts every beam origin at the sensor origin, matching
    /// decoders that use zero offsets (ROS1's VLP16db.yaml).
    pub beam_vertical_offsets: bool,
    /// Seed of the noise and dropout draws.
    pub seed: u64,
    /// Where the sensor sits on a robot: `None` (the default) makes the trajectory the
    /// sensor's own path; `Some(base_from_sensor)` makes it the path of the robot's base
    /// frame and puts the sensor at this pose in that frame (its origin in metres, its
    /// axes as Z-Y-X angles: the transform a graph node's `mount` gives, see
    /// [`crate::RigSensor`]), so the sensor pose is `base ∘ base_from_sensor`.
    pub base_from_sensor: Option<Pose>,
}

impl Default for Vlp16Config {
    fn default() -> Self {
        Self {
            rpm: DEFAULT_RPM,
            start_epoch_ns: DEFAULT_START_EPOCH_NS,
            start_azimuth_deg: 0.0,
            range_noise: RangeNoise::Gaussian {
                sigma_m: DEFAULT_RANGE_SIGMA_M,
            },
            dropout_probability: DEFAULT_DROPOUT_PROBABILITY,
            max_range_m: DEFAULT_MAX_RANGE_M,
            beam_vertical_offsets: true,
            seed: 0,
            base_from_sensor: None,
        }
    }
}

/// Why a [`Vlp16Config`] was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// The rotation rate is outside [`MIN_RPM`]..=[`MAX_RPM`].
    Rpm(u32),
    /// The dropout probability is not in [0, 1].
    DropoutProbability(f64),
    /// The noise width is negative or not finite.
    RangeNoise(f64),
    /// The maximum range is not in (0, [`MAX_ENCODABLE_RANGE_M`]].
    MaxRange(f64),
    /// The start azimuth is not finite.
    StartAzimuth(f64),
    /// A coordinate or angle of [`Vlp16Config::base_from_sensor`] is not finite.
    BaseFromSensor,
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Rpm(rpm) => write!(f, "rpm {rpm} is outside {MIN_RPM}..={MAX_RPM}"),
            Self::DropoutProbability(p) => write!(f, "dropout probability {p} is not in [0, 1]"),
            Self::RangeNoise(w) => write!(f, "range noise {w} m is negative or not finite"),
            Self::MaxRange(r) => write!(
                f,
                "maximum range {r} m is not in (0, {MAX_ENCODABLE_RANGE_M}] m"
            ),
            Self::StartAzimuth(a) => write!(f, "start azimuth {a} deg is not finite"),
            Self::BaseFromSensor => write!(f, "the sensor's mount is not finite"),
        }
    }
}

impl std::error::Error for ConfigError {}

/// What happened to one laser firing.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Echo {
    /// No surface within the maximum range: distance 0, class
    /// [`Class::Unlabelled`], object 0.
    #[default]
    Miss = 0,
    /// A return was encoded; class and object say what it hit.
    Hit = 1,
    /// A surface was in range but its return was dropped: distance 0; class and object
    /// say what it would have hit.
    Dropout = 2,
}

impl Echo {
    /// The echo stored as `value`, if there is one.
    pub fn from_u8(value: u8) -> Option<Echo> {
        match value {
            0 => Some(Echo::Miss),
            1 => Some(Echo::Hit),
            2 => Some(Echo::Dropout),
            _ => None,
        }
    }
}

/// The truth about one firing, aligned with the packet: entry `32 b + c` is block b,
/// channel c.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct GroundTruth {
    /// Instance id of the object hit; 0 for stuff (road, sidewalk, curb, buildings,
    /// room floor and walls) and misses. Street objects: the object's number within the
    /// repeating layout in the low 16 bits (1..=65535), the layout copy (tile index
    /// along x, two's complement; 0 where the street starts) in the high 16 bits.
    pub object_id: u32,
    /// Class of the surface hit.
    pub class: Class,
    /// Whether the firing returned, missed or was dropped.
    pub echo: Echo,
}

/// When a data packet was made.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PacketStamp {
    /// Packet number since the simulation start, 0-based.
    pub index: u64,
    /// Time of its first firing, ns since the Unix epoch (the packet timestamp's time).
    pub first_firing_ns: u64,
    /// Time it is captured, ns since the Unix epoch: when its firing period ends
    /// (first firing + [`PACKET_PERIOD_NS`]) — the sensor sends a packet once its
    /// blocks are filled.
    pub capture_ns: u64,
}

/// Time of firing (block, channel) after the packet's first firing, ns (§1.3:
/// `55.296 (2b + c/16) + 2.304 (c mod 16)` µs).
pub const fn firing_offset_ns(block: usize, channel: usize) -> u64 {
    SEQUENCE_PERIOD_NS * (2 * block + channel / 16) as u64
        + FIRING_PERIOD_NS * (channel % 16) as u64
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Laser {
    cos_elevation: f64,
    sin_elevation: f64,
    origin_z_m: f64,
}

/// A simulated spinning VLP-16 in a scene, on a trajectory: emits its data packets one
/// after the other, with the ground truth of every firing.
///
/// Everything is a pure function of (scene, trajectory, config, packet index):
/// [`PacketSimulator::packet`] re-makes any packet, and two simulators built alike
/// emit identical bytes. No allocation happens per packet once the candidate buffer
/// has grown to the scene's busiest view.
#[derive(Debug, Clone)]
pub struct PacketSimulator {
    scene: Scene,
    trajectory: Trajectory,
    config: Vlp16Config,
    next_index: u64,
    lasers: [Laser; LASERS],
    /// Object copies worth testing for the packet being made; reused.
    candidates: Vec<Candidate>,
}

impl PacketSimulator {
    /// A sensor in `scene` following `trajectory`, set up by `config`.
    pub fn new(
        scene: Scene,
        trajectory: Trajectory,
        config: Vlp16Config,
    ) -> Result<Self, ConfigError> {
        if !(MIN_RPM..=MAX_RPM).contains(&config.rpm) {
            return Err(ConfigError::Rpm(config.rpm));
        }
        if !(0.0..=1.0).contains(&config.dropout_probability) {
            return Err(ConfigError::DropoutProbability(config.dropout_probability));
        }
        let width = match config.range_noise {
            RangeNoise::None => 0.0,
            RangeNoise::Uniform { half_width_m } => half_width_m,
            RangeNoise::Gaussian { sigma_m } => sigma_m,
        };
        if !width.is_finite() || width < 0.0 {
            return Err(ConfigError::RangeNoise(width));
        }
        if !(config.max_range_m > 0.0 && config.max_range_m <= MAX_ENCODABLE_RANGE_M) {
            return Err(ConfigError::MaxRange(config.max_range_m));
        }
        if !config.start_azimuth_deg.is_finite() {
            return Err(ConfigError::StartAzimuth(config.start_azimuth_deg));
        }
        if config.base_from_sensor.is_some_and(|m| !m.is_finite()) {
            return Err(ConfigError::BaseFromSensor);
        }
        let lasers = std::array::from_fn(|k| {
            let (sin_elevation, cos_elevation) = ELEVATION_DEG[k].to_radians().sin_cos();
            let origin_z_m = if config.beam_vertical_offsets {
                VERTICAL_OFFSET_MM[k] / 1000.0
            } else {
                0.0
            };
            Laser {
                cos_elevation,
                sin_elevation,
                origin_z_m,
            }
        });
        Ok(Self {
            scene,
            trajectory,
            config,
            next_index: 0,
            lasers,
            candidates: Vec::new(),
        })
    }

    /// Makes the next data packet into `packet` and its ground truth into `truth`.
    pub fn next_packet(
        &mut self,
        packet: &mut [u8; DATA_PACKET_BYTES],
        truth: &mut [GroundTruth; RETURNS_PER_PACKET],
    ) -> PacketStamp {
        let index = self.next_index;
        self.next_index = self.next_index.saturating_add(1);
        self.packet(index, packet, truth)
    }

    /// Makes data packet number `index` (without moving the stream on).
    pub fn packet(
        &mut self,
        index: u64,
        packet: &mut [u8; DATA_PACKET_BYTES],
        truth: &mut [GroundTruth; RETURNS_PER_PACKET],
    ) -> PacketStamp {
        let start_ns = index.saturating_mul(PACKET_PERIOD_NS);
        self.prepare(start_ns);
        for block in 0..BLOCKS_PER_PACKET {
            let at = block * BLOCK_BYTES;
            let block_ns = start_ns.saturating_add(firing_offset_ns(block, 0));
            packet[at..at + 2].copy_from_slice(&BLOCK_FLAG);
            packet[at + 2..at + 4].copy_from_slice(&self.azimuth_counts(block_ns).to_le_bytes());
            for channel in 0..CHANNELS_PER_BLOCK {
                let (distance, reflectivity, fate) = self.fire(index, block, channel, start_ns);
                let c = at + 4 + 3 * channel;
                packet[c..c + 2].copy_from_slice(&distance.to_le_bytes());
                packet[c + 2] = reflectivity;
                truth[block * CHANNELS_PER_BLOCK + channel] = fate;
            }
        }
        let stamp = self.stamp(index);
        packet[1200..1204]
            .copy_from_slice(&micros_past_the_hour(stamp.first_firing_ns).to_le_bytes());
        packet[1204] = RETURN_MODE_STRONGEST;
        packet[1205] = PRODUCT_ID_VLP16;
        stamp
    }

    /// Makes the stream continue at packet `index`.
    pub fn seek(&mut self, index: u64) {
        self.next_index = index;
    }

    /// The index of the packet [`Self::next_packet`] makes next.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// The stamp packet `index` carries.
    pub fn stamp(&self, index: u64) -> PacketStamp {
        let first_firing_ns = self
            .config
            .start_epoch_ns
            .saturating_add(index.saturating_mul(PACKET_PERIOD_NS));
        PacketStamp {
            index,
            first_firing_ns,
            capture_ns: first_firing_ns.saturating_add(PACKET_PERIOD_NS),
        }
    }

    /// The sensor pose at `time_ns` (ns since the Unix epoch): the ground truth a TUM
    /// trajectory line records.
    pub fn pose_at_ns(&self, time_ns: u64) -> Pose {
        let since_start_ns = i128::from(time_ns) - i128::from(self.config.start_epoch_ns);
        self.sensor_pose_at(since_start_ns as f64 * 1e-9)
    }

    /// The sensor pose `time_s` after the start: the trajectory's, or with a mount the
    /// base's composed with it.
    fn sensor_pose_at(&self, time_s: f64) -> Pose {
        let base = self.trajectory.pose_at(time_s);
        match &self.config.base_from_sensor {
            None => base,
            Some(base_from_sensor) => base.compose(base_from_sensor),
        }
    }

    /// Revolutions per second times packets per revolution: data packets per second
    /// (753.5 at any rpm; the rpm only changes how far the head turns per packet).
    pub const fn packets_per_second() -> f64 {
        1e9 / PACKET_PERIOD_NS as f64
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The trajectory: the sensor's path, or the robot base's when
    /// [`Vlp16Config::base_from_sensor`] is set.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The configuration.
    pub fn config(&self) -> &Vlp16Config {
        &self.config
    }

    /// Head azimuth at `since_start_ns`, degrees in [0, 360).
    fn azimuth_deg(&self, since_start_ns: u64) -> f64 {
        // rpm · 360° / 60 s = rpm · 6e-9 °/ns.
        let turned = f64::from(self.config.rpm) * 6e-9 * since_start_ns as f64;
        (self.config.start_azimuth_deg + turned).rem_euclid(360.0)
    }

    /// The azimuth field of a block that starts at `since_start_ns`: 0.01° counts.
    fn azimuth_counts(&self, since_start_ns: u64) -> u16 {
        ((self.azimuth_deg(since_start_ns) * 100.0).round() as u32 % 36_000) as u16
    }

    /// The world-frame ray of laser `laser` fired at `since_start_ns`.
    pub(crate) fn firing_ray(&self, laser: usize, since_start_ns: u64) -> (Ray, f64) {
        let time_s = since_start_ns as f64 * 1e-9;
        let pose = self.sensor_pose_at(time_s);
        let r = pose.rotation();
        let l = self.lasers[laser % LASERS];
        let (sin_a, cos_a) = self.azimuth_deg(since_start_ns).to_radians().sin_cos();
        // §1.6, ROS frame: the direction of (x, y, z - offset) / R.
        let dir_in_sensor = [
            l.cos_elevation * cos_a,
            -l.cos_elevation * sin_a,
            l.sin_elevation,
        ];
        let origin = add(rotate(&r, [0.0, 0.0, l.origin_z_m]), pose.position_m);
        (Ray::new(origin, rotate(&r, dir_in_sensor)), time_s)
    }

    /// The object copies gathered by the last [`Self::prepare`].
    #[cfg(test)]
    pub(crate) fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// Gathers the objects the rays of the packet starting at `start_ns` can reach.
    pub(crate) fn prepare(&mut self, start_ns: u64) {
        let end_ns = start_ns.saturating_add(firing_offset_ns(
            BLOCKS_PER_PACKET - 1,
            CHANNELS_PER_BLOCK - 1,
        ));
        let (t0, t1) = (start_ns as f64 * 1e-9, end_ns as f64 * 1e-9);
        let (p0, p1) = (self.sensor_pose_at(t0), self.sensor_pose_at(t1));
        // World azimuth of the level reference ray at either end of the packet.
        let heading = |pose: &Pose, since_ns: u64| {
            let (s, c) = self.azimuth_deg(since_ns).to_radians().sin_cos();
            let w = rotate(&pose.rotation(), [c, -s, 0.0]);
            (
                w[1].atan2(w[0]),
                pose.rotation()[2][2].clamp(-1.0, 1.0).acos(),
            )
        };
        let (phi0, tilt0) = heading(&p0, start_ns);
        let (phi1, tilt1) = heading(&p1, end_ns);
        // The head turns clockwise: the wedge runs from phi0 down to phi1.
        let swept = (phi0 - phi1).rem_euclid(std::f64::consts::TAU);
        let tilt = tilt0.max(tilt1);
        // A beam at elevation ω on a sensor tilted by τ points off the level ray's
        // azimuth by at most atan(tan ω sin τ) < 0.27 τ for |ω| <= 15°; beyond 20° of
        // tilt, or a wedge wider than a half turn, do not cull at all.
        let half_width_rad = if tilt > 20f64.to_radians() || swept > std::f64::consts::PI {
            4.0
        } else {
            swept / 2.0 + 0.02 + 0.5 * tilt
        };
        let travel_m = (0..3)
            .map(|i| (p1.position_m[i] - p0.position_m[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let sweep = Sweep {
            origin_xy: [
                0.5 * (p0.position_m[0] + p1.position_m[0]),
                0.5 * (p0.position_m[1] + p1.position_m[1]),
            ],
            centre_rad: wrap_pi(phi0 - swept / 2.0),
            half_width_rad,
            time_s: 0.5 * (t0 + t1),
            duration_s: t1 - t0,
            slack_m: 0.05 + travel_m,
            max_range_m: self.config.max_range_m,
        };
        let mut candidates = std::mem::take(&mut self.candidates);
        self.scene.collect_candidates(&sweep, &mut candidates);
        self.candidates = candidates;
    }

    /// Fires (block, channel) of packet `index` that starts at `start_ns`: the distance
    /// counts, reflectivity and truth.
    fn fire(
        &self,
        index: u64,
        block: usize,
        channel: usize,
        start_ns: u64,
    ) -> (u16, u8, GroundTruth) {
        let (ray, time_s) = self.firing_ray(
            channel,
            start_ns.saturating_add(firing_offset_ns(block, channel)),
        );
        let Some(hit) =
            self.scene
                .cast_among(&self.candidates, &ray, time_s, self.config.max_range_m)
        else {
            return (0, 0, GroundTruth::default());
        };
        let key = splitmix64(
            self.config.seed
                ^ splitmix64(index ^ splitmix64((block * CHANNELS_PER_BLOCK + channel) as u64)),
        );
        let (a, b, c) = (splitmix64(key), splitmix64(key ^ 1), splitmix64(key ^ 2));
        if unit_f64(a) < self.config.dropout_probability {
            let truth = GroundTruth {
                object_id: hit.object_id,
                class: hit.class,
                echo: Echo::Dropout,
            };
            return (0, 0, truth);
        }
        let error_m = match self.config.range_noise {
            RangeNoise::None => 0.0,
            RangeNoise::Uniform { half_width_m } => (2.0 * unit_f64(b) - 1.0) * half_width_m,
            RangeNoise::Gaussian { sigma_m } => {
                sigma_m * standard_normal(b, c).clamp(-GAUSSIAN_CLAMP_SIGMAS, GAUSSIAN_CLAMP_SIGMAS)
            }
        };
        // Counts of 2 mm, at least 1 (0 means "no return") and at most the u16's.
        let counts = ((hit.range_m + error_m) / DISTANCE_UNIT_M)
            .round()
            .clamp(1.0, 65_535.0) as u16;
        let truth = GroundTruth {
            object_id: hit.object_id,
            class: hit.class,
            echo: Echo::Hit,
        };
        (counts, hit.reflectivity, truth)
    }

    /// Makes the position packet for `time_ns` (ns since the epoch) into `out`: the
    /// VLP-16 manual's telemetry layout (§1.7) with a locked PPS and a `$GPRMC` sentence
    /// placing the sensor at [`GEO_ORIGIN_DEG`] plus its world position (x east,
    /// y north, equirectangular). The real sensor sends one about once a second.
    pub fn position_packet(&self, time_ns: u64, out: &mut [u8; POSITION_PACKET_BYTES]) {
        let pose = self.pose_at_ns(time_ns);
        let later = self.pose_at_ns(time_ns.saturating_add(100_000_000));
        let moved_m = (later.position_m[0] - pose.position_m[0])
            .hypot(later.position_m[1] - pose.position_m[1]);
        let since_start_s = time_ns.saturating_sub(self.config.start_epoch_ns) / 1_000_000_000;
        let fix = Fix {
            latitude_deg: GEO_ORIGIN_DEG.0 + (pose.position_m[1] / EARTH_RADIUS_M).to_degrees(),
            longitude_deg: GEO_ORIGIN_DEG.1
                + (pose.position_m[0] / (EARTH_RADIUS_M * GEO_ORIGIN_DEG.0.to_radians().cos()))
                    .to_degrees(),
            speed_knots: moved_m / 0.1 * 3600.0 / 1852.0,
            course_deg: (90.0 - pose.yaw_rad.to_degrees()).rem_euclid(360.0),
        };
        encode_position_packet(time_ns, since_start_s as u32, &fix, out);
    }
}

/// Latitude and longitude of the world origin, degrees: Velodyne's San Jose address,
/// so the fix looks like a real one.
pub const GEO_ORIGIN_DEG: (f64, f64) = (37.3406, -121.8973);

/// Mean Earth radius, metres (IUGG), for the local equirectangular projection.
const EARTH_RADIUS_M: f64 = 6_371_008.8;

/// A GNSS fix as the position packet's NMEA sentence carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fix {
    latitude_deg: f64,
    longitude_deg: f64,
    speed_knots: f64,
    course_deg: f64,
}

/// µs past the top of the hour at `time_ns` (ns since the epoch), as the packets carry it.
fn micros_past_the_hour(time_ns: u64) -> u32 {
    ((time_ns / 1_000) % 3_600_000_000) as u32
}

/// Fills a 512-byte position packet (§1.7 offsets).
fn encode_position_packet(
    time_ns: u64,
    since_start_s: u32,
    fix: &Fix,
    out: &mut [u8; POSITION_PACKET_BYTES],
) {
    use std::io::Write;
    out.fill(0);
    out[0xBB] = 41; // top board temperature, °C
    out[0xBC] = 39; // bottom board temperature, °C
    out[0xBD] = 40; // temperature at the last ADC calibration, °C
    out[0xBE..0xC0].copy_from_slice(&1i16.to_le_bytes()); // change since then, °C
    out[0xC0..0xC4].copy_from_slice(&since_start_s.to_le_bytes()); // s since ADC calibration
    out[0xC4] = 1; // calibrated at power-on
    out[0xC6..0xCA].copy_from_slice(&micros_past_the_hour(time_ns).to_le_bytes());
    out[0xCA] = 2; // PPS locked
    out[0xCD] = 25; // power-up temperature, °C
    let seconds = time_ns / 1_000_000_000;
    let (year, month, day) = civil_from_days((seconds / 86_400) as i64);
    let of_day = seconds % 86_400;
    let (lat, lon) = (fix.latitude_deg.abs(), fix.longitude_deg.abs());
    let nmea = &mut out[0xCE..0x14E];
    let capacity = nmea.len();
    let mut cursor: &mut [u8] = nmea;
    // $GPRMC,hhmmss,A,ddmm.mmmm,N,dddmm.mmmm,W,knots,course,ddmmyy,,,A*cs
    let written = write!(
        cursor,
        "$GPRMC,{:02}{:02}{:02},A,{:02}{:07.4},{},{:03}{:07.4},{},{:05.1},{:05.1},{:02}{:02}{:02},,,A",
        of_day / 3600,
        of_day / 60 % 60,
        of_day % 60,
        lat.trunc() as u32,
        lat.fract() * 60.0,
        if fix.latitude_deg >= 0.0 { 'N' } else { 'S' },
        lon.trunc() as u32,
        lon.fract() * 60.0,
        if fix.longitude_deg >= 0.0 { 'E' } else { 'W' },
        fix.speed_knots,
        fix.course_deg,
        day,
        month,
        year.rem_euclid(100),
    );
    let length = capacity - cursor.len();
    if written.is_err() {
        // Cannot happen (the sentence is under 80 bytes); leave no half sentence.
        out[0xCE..0x14E].fill(0);
        return;
    }
    // NMEA 0183 checksum: XOR of every byte between '$' and '*'.
    let checksum = out[0xCF..0xCE + length].iter().fold(0u8, |a, b| a ^ b);
    let mut tail: &mut [u8] = &mut out[0xCE + length..0x14E];
    if write!(tail, "*{checksum:02X}\r\n").is_err() {
        out[0xCE..0x14E].fill(0);
    }
}

/// (year, month, day) of the day `days` after 1970-01-01: Hinnant's `civil_from_days`
/// ("chrono-Compatible Low-Level Date Algorithms", 2013).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

/// Whether `class` at this echo is consistent with "stuff has id 0, things do not".
#[cfg(test)]
pub(crate) fn id_is_consistent(truth: &GroundTruth) -> bool {
    match truth.echo {
        Echo::Miss => truth.class == Class::Unlabelled && truth.object_id == 0,
        Echo::Hit | Echo::Dropout => {
            truth.class != Class::Unlabelled && (truth.class.is_thing() == (truth.object_id != 0))
        }
    }
}
