//! A simulated Ouster OS1 (64 channels by default): the scene ray-cast for every pixel
//! from the pose at its column's time, encoded as genuine lidar packets of profile
//! RNG19_RFL8_SIG16_NIR16 (single return), with the sensor metadata JSON that decodes
//! them.
//!
//! Layout, geometry and timing follow `shared/spec/lidar_formats.md` §2 and nothing else
//! (this encoder is the independent cross-check of the decoder):
//!
//! - packet (§2.1-2.3): a 32-byte STANDARD header (packet type 1, frame id u16 wrapping
//!   at 65536, init id u24, serial u40), 16 columns of a 12-byte header (timestamp ns,
//!   measurement id, status 1 = valid) and H pixels of 12 bytes (§2.4: range mm in bits
//!   0-18, reflectivity byte 4, signal bytes 6-7, near-IR bytes 8-9), then a 32-byte
//!   footer whose last 8 bytes are the CRC-64/XZ of the rest when the firmware is
//!   >= 3.0 (§2.2).
//! - geometry (§2.7, the inverse of ouster-sdk's XYZ): pixel (row u, measurement id v)
//!   is a ray in the lidar frame from the beam origin `n (cos θ_enc, sin θ_enc, 0)` along
//!   `(cos(θ_enc + θ_az) cos φ, sin(θ_enc + θ_az) cos φ, sin φ)`, `θ_enc = 2π (1 - v/W)`,
//!   `θ_az = -azimuth[u]`, `φ = altitude[u]`; the `lidar_to_sensor_transform` takes it
//!   to the sensor frame. A surface at distance d from the beam origin is sent as
//!   `r = d + n` mm, which is what the §2.7 formula turns back into that surface point.
//! - staggering (§2.5): every pixel of a column shares the column's timestamp and
//!   encoder angle; the rows look `azimuth[u]` off it, which `pixel_shift_by_row`
//!   (`= round(azimuth[u] W / 360°)`) undoes for image consumers.
//! - timing: columns follow each other at `1 s / (W fps)` from the simulation start,
//!   the frame starting at measurement id 0; the pose is evaluated per column, so scans
//!   carry motion skew.

use crate::ouster_meta::{beam_tables, crc64_xz, firmware_sends_crc, metadata_json, Beam};
use crate::pose::{add, rotate, wrap_pi, Pose, Rotation, Trajectory};
use crate::rng::{splitmix64, standard_normal, unit_f64};
use crate::scene::{Candidate, Ray, Scene, Sweep};
use crate::vlp16::{Echo, GroundTruth, PacketStamp, RangeNoise, GAUSSIAN_CLAMP_SIGMAS};

pub use crate::ouster_config::{
    OusterConfig, OusterConfigError, PacketBufferError, DEFAULT_OUSTER_CHANNELS,
    DEFAULT_OUSTER_COLUMNS_PER_FRAME, DEFAULT_OUSTER_COLUMNS_PER_PACKET,
    DEFAULT_OUSTER_DROPOUT_PROBABILITY, DEFAULT_OUSTER_FIRMWARE, DEFAULT_OUSTER_FPS,
    DEFAULT_OUSTER_INIT_ID, DEFAULT_OUSTER_MAX_RANGE_M, DEFAULT_OUSTER_RANGE_SIGMA_M,
    DEFAULT_OUSTER_SERIAL_NUMBER, MAX_UDP_PAYLOAD_BYTES, OUSTER_COLUMN_HEADER_BYTES,
    OUSTER_LIDAR_PACKET_TYPE, OUSTER_MAX_ENCODABLE_RANGE_M, OUSTER_MAX_RANGE_MM,
    OUSTER_PACKET_FOOTER_BYTES, OUSTER_PACKET_HEADER_BYTES, OUSTER_PIXEL_BYTES,
};
pub use crate::ouster_imu::{IMU_DIFFERENCE_STEP_S, OUSTER_IMU_PACKET_BYTES, OUSTER_IMU_PERIOD_NS};
pub use crate::ouster_meta::{
    BEAM_ORIGIN_MM, IMU_TO_SENSOR_TRANSFORM, LIDAR_TO_SENSOR_TRANSFORM, OS1_AZIMUTH_PATTERN_DEG,
    OS1_MAX_ALTITUDE_DEG, OUSTER_IMU_PORT, OUSTER_LIDAR_PORT,
};

/// Signal photons of a reflectivity-255 surface at 1 m, falling off as 1/r²: an
/// order-of-magnitude model (tens to thousands of photons over the street's ranges, as
/// in real frames), not a calibrated one.
const SIGNAL_AT_ONE_METRE: f64 = 40_000.0;
/// Ambient near-IR photons of a black surface in daylight.
const NEAR_IR_BASE: f64 = 200.0;
/// Extra ambient near-IR per unit of reflectivity (brighter surfaces reflect more sun).
const NEAR_IR_PER_REFLECTIVITY: f64 = 6.0;
/// Ambient near-IR of the sky (pixels with no return).
const SKY_NEAR_IR: f64 = 1_500.0;
/// Relative spread of signal and near-IR shot noise.
const PHOTON_NOISE: f64 = 0.05;

/// A pixel's ray: where it leaves, which way, and when.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamRay {
    /// The beam origin in the world frame, metres.
    pub origin_m: [f64; 3],
    /// Unit direction in the world frame.
    pub direction: [f64; 3],
    /// The column's timestamp, ns since the Unix epoch.
    pub time_ns: u64,
    /// The column's time since the simulation start, seconds (moving objects' clock).
    pub time_s: f64,
}

/// A simulated spinning Ouster OS1 in a scene, on a trajectory: emits its lidar packets
/// one after the other, with the ground truth of every pixel.
///
/// Everything is a pure function of (scene, trajectory, config, packet index):
/// [`OusterSimulator::packet`] re-makes any packet, and two simulators built alike emit
/// identical bytes. Tables and the candidate buffer are sized in `new`: making a packet
/// allocates nothing.
#[derive(Debug, Clone)]
pub struct OusterSimulator {
    scene: Scene,
    trajectory: Trajectory,
    config: OusterConfig,
    next_index: u64,
    /// Per row (top beam first): altitude and azimuth offset.
    beams: Vec<Beam>,
    /// Per measurement id: (cos, sin) of the encoder angle θ_enc.
    encoder: Vec<[f64; 2]>,
    /// Largest |beam azimuth offset|, radians.
    max_azimuth_offset_rad: f64,
    sends_crc: bool,
    packet_bytes: usize,
    column_bytes: usize,
    /// Object copies worth testing for the packet being made; reused.
    candidates: Vec<Candidate>,
}

impl OusterSimulator {
    /// A sensor in `scene` following `trajectory`, set up by `config`.
    pub fn new(
        scene: Scene,
        trajectory: Trajectory,
        config: OusterConfig,
    ) -> Result<Self, OusterConfigError> {
        config.validate()?;
        let (w, h) = (config.columns_per_frame, config.channels);
        let sends_crc = firmware_sends_crc(&config.firmware)
            .ok_or_else(|| OusterConfigError::Firmware(config.firmware.clone()))?;
        let packet_bytes = config.packet_bytes();
        let column_bytes = OUSTER_COLUMN_HEADER_BYTES + usize::from(h) * OUSTER_PIXEL_BYTES;
        let beams = beam_tables(usize::from(h), usize::from(w));
        let max_azimuth_offset_rad = beams
            .iter()
            .map(|b| b.azimuth_deg.abs().to_radians())
            .fold(0.0, f64::max);
        let encoder = (0..usize::from(w))
            .map(|v| {
                let (s, c) = encoder_rad(v, usize::from(w)).sin_cos();
                [c, s]
            })
            .collect();
        let candidates = Vec::with_capacity(scene.max_candidates());
        Ok(Self {
            scene,
            trajectory,
            config,
            next_index: 0,
            beams,
            encoder,
            max_azimuth_offset_rad,
            sends_crc,
            packet_bytes,
            column_bytes,
            candidates,
        })
    }

    /// The sensor metadata JSON (current layout, FW 2.4+ style) these packets decode
    /// with.
    pub fn metadata_json(&self) -> String {
        metadata_json(&self.config, &self.beams)
    }

    /// Makes the next lidar packet into `out` ([`Self::packet_bytes`] long) and its
    /// ground truth into `truth` ([`Self::pixels_per_packet`] long: entry `col H + row`).
    pub fn next_packet(
        &mut self,
        out: &mut [u8],
        truth: &mut [GroundTruth],
    ) -> Result<PacketStamp, PacketBufferError> {
        let stamp = self.packet(self.next_index, out, truth)?;
        self.next_index = self.next_index.saturating_add(1);
        Ok(stamp)
    }

    /// Makes lidar packet number `index` (without moving the stream on).
    pub fn packet(
        &mut self,
        index: u64,
        out: &mut [u8],
        truth: &mut [GroundTruth],
    ) -> Result<PacketStamp, PacketBufferError> {
        if out.len() != self.packet_bytes {
            return Err(PacketBufferError::Packet {
                expected: self.packet_bytes,
                found: out.len(),
            });
        }
        if truth.len() != self.pixels_per_packet() {
            return Err(PacketBufferError::Truth {
                expected: self.pixels_per_packet(),
                found: truth.len(),
            });
        }
        self.prepare(index);
        let rows = usize::from(self.config.channels);
        let cpp = usize::from(self.config.columns_per_packet);
        let frame_id = (index / self.packets_per_frame()) as u16;
        let header = &mut out[..OUSTER_PACKET_HEADER_BYTES];
        header.fill(0);
        header[0..2].copy_from_slice(&OUSTER_LIDAR_PACKET_TYPE.to_le_bytes());
        header[2..4].copy_from_slice(&frame_id.to_le_bytes());
        header[4..7].copy_from_slice(&self.config.init_id.to_le_bytes()[..3]);
        header[7..12].copy_from_slice(&self.config.serial_number.to_le_bytes()[..5]);
        for c in 0..cpp {
            let at = OUSTER_PACKET_HEADER_BYTES + c * self.column_bytes;
            let column = &mut out[at..at + self.column_bytes];
            let truth = &mut truth[c * rows..(c + 1) * rows];
            self.column(index, c, column, truth);
        }
        let footer_at = self.packet_bytes - OUSTER_PACKET_FOOTER_BYTES;
        out[footer_at..].fill(0);
        if self.sends_crc {
            let crc = crc64_xz(&out[..self.packet_bytes - 8]);
            out[self.packet_bytes - 8..].copy_from_slice(&crc.to_le_bytes());
        }
        Ok(self.stamp(index))
    }

    /// Encodes column `c` of packet `index` into `out` (one column's bytes) and `truth`.
    fn column(&self, index: u64, c: usize, out: &mut [u8], truth: &mut [GroundTruth]) {
        let (mid, since_start_ns) = self.column_of(index, c);
        let time_ns = self.config.start_epoch_ns.saturating_add(since_start_ns);
        out[0..8].copy_from_slice(&time_ns.to_le_bytes());
        out[8..10].copy_from_slice(&(mid as u16).to_le_bytes());
        out[10..12].copy_from_slice(&1u16.to_le_bytes());
        let time_s = since_start_ns as f64 * 1e-9;
        let pose = self.sensor_pose_at(time_s);
        let rotation = pose.rotation();
        let rows = truth.len();
        let pixels = out[OUSTER_COLUMN_HEADER_BYTES..].chunks_exact_mut(OUSTER_PIXEL_BYTES);
        for (row, (bytes, slot)) in pixels.zip(truth.iter_mut()).enumerate() {
            let ray = self.pixel_ray(mid, row, &pose, &rotation);
            let key = splitmix64(
                self.config.seed ^ splitmix64(index ^ splitmix64((c * rows + row) as u64)),
            );
            let (pixel, fate) = self.fire(&ray, time_s, key);
            bytes.copy_from_slice(&pixel);
            *slot = fate;
        }
    }

    /// Casts one pixel's ray: its 12 bytes and its truth.
    fn fire(&self, ray: &Ray, time_s: f64, key: u64) -> ([u8; OUSTER_PIXEL_BYTES], GroundTruth) {
        let (a, b, c, d) = (
            splitmix64(key),
            splitmix64(key ^ 1),
            splitmix64(key ^ 2),
            splitmix64(key ^ 3),
        );
        // Shot noise of the photon counts, ±PHOTON_NOISE.
        let jitter = 1.0 + PHOTON_NOISE * (2.0 * unit_f64(d) - 1.0);
        let hit = self
            .scene
            .cast_among(&self.candidates, ray, time_s, self.config.max_range_m);
        let Some(hit) = hit else {
            return (
                pixel_bytes(0, 0, 0, SKY_NEAR_IR * jitter),
                GroundTruth::default(),
            );
        };
        let reflectivity = f64::from(hit.reflectivity);
        let near_ir = (NEAR_IR_BASE + NEAR_IR_PER_REFLECTIVITY * reflectivity) * jitter;
        let mut truth = GroundTruth {
            object_id: hit.object_id,
            class: hit.class,
            echo: Echo::Dropout,
        };
        if unit_f64(a) < self.config.dropout_probability {
            return (pixel_bytes(0, 0, 0, near_ir), truth);
        }
        let error_m = match self.config.range_noise {
            RangeNoise::None => 0.0,
            RangeNoise::Uniform { half_width_m } => (2.0 * unit_f64(b) - 1.0) * half_width_m,
            RangeNoise::Gaussian { sigma_m } => {
                sigma_m * standard_normal(b, c).clamp(-GAUSSIAN_CLAMP_SIGMAS, GAUSSIAN_CLAMP_SIGMAS)
            }
        };
        // §2.7: the range field counts from the lidar origin, n beyond the beam origin;
        // at least 1 (0 means "no return"), at most the 19 bits'.
        let range_mm = ((hit.range_m + error_m) * 1000.0 + BEAM_ORIGIN_MM)
            .round()
            .clamp(1.0, f64::from(OUSTER_MAX_RANGE_MM)) as u32;
        // Photons fall off with the square of the distance, never below 1 on a return.
        let range_m = hit.range_m.max(0.5);
        let signal = ((reflectivity + 4.0) / 259.0 * SIGNAL_AT_ONE_METRE / (range_m * range_m)
            * jitter)
            .max(1.0);
        truth.echo = Echo::Hit;
        (
            pixel_bytes(range_mm, hit.reflectivity, signal as u32, near_ir),
            truth,
        )
    }

    /// The world ray of pixel (`mid`, `row`) with the sensor at `pose`.
    fn pixel_ray(&self, mid: usize, row: usize, pose: &Pose, rotation: &Rotation) -> Ray {
        let [ce, se] = self.encoder[mid % self.encoder.len()];
        let beam = self.beams[row % self.beams.len()];
        // cos/sin(θ_enc + θ_az) by the angle sum, θ_az = -azimuth.
        let (ca, sa) = (
            ce * beam.cos_azimuth + se * beam.sin_azimuth,
            se * beam.cos_azimuth - ce * beam.sin_azimuth,
        );
        let dir_lidar = [
            ca * beam.cos_altitude,
            sa * beam.cos_altitude,
            beam.sin_altitude,
        ];
        let origin_lidar_mm = [BEAM_ORIGIN_MM * ce, BEAM_ORIGIN_MM * se, 0.0];
        let t = &LIDAR_TO_SENSOR_TRANSFORM;
        let linear = |v: [f64; 3]| {
            [
                t[0] * v[0] + t[1] * v[1] + t[2] * v[2],
                t[4] * v[0] + t[5] * v[1] + t[6] * v[2],
                t[8] * v[0] + t[9] * v[1] + t[10] * v[2],
            ]
        };
        let o = linear(origin_lidar_mm);
        let origin_sensor_m = [
            (o[0] + t[3]) * 1e-3,
            (o[1] + t[7]) * 1e-3,
            (o[2] + t[11]) * 1e-3,
        ];
        Ray::new(
            add(rotate(rotation, origin_sensor_m), pose.position_m),
            rotate(rotation, linear(dir_lidar)),
        )
    }

    /// The ray of pixel (`column` of the packet, `row`) of packet `index`; `None` for a
    /// column or row outside the packet.
    pub fn beam_ray(&self, index: u64, column: usize, row: usize) -> Option<BeamRay> {
        if column >= usize::from(self.config.columns_per_packet)
            || row >= usize::from(self.config.channels)
        {
            return None;
        }
        let (mid, since_start_ns) = self.column_of(index, column);
        let time_s = since_start_ns as f64 * 1e-9;
        let pose = self.sensor_pose_at(time_s);
        let ray = self.pixel_ray(mid, row, &pose, &pose.rotation());
        Some(BeamRay {
            origin_m: ray.origin,
            direction: ray.dir,
            time_ns: self.config.start_epoch_ns.saturating_add(since_start_ns),
            time_s,
        })
    }

    /// Measurement id and time since the start (ns) of column `c` of packet `index`.
    fn column_of(&self, index: u64, c: usize) -> (usize, u64) {
        let cpp = u64::from(self.config.columns_per_packet);
        let k = index.saturating_mul(cpp).saturating_add(c as u64);
        let mid = (k % u64::from(self.config.columns_per_frame)) as usize;
        (mid, self.column_since_start_ns(k))
    }

    /// Time of column `k` (counted from the start) since the start, ns.
    fn column_since_start_ns(&self, k: u64) -> u64 {
        let per_second =
            u128::from(self.config.columns_per_frame) * u128::from(self.config.frames_per_second);
        u64::try_from(u128::from(k) * 1_000_000_000 / per_second).unwrap_or(u64::MAX)
    }

    /// Gathers the objects the rays of packet `index` can reach.
    pub(crate) fn prepare(&mut self, index: u64) {
        let cpp = usize::from(self.config.columns_per_packet);
        let (mid0, start_ns) = self.column_of(index, 0);
        let (mid1, end_ns) = self.column_of(index, cpp - 1);
        let (t0, t1) = (start_ns as f64 * 1e-9, end_ns as f64 * 1e-9);
        let (p0, p1) = (self.sensor_pose_at(t0), self.sensor_pose_at(t1));
        // World azimuth of the level ray at the encoder angle (no beam offset), and tilt.
        let heading = |pose: &Pose, mid: usize| {
            let [c, s] = self.encoder[mid % self.encoder.len()];
            let t = &LIDAR_TO_SENSOR_TRANSFORM;
            let in_sensor = [
                t[0] * c + t[1] * s,
                t[4] * c + t[5] * s,
                t[8] * c + t[9] * s,
            ];
            let w = rotate(&pose.rotation(), in_sensor);
            (
                w[1].atan2(w[0]),
                pose.rotation()[2][2].clamp(-1.0, 1.0).acos(),
            )
        };
        let (phi0, tilt0) = heading(&p0, mid0);
        let (phi1, tilt1) = heading(&p1, mid1);
        // θ_enc falls with the measurement id: the head turns clockwise seen from
        // above, so the wedge runs from phi0 down to phi1.
        let swept = (phi0 - phi1).rem_euclid(std::f64::consts::TAU);
        let tilt = tilt0.max(tilt1);
        // As the VLP-16's: a beam at altitude φ <= 16.6° on a sensor tilted by τ points
        // off its level azimuth by at most atan(tan φ sin τ) < 0.3 τ; the rows add their
        // azimuth offsets. Beyond 20° of tilt or a half-turn wedge, keep everything.
        let half_width_rad = if tilt > 20f64.to_radians() || swept > std::f64::consts::PI {
            4.0
        } else {
            swept / 2.0 + self.max_azimuth_offset_rad + 0.02 + 0.5 * tilt
        };
        let travel_m = (0..3)
            .map(|i| (p1.position_m[i] - p0.position_m[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let t = &LIDAR_TO_SENSOR_TRANSFORM;
        let beam_origin_m = (BEAM_ORIGIN_MM + t[3].hypot(t[7]).hypot(t[11])) * 1e-3;
        let sweep = Sweep {
            origin_xy: [
                0.5 * (p0.position_m[0] + p1.position_m[0]),
                0.5 * (p0.position_m[1] + p1.position_m[1]),
            ],
            centre_rad: wrap_pi(phi0 - swept / 2.0),
            half_width_rad,
            time_s: 0.5 * (t0 + t1),
            duration_s: t1 - t0,
            slack_m: 0.05 + travel_m + beam_origin_m,
            max_range_m: self.config.max_range_m,
        };
        let mut candidates = std::mem::take(&mut self.candidates);
        self.scene.collect_candidates(&sweep, &mut candidates);
        self.candidates = candidates;
    }

    /// The object copies gathered by the last [`Self::prepare`].
    #[cfg(test)]
    pub(crate) fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// Makes the stream continue at packet `index`.
    pub fn seek(&mut self, index: u64) {
        self.next_index = index;
    }

    /// The index of the packet [`Self::next_packet`] makes next.
    pub fn next_index(&self) -> u64 {
        self.next_index
    }

    /// The stamp packet `index` carries: its first column's timestamp, and the time the
    /// sensor sends it (when its last column is done, i.e. the next packet's first).
    pub fn stamp(&self, index: u64) -> PacketStamp {
        let cpp = u64::from(self.config.columns_per_packet);
        let first = index.saturating_mul(cpp);
        let start = self.config.start_epoch_ns;
        PacketStamp {
            index,
            first_firing_ns: start.saturating_add(self.column_since_start_ns(first)),
            capture_ns: start.saturating_add(self.column_since_start_ns(first.saturating_add(cpp))),
        }
    }

    /// The sensor pose at `time_ns` (ns since the Unix epoch).
    pub fn pose_at_ns(&self, time_ns: u64) -> Pose {
        let since_start_ns = i128::from(time_ns) - i128::from(self.config.start_epoch_ns);
        self.sensor_pose_at(since_start_ns as f64 * 1e-9)
    }

    /// The sensor pose `time_s` after the start: the trajectory's, or with a mount the
    /// base's composed with it.
    pub(crate) fn sensor_pose_at(&self, time_s: f64) -> Pose {
        let base = self.trajectory.pose_at(time_s);
        match &self.config.base_from_sensor {
            None => base,
            Some(base_from_sensor) => base.compose(base_from_sensor),
        }
    }

    /// Bytes of one lidar packet (12 544 for 64 channels, §2.1).
    pub fn packet_bytes(&self) -> usize {
        self.packet_bytes
    }

    /// Pixels (truth entries) per packet: columns per packet × channels.
    pub fn pixels_per_packet(&self) -> usize {
        usize::from(self.config.columns_per_packet) * usize::from(self.config.channels)
    }

    /// Packets per frame (rotation): columns per frame / columns per packet.
    pub fn packets_per_frame(&self) -> u64 {
        u64::from(self.config.columns_per_frame / self.config.columns_per_packet)
    }

    /// Lidar packets per second (640 at 1024x10 with 16 columns per packet).
    pub fn packets_per_second(&self) -> f64 {
        f64::from(self.config.frames_per_second) * self.packets_per_frame() as f64
    }

    /// Whether packets carry the CRC-64 footer (firmware >= 3.0).
    pub fn sends_crc(&self) -> bool {
        self.sends_crc
    }

    /// Destagger shift of each row, columns: the metadata's `pixel_shift_by_row`.
    pub fn pixel_shift_by_row(&self) -> impl Iterator<Item = i32> + '_ {
        self.beams.iter().map(|b| b.pixel_shift)
    }

    /// Altitude of each row's beam, degrees (top row first).
    pub fn beam_altitude_angles_deg(&self) -> impl Iterator<Item = f64> + '_ {
        self.beams.iter().map(|b| b.altitude_deg)
    }

    /// Azimuth offset of each row's beam, degrees.
    pub fn beam_azimuth_angles_deg(&self) -> impl Iterator<Item = f64> + '_ {
        self.beams.iter().map(|b| b.azimuth_deg)
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The trajectory: the sensor's path, or the robot base's when
    /// [`OusterConfig::base_from_sensor`] is set.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The configuration.
    pub fn config(&self) -> &OusterConfig {
        &self.config
    }
}

/// Encoder angle θ_enc of measurement id `v` of `w`, radians (§2.7: 2π (1 - v/W)).
pub(crate) fn encoder_rad(v: usize, w: usize) -> f64 {
    std::f64::consts::TAU * (1.0 - v as f64 / w.max(1) as f64)
}

/// One RNG19_RFL8_SIG16_NIR16 pixel (§2.4): range bits 0-18 (flags 0), reflectivity
/// byte 4, signal bytes 6-7, near-IR bytes 8-9, counts saturating at u16.
fn pixel_bytes(range_mm: u32, reflectivity: u8, signal: u32, near_ir: f64) -> [u8; 12] {
    let mut p = [0u8; OUSTER_PIXEL_BYTES];
    p[0..4].copy_from_slice(&(range_mm & OUSTER_MAX_RANGE_MM).to_le_bytes());
    p[4] = reflectivity;
    p[6..8].copy_from_slice(&(signal.min(u32::from(u16::MAX)) as u16).to_le_bytes());
    p[8..10].copy_from_slice(&(near_ir.clamp(0.0, f64::from(u16::MAX)) as u16).to_le_bytes());
    p
}
