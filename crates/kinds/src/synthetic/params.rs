//! `kind = "synthetic"`: a simulated spinning LiDAR's rate, rings, columns and noise.

use std::sync::Arc;

use lidarflow_graph::read::{
    Checker, DataKind, Entries, KindDef, KindParams, NodeTable, TOML_INT_MAX,
};

use crate::read::Reader;
use crate::sources::{DEFAULT_RATE_HZ, MAX_RATE_HZ};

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
#[derive(Debug, Clone, PartialEq)]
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

impl Reader<'_, '_> {
    pub(crate) fn synthetic(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> SyntheticParams {
        let mut params = SyntheticParams::default();
        if let Some((_, value)) = entries.take("rate_hz") {
            let expect =
                format!("a number of frames per second from {MIN_RATE_HZ} to {MAX_RATE_HZ}");
            let rate = self.number(value, &format!("`rate_hz` {at}"), &expect, |hz| {
                (MIN_RATE_HZ..=MAX_RATE_HZ).contains(&hz)
            });
            if let Some(rate) = rate {
                params.rate_hz = rate;
            }
        }
        let rings = entries.take("rings");
        if let Some(rings) = rings.and_then(|(_, v)| {
            self.integer(v, &format!("`rings` {at}"), 1..=i128::from(MAX_RINGS), "")
        }) {
            params.rings = u32::try_from(rings).unwrap_or(params.rings);
        }
        let columns = entries.take("columns");
        if let Some(columns) = columns.and_then(|(_, v)| {
            self.integer(
                v,
                &format!("`columns` {at}"),
                1..=i128::from(MAX_COLUMNS),
                "",
            )
        }) {
            params.columns = u32::try_from(columns).unwrap_or(params.columns);
        }
        let frames = entries.take("frames");
        if let Some(frames) = frames
            .and_then(|(_, v)| self.integer(v, &format!("`frames` {at}"), 1..=TOML_INT_MAX, ""))
        {
            params.frames = u64::try_from(frames).ok();
        }
        if let Some((_, value)) = entries.take("range_noise_m") {
            let noise = self.number(
                value,
                &format!("`range_noise_m` {at}"),
                "a number of metres, 0 or more",
                |m| m >= 0.0 && m <= f64::from(f32::MAX),
            );
            if let Some(noise) = noise {
                params.range_noise_m = noise as f32;
            }
        }
        let seed = entries.take("seed");
        if let Some(seed) =
            seed.and_then(|(_, v)| self.integer(v, &format!("`seed` {at}"), 0..=TOML_INT_MAX, ""))
        {
            params.seed = u64::try_from(seed).unwrap_or(params.seed);
        }
        params
    }
}

/// The `synthetic` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "synthetic",
    keys: || SYNTHETIC_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).synthetic(t.entries, &t.at())))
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

/// Every key a `synthetic` node may have besides the common ones.
pub const SYNTHETIC_KEYS: &[&str] = &[
    "rate_hz",
    "rings",
    "columns",
    "frames",
    "range_noise_m",
    "seed",
];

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
