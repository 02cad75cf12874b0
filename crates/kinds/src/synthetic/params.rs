//! `kind = "synthetic"`: a simulated spinning LiDAR's rate, rings, columns and noise.

use crate::sources::{DEFAULT_RATE_HZ, MAX_RATE_HZ};
use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams, TOML_INT_MAX};
use serde::Deserialize;

/// Lower bound of a `synthetic` source's `rate_hz`: a revolution takes at most 4 s,
/// since point time offsets are u32 nanoseconds (4.29 s).
pub const MIN_RATE_HZ: f64 = 0.25;

/// Default `rings`: 16 lasers, like a VLP-16, the most common small LiDAR.
pub const DEFAULT_RINGS: u32 = 16;

/// Upper bound of `rings`: the largest sensors made (Ouster OS-128) have 128 lasers.
pub const MAX_RINGS: u32 = 128;

/// Default `columns`: a VLP-16 at 10 Hz fires about 1800 times per revolution (0.2°).
pub const DEFAULT_COLUMNS: u32 = 1800;

/// Upper bound of `columns`: 8192 firings per revolution, twice any sensor's finest mode
/// (Ouster 2048, Velodyne 3600 at 5 Hz), so 128 rings reach a million points per frame
/// for scaling tests (`bench/profile`) of sensors denser than today's.
pub const MAX_COLUMNS: u32 = 8192;

/// Default `range_noise_m`: 1 cm, about a real sensor's range noise (VLP-16: ±3 cm).
pub const DEFAULT_RANGE_NOISE_M: f32 = 0.01;

/// Default `seed`: a fixed seed, so two runs of the same graph give the same points.
pub const DEFAULT_SEED: u64 = 0;

/// Parameters of a `synthetic` source: a simulated spinning LiDAR.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SyntheticParams {
    /// Revolutions (frames) per second; 0 < rate_hz <= [`MAX_RATE_HZ`].
    pub rate_hz: f64,
    /// Lasers (rings) per firing; 1..=[`MAX_RINGS`].
    pub rings: u32,
    /// Firings per ring per revolution; 1..=[`MAX_COLUMNS`].
    pub columns: u32,
    /// Stop after this many frames (>= 1); `None` runs forever.
    pub frames: Option<u64>,
    /// Range error of each point, uniform in ±range_noise_m, metres; >= 0.
    pub range_noise_m: f32,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for SyntheticParams {
    fn default() -> Self {
        SyntheticParams {
            rate_hz: DEFAULT_RATE_HZ,
            rings: DEFAULT_RINGS,
            columns: DEFAULT_COLUMNS,
            frames: None,
            range_noise_m: DEFAULT_RANGE_NOISE_M,
            seed: DEFAULT_SEED,
        }
    }
}

/// The `synthetic` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<SyntheticParams>();

impl Kind for SyntheticParams {
    const NAME: &'static str = "synthetic";
    fn keys() -> Vec<&'static str> {
        fields::<SyntheticParams>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let p: SyntheticParams = t.read()?;
        let expect = format!("a number of frames per second from {MIN_RATE_HZ} to {MAX_RATE_HZ}");
        t.number("rate_hz", p.rate_hz, &expect, |hz| {
            (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&hz)
        });
        t.integer("rings", p.rings, 1..=i128::from(MAX_RINGS), "");
        t.integer("columns", p.columns, 1..=i128::from(MAX_COLUMNS), "");
        t.integer("frames", p.frames, 1..=TOML_INT_MAX, "");
        t.number(
            "range_noise_m",
            p.range_noise_m,
            "a number of metres, 0 or more",
            |m| m >= 0.0 && m <= f64::from(f32::MAX),
        );
        t.integer("seed", p.seed, 0..=TOML_INT_MAX, "");
        Some(p)
    }
}

impl KindParams for SyntheticParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(self.rings as usize * self.columns as usize)
    }
    fn rate_hz(&self) -> Option<f64> {
        Some(self.rate_hz)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

/// `key = value` pairs for `lidarflow check`.
fn describe(p: &SyntheticParams) -> Vec<(&'static str, String)> {
    vec![
        ("rate_hz", p.rate_hz.to_string()),
        ("rings", p.rings.to_string()),
        ("columns", p.columns.to_string()),
        (
            "frames",
            p.frames
                .map_or_else(|| "unlimited".to_string(), |n| n.to_string()),
        ),
        ("range_noise_m", p.range_noise_m.to_string()),
        ("seed", p.seed.to_string()),
    ]
}
