//! `kind = "mapper"`: odometry settings, the initial map, and what it saves.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value};
use lidarflow_register::{Metric, OdometryConfig};
use toml::de::DeValue;

use crate::read::Reader;

/// Parameters of a `mapper` node.
#[derive(Debug, Clone, PartialEq)]
pub struct MapperParams {
    /// The odometry: ranges, voxel size, metric, deskew, iterations.
    pub odometry: OdometryConfig,
    /// Where each frame's pose is appended, and in which format.
    pub trajectory: Option<TrajectoryFile>,
    /// Where the map is written: every `checkpoint_s` and when the node stops.
    pub map: Option<MapFile>,
    /// Seconds of sensor time between two checkpoints of `map`; 0 writes it at the stop
    /// only (a crash then loses the drive's map).
    pub checkpoint_s: f64,
    /// Voxel size of the whole-drive `map`, metres (one point per voxel).
    pub map_voxel_m: f64,
    /// A saved map to localise in first, by global registration (PCD or PLY).
    pub initial_map: Option<MapFile>,
    /// Voxel size of the global registration's features, metres.
    pub global_voxel_m: f64,
    /// Change detection: points farther than this from the static map are labelled
    /// dynamic (`label = 3`), metres; `None` leaves labels as they came.
    pub dynamic_threshold_m: Option<f32>,
}

/// Default `map_voxel_m`: 0.1 m keeps curbs, poles and window recesses visible while
/// 25 s of street (125 m) stays under a million points (20 MB of PCD).
pub const DEFAULT_MAP_VOXEL_M: f64 = 0.1;

/// Default `global_voxel_m`: Open3D's global-registration tutorial downsamples to
/// 5 cm for a room-sized scan; a street scan spans 100 m with VLP-16 rings 0.5-1 m
/// apart. On the simulated street a whole VLP-16 frame found its place 40 m into a
/// 12 s drive's map at 0.5 m in every trial, and at 1-2 m found no consensus in most.
pub const DEFAULT_GLOBAL_VOXEL_M: f64 = 0.5;

/// Default `checkpoint_s`: 10 s. A crash loses at most the last 10 s of map (their poses
/// stay in the trajectory, flushed per frame), and a restart re-localises in a map at
/// most 10 s old. A checkpoint rewrites the whole map on a background thread: on a
/// loaded 2-core VM a 20 s street drive's 0.73 M points (16.8 MB of PCD) took 57 ms, so
/// every 10 s costs the disk well under 1 % of its time even for a map ten times larger.
pub const DEFAULT_CHECKPOINT_S: f64 = 10.0;

/// Longest `checkpoint_s`: a day (anything longer is a typo).
pub const MAX_CHECKPOINT_S: f64 = 86_400.0;

impl Default for MapperParams {
    fn default() -> Self {
        Self {
            odometry: OdometryConfig::default(),
            trajectory: None,
            map: None,
            checkpoint_s: DEFAULT_CHECKPOINT_S,
            map_voxel_m: DEFAULT_MAP_VOXEL_M,
            initial_map: None,
            global_voxel_m: DEFAULT_GLOBAL_VOXEL_M,
            dynamic_threshold_m: None,
        }
    }
}

/// A trajectory output file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrajectoryFile {
    /// The file, resolved against the graph file's folder.
    pub path: PathBuf,
    /// Its format.
    pub format: TrajectoryFormat,
}

/// Trajectory file formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryFormat {
    /// `t x y z qx qy qz qw` per line, t in seconds (TUM RGB-D benchmark).
    Tum,
    /// 12 numbers per line, the 3x4 matrix row-major, no time (KITTI odometry).
    Kitti,
}

/// A point cloud file (map in or out).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapFile {
    /// The file, resolved against the graph file's folder.
    pub path: PathBuf,
    /// Its format, from the extension.
    pub format: CloudFormat,
}

/// Point cloud file formats, told by the extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudFormat {
    /// `.pcd` (binary, lidarflow's fields; any fields with x, y, z when read).
    Pcd,
    /// `.ply` (binary little-endian vertices).
    Ply,
}

impl CloudFormat {
    /// The format a file name's extension names, if any.
    pub fn from_path(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "pcd" => Some(Self::Pcd),
            "ply" => Some(Self::Ply),
            _ => None,
        }
    }
}

/// Mapper keys, in the spelling of graph files.
pub const MAPPER_KEYS: &[&str] = &[
    "max_range_m",
    "min_range_m",
    "voxel_size_m",
    "max_points_per_voxel",
    "deskew",
    "metric",
    "max_iterations",
    "trajectory",
    "format",
    "map",
    "checkpoint_s",
    "map_voxel_m",
    "initial_map",
    "global_voxel_m",
    "dynamic_threshold_m",
];

impl Reader<'_, '_> {
    /// A mapper node's parameters.
    pub(crate) fn mapper(
        &mut self,
        entries: &mut Entries<'_, '_>,
        at: &str,
        base_dir: &Path,
    ) -> MapperParams {
        let mut params = MapperParams::default();
        let mut first = None;
        // The voxel size follows the range (KISS-ICP: range / 100) unless set.
        if let Some((_, v)) = entries.take("max_range_m") {
            first.get_or_insert(v.span().start);
            if let Some(m) = self.metres(v, &format!("`max_range_m` {at}")) {
                params.odometry = OdometryConfig::for_max_range(m);
            }
        }
        let o = &mut params.odometry;
        for key in ["min_range_m", "voxel_size_m"] {
            if let Some((_, v)) = entries.take(key) {
                first.get_or_insert(v.span().start);
                if let Some(m) = self.metres(v, &format!("`{key}` {at}")) {
                    *if key == "min_range_m" {
                        &mut o.min_range_m
                    } else {
                        &mut o.voxel_size_m
                    } = m;
                }
            }
        }
        if let Some((_, v)) = entries.take("max_points_per_voxel") {
            let what = format!("`max_points_per_voxel` {at}");
            if let Some(n) = self.integer(v, &what, 1..=1000, "points") {
                o.max_points_per_voxel = n as usize;
            }
        }
        if let Some((_, v)) = entries.take("max_iterations") {
            let what = format!("`max_iterations` {at}");
            if let Some(n) = self.integer(v, &what, 1..=10_000, "") {
                o.max_iterations = n as u32;
            }
        }
        if let Some((_, v)) = entries.take("deskew") {
            match v.get_ref() {
                DeValue::Boolean(b) => o.deskew = *b,
                _ => self.expected(v, &format!("`deskew` {at}"), "true or false"),
            }
        }
        let metric = self.choice(
            entries,
            "metric",
            at,
            &["point_to_plane", "point_to_point"],
            "point_to_plane",
        );
        o.metric = if metric == "point_to_point" {
            Metric::PointToPoint
        } else {
            Metric::PointToPlane
        };
        if let (Err(e), Some(start)) = (params.odometry.validate(), first) {
            self.error(start, format!("{at}: {e}"));
        }

        let format_entry = entries.take("format");
        if let Some((_, v)) = entries.take("trajectory") {
            if let Some(path) = self.path(v, &format!("`trajectory` {at}"), base_dir) {
                let format = match format_entry {
                    None => TrajectoryFormat::Tum,
                    Some((_, f)) => match f.get_ref() {
                        DeValue::String(s) if s.as_ref() == "tum" => TrajectoryFormat::Tum,
                        DeValue::String(s) if s.as_ref() == "kitti" => TrajectoryFormat::Kitti,
                        _ => {
                            self.expected(f, &format!("`format` {at}"), "\"tum\" or \"kitti\"");
                            TrajectoryFormat::Tum
                        }
                    },
                };
                params.trajectory = Some(TrajectoryFile { path, format });
            }
        } else if let Some((key, _)) = format_entry {
            self.error(
                key.span().start,
                format!(
                    "`format` {at} is the trajectory file's format, but there is no \
                     `trajectory = \"path\"`; add one or remove `format`"
                ),
            );
        }
        if let Some((_, v)) = entries.take("map") {
            params.map = self.cloud_file(v, &format!("`map` {at}"), base_dir, false);
        }
        let checkpoint = entries.take("checkpoint_s");
        if let Some((key, v)) = checkpoint {
            let what = format!("`checkpoint_s` {at}");
            let expect =
                format!("a number of seconds from 0 (only at the stop) to {MAX_CHECKPOINT_S}");
            if let Some(s) =
                self.number(v, &what, &expect, |s| (0.0..=MAX_CHECKPOINT_S).contains(&s))
            {
                params.checkpoint_s = s;
            }
            if params.map.is_none() {
                self.error(
                    key.span().start,
                    format!(
                        "`checkpoint_s` {at} is how often the map is written, but there is no \
                         `map = \"path\"`; add one or remove `checkpoint_s`"
                    ),
                );
            }
        }
        if let Some((_, v)) = entries.take("map_voxel_m") {
            if let Some(m) = self.metres(v, &format!("`map_voxel_m` {at}")) {
                params.map_voxel_m = m;
            }
        }
        if let Some((_, v)) = entries.take("initial_map") {
            params.initial_map = self.cloud_file(v, &format!("`initial_map` {at}"), base_dir, true);
        }
        if let Some((_, v)) = entries.take("global_voxel_m") {
            if let Some(m) = self.metres(v, &format!("`global_voxel_m` {at}")) {
                params.global_voxel_m = m;
            }
        }
        if let Some((_, v)) = entries.take("dynamic_threshold_m") {
            if let Some(m) = self.metres(v, &format!("`dynamic_threshold_m` {at}")) {
                params.dynamic_threshold_m = Some(m as f32);
            }
        }
        params
    }

    /// A positive, finite number of metres (below 1e6: anything larger is a typo).
    pub(crate) fn metres(&mut self, value: &Value<'_>, what: &str) -> Option<f64> {
        self.number(value, what, "a positive number of metres", |m| {
            m > 0.0 && m < 1e6
        })
    }

    /// A `.pcd` or `.ply` path; `must_exist` for a file that is read.
    pub(crate) fn cloud_file(
        &mut self,
        value: &Value<'_>,
        what: &str,
        base_dir: &Path,
        must_exist: bool,
    ) -> Option<MapFile> {
        let path = self.path(value, what, base_dir)?;
        let Some(format) = CloudFormat::from_path(&path) else {
            self.error(
                value.span().start,
                format!(
                    "{what} `{}` must end in .pcd or .ply (the file format follows the \
                     extension)",
                    path.display()
                ),
            );
            return None;
        };
        if must_exist && !path.is_file() {
            self.error(
                value.span().start,
                format!("{what}: no file `{}`", path.display()),
            );
            return None;
        }
        Some(MapFile { path, format })
    }
}

/// `key = value` pairs of a mapper node for `lidarflow check`.
fn describe(p: &MapperParams) -> Vec<(&'static str, String)> {
    let o = &p.odometry;
    let file = |f: Option<&Path>| f.map_or_else(|| "none".to_string(), |p| p.display().to_string());
    vec![
        ("range_m", format!("{}..{}", o.min_range_m, o.max_range_m)),
        ("voxel_size_m", o.voxel_size_m.to_string()),
        ("metric", format!("{:?}", o.metric)),
        ("deskew", o.deskew.to_string()),
        (
            "trajectory",
            p.trajectory.as_ref().map_or_else(
                || "none".to_string(),
                |t| format!("{} ({:?})", t.path.display(), t.format),
            ),
        ),
        ("map", file(p.map.as_ref().map(|m| m.path.as_path()))),
        ("checkpoint_s", p.checkpoint_s.to_string()),
        ("map_voxel_m", p.map_voxel_m.to_string()),
        (
            "initial_map",
            file(p.initial_map.as_ref().map(|m| m.path.as_path())),
        ),
        (
            "dynamic_threshold_m",
            p.dynamic_threshold_m
                .map_or_else(|| "off".to_string(), |m| m.to_string()),
        ),
    ]
}

/// The `mapper` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "mapper",
    keys: || MAPPER_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).mapper(t.entries, &t.at(), t.base_dir)))
}

impl KindParams for MapperParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn publishes_poses(&self) -> bool {
        true
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}
