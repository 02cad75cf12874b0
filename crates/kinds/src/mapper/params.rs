//! `kind = "mapper"`: odometry settings, the initial map, and what it saves.

use std::path::{Path, PathBuf};

use lidarflow_graph::read::{fields, hint, Check, DataKind, Kind, KindDef, KindParams};
use lidarflow_register::{Metric, OdometryConfig};
use serde::Deserialize;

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

/// A mapper node's table as written: every key optional, checked and turned into
/// [`MapperParams`] by [`Kind::read`] (the voxel size follows the range unless set).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct MapperTable {
    /// `max_range_m`: also sets the voxel size (KISS-ICP: range / 100) unless given.
    max_range_m: Option<f64>,
    /// `min_range_m`.
    min_range_m: Option<f64>,
    /// `voxel_size_m`.
    voxel_size_m: Option<f64>,
    /// `max_points_per_voxel`.
    max_points_per_voxel: Option<i64>,
    /// `deskew`.
    deskew: Option<bool>,
    /// `imu`: predict (and deskew) rotations with the IMU of the Ouster source upstream.
    imu: Option<bool>,
    /// `metric`: `point_to_plane` or `point_to_point`.
    metric: Option<String>,
    /// `max_iterations`.
    max_iterations: Option<i64>,
    /// `trajectory`: the path of the trajectory file.
    trajectory: Option<String>,
    /// `format` of the trajectory: any value, so that one without a `trajectory` is
    /// reported as such only.
    format: Option<toml::Value>,
    /// `map`: the path of the map written.
    map: Option<String>,
    /// `checkpoint_s`.
    checkpoint_s: Option<f64>,
    /// `map_voxel_m`.
    map_voxel_m: Option<f64>,
    /// `initial_map`: the path of the map read first.
    initial_map: Option<String>,
    /// `global_voxel_m`.
    global_voxel_m: Option<f64>,
    /// `dynamic_threshold_m`.
    dynamic_threshold_m: Option<f64>,
}

/// The metrics `metric` names, the default first.
const METRICS: &[&str] = &["point_to_plane", "point_to_point"];

/// The `mapper` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<MapperParams>();

impl Kind for MapperParams {
    const NAME: &'static str = "mapper";
    fn keys() -> Vec<&'static str> {
        fields::<MapperTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let m: MapperTable = t.read()?;
        let mut params = MapperParams::default();
        if let Some(max) = metres(t, "max_range_m", m.max_range_m) {
            params.odometry = OdometryConfig::for_max_range(max);
        }
        let o = &mut params.odometry;
        if let Some(min) = metres(t, "min_range_m", m.min_range_m) {
            o.min_range_m = min;
        }
        if let Some(voxel) = metres(t, "voxel_size_m", m.voxel_size_m) {
            o.voxel_size_m = voxel;
        }
        if t.integer(
            "max_points_per_voxel",
            m.max_points_per_voxel,
            1..=1000,
            "points",
        ) {
            if let Some(n) = m.max_points_per_voxel {
                o.max_points_per_voxel = n as usize;
            }
        }
        if t.integer("max_iterations", m.max_iterations, 1..=10_000, "") {
            if let Some(n) = m.max_iterations {
                o.max_iterations = n as u32;
            }
        }
        if t.expect("deskew", "true or false", true) {
            if let Some(deskew) = m.deskew {
                o.deskew = deskew;
            }
        }
        if t.expect("imu", "true or false", true) {
            if let Some(imu) = m.imu {
                o.use_imu = imu;
            }
        }
        let choices: Vec<String> = METRICS.iter().map(|c| format!("\"{c}\"")).collect();
        let choices = choices.join(", ");
        if t.expect("metric", &format!("one of {choices}"), true) {
            match m.metric.as_deref() {
                None | Some("point_to_plane") => o.metric = Metric::PointToPlane,
                Some("point_to_point") => o.metric = Metric::PointToPoint,
                Some(word) => {
                    let hint = hint(word, METRICS, "the choices are");
                    let at = t.at();
                    t.error_at("metric", format!("unknown `metric` `{word}` {at}{hint}"));
                }
            }
        }
        // The odometry's own check, said where its first range or voxel key is written.
        let first = ["max_range_m", "min_range_m", "voxel_size_m"]
            .into_iter()
            .find_map(|key| t.value(key));
        if let (Err(e), Some(first)) = (params.odometry.validate(), first) {
            let at = t.at();
            t.error(first.span().start, format!("{at}: {e}"));
        }

        let at = t.at();
        if t.has("trajectory") {
            let path = t.file_path(
                "trajectory",
                m.trajectory.as_deref().unwrap_or(""),
                "a file path",
            );
            let format = match &m.format {
                None => Some(TrajectoryFormat::Tum),
                Some(toml::Value::String(s)) if s == "tum" => Some(TrajectoryFormat::Tum),
                Some(toml::Value::String(s)) if s == "kitti" => Some(TrajectoryFormat::Kitti),
                Some(_) => {
                    t.expect("format", "\"tum\" or \"kitti\"", false);
                    None
                }
            };
            if let (Some(path), Some(format)) = (path, format) {
                params.trajectory = Some(TrajectoryFile { path, format });
            }
        } else if t.has("format") {
            t.error_at_key(
                "format",
                format!(
                    "`format` {at} is the trajectory file's format, but there is no \
                     `trajectory = \"path\"`; add one or remove `format`"
                ),
            );
        }
        params.map = cloud_file(t, "map", m.map.as_deref(), false);
        let expect = format!("a number of seconds from 0 (only at the stop) to {MAX_CHECKPOINT_S}");
        let ok = |s| (0.0..=MAX_CHECKPOINT_S).contains(&s);
        if t.number("checkpoint_s", m.checkpoint_s, &expect, ok) {
            if let Some(s) = m.checkpoint_s {
                params.checkpoint_s = s;
            }
        }
        if t.has("checkpoint_s") && params.map.is_none() {
            t.error_at_key(
                "checkpoint_s",
                format!(
                    "`checkpoint_s` {at} is how often the map is written, but there is no \
                     `map = \"path\"`; add one or remove `checkpoint_s`"
                ),
            );
        }
        if let Some(voxel) = metres(t, "map_voxel_m", m.map_voxel_m) {
            params.map_voxel_m = voxel;
        }
        params.initial_map = cloud_file(t, "initial_map", m.initial_map.as_deref(), true);
        if let Some(voxel) = metres(t, "global_voxel_m", m.global_voxel_m) {
            params.global_voxel_m = voxel;
        }
        if let Some(threshold) = metres(t, "dynamic_threshold_m", m.dynamic_threshold_m) {
            params.dynamic_threshold_m = Some(threshold as f32);
        }
        Some(params)
    }
}

/// `key`'s value if it is a positive, finite number of metres (below 1e6: anything
/// larger is a typo); `None` when it is not written or not that (reported).
fn metres(t: &mut Check<'_, '_, '_, '_>, key: &str, value: Option<f64>) -> Option<f64> {
    let ok = t.number(key, value, "a positive number of metres", |m| {
        m > 0.0 && m < 1e6
    });
    value.filter(|_| ok)
}

/// `key`'s `.pcd` or `.ply` path, resolved; `must_exist` for a file that is read.
/// `None` when it is not written or not such a path (reported).
fn cloud_file(
    t: &mut Check<'_, '_, '_, '_>,
    key: &str,
    value: Option<&str>,
    must_exist: bool,
) -> Option<MapFile> {
    if !t.has(key) {
        return None;
    }
    let path = t.file_path(key, value.unwrap_or(""), "a file path")?;
    let what = t.what(key);
    let Some(format) = CloudFormat::from_path(&path) else {
        t.error_at(
            key,
            format!(
                "{what} `{}` must end in .pcd or .ply (the file format follows the \
                 extension)",
                path.display()
            ),
        );
        return None;
    };
    if must_exist && !path.is_file() {
        t.error_at(key, format!("{what}: no file `{}`", path.display()));
        return None;
    }
    Some(MapFile { path, format })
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
        ("imu", o.use_imu.to_string()),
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
