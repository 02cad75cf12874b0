//! `kind = "ouster"`: where packets come from, and the sensor metadata that decodes them.

use std::path::PathBuf;

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use lidarflow_ouster::SensorInfo;
use serde::Deserialize;

use crate::sources::{source, SensorPort, Source, SourceTable};
use lidarflow_cloud::Mount;

/// UDP port Ouster sensors send lidar packets to (factory setting).
pub const OUSTER_LIDAR_PORT: u16 = 7502;

/// UDP port Ouster sensors send IMU packets to (factory setting).
pub const OUSTER_IMU_PORT: u16 = 7503;

/// Columns per frame of `sim://`: the simulator is an OS1 in lidar mode 1024x10.
pub const SIM_COLUMNS_PER_FRAME: usize = 1024;

/// Channels of `sim://`: the simulator is an OS1-64.
pub const SIM_CHANNELS: usize = 64;

/// How the sensor's metadata URL is spelt in messages.
pub const METADATA_HOWTO: &str = "curl http://<sensor>/api/v1/sensor/metadata > FILE.json";

/// Parameters of an `ouster` node.
#[derive(Debug, Clone, PartialEq)]
pub struct OusterParams {
    /// Where packets come from.
    pub source: Source,
    /// The metadata file, resolved against the graph file's folder; `None` for `sim://`
    /// without one (the simulator's own metadata is used).
    pub metadata: Option<PathBuf>,
    /// The metadata as read when the graph was loaded; `None` exactly when `metadata` is.
    /// Boxed: the beam tables make it large, and it sits in every `NodeKind`.
    pub info: Option<Box<SensorInfo>>,
    /// Points one frame may hold; `None` sizes it from the metadata.
    pub max_points: Option<usize>,
    /// Stop after publishing this many frames; `None` runs until the source ends.
    pub frames: Option<u64>,
    /// Where the sensor sits on the robot; `None`: points stay in the sensor's frame.
    pub mount: Option<Mount>,
}

impl OusterParams {
    /// Points one frame can hold: `max_points`, or columns x channels x returns of the
    /// metadata (the simulator's OS1-64 1024x10 single return for `sim://`). No margin:
    /// the decoder fills each (column, row, return) of a frame at most once (duplicate
    /// packets are dropped), so this bound is exact.
    pub fn frame_capacity(&self) -> usize {
        if let Some(max) = self.max_points {
            return max;
        }
        match &self.info {
            Some(info) => {
                let returns = if info.profile.is_dual() { 2 } else { 1 };
                usize::from(info.columns_per_frame) * usize::from(info.pixels_per_column) * returns
            }
            None => SIM_COLUMNS_PER_FRAME * SIM_CHANNELS,
        }
    }
}

/// An `ouster` node's own keys as the file writes them (where packets come from is
/// [`SourceTable`]).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct OusterTable {
    metadata: Option<String>,
    max_points: Option<u64>,
    frames: Option<u64>,
}

/// The `ouster` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<OusterParams>();

impl Kind for OusterParams {
    const NAME: &'static str = "ouster";
    fn keys() -> Vec<&'static str> {
        // `metadata`, then where packets come from, then the frame keys.
        let mut keys = fields::<OusterTable>();
        keys.splice(1..1, fields::<SourceTable>());
        keys
    }
    /// Reads and checks an `ouster` node's parameters, reading its metadata file (None
    /// when a required one is missing or wrong; every problem is reported).
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let o: OusterTable = t.read()?;
        let s: SourceTable = t.read()?;
        let name = t.name;
        let port = SensorPort {
            number: OUSTER_LIDAR_PORT,
            optional: true,
            // ouster-ros's lidar packets in its default namespace (`os_sensor_node.cpp`).
            bag_topic: "/ouster/lidar_packets",
        };
        let source = source(t, &s, port);
        let mount = crate::sources::mount(t, &s);
        let is_sim = matches!(source, Some(Source::Sim(_)));
        let (metadata, info, metadata_ok) = match o.metadata.as_deref() {
            None if t.has("metadata") => {
                t.expect("metadata", "a file path", false);
                (None, None, false)
            }
            None if is_sim || source.is_none() => (None, None, true),
            None => {
                t.missing(format!(
                    "node `{name}` (kind ouster) has no `metadata`; add `metadata = \"sensor.json\"`, \
                     the sensor's metadata JSON ({METADATA_HOWTO})"
                ));
                (None, None, false)
            }
            Some(file) => match t.file_path("metadata", file, "a file path") {
                None => (None, None, false),
                Some(path) => {
                    let read = std::fs::read_to_string(&path)
                        .map_err(|e| format!("cannot read {}: {e}", path.display()))
                        .and_then(|text| {
                            SensorInfo::from_json(&text)
                                .map_err(|e| format!("{}: {e}", path.display()))
                        });
                    match read {
                        Ok(info) => (Some(path), Some(Box::new(info)), true),
                        Err(problem) => {
                            let what = t.what("metadata");
                            t.error_at(
                                "metadata",
                                format!(
                                    "{what}: {problem} (get it from the sensor: {METADATA_HOWTO})"
                                ),
                            );
                            (None, None, false)
                        }
                    }
                }
            },
        };
        let max_ok = t.integer(
            "max_points",
            o.max_points,
            1..=100_000_000,
            "points per frame",
        );
        let frames_ok = t.integer("frames", o.frames, 1..=i128::from(i64::MAX), "frames");
        if !metadata_ok || !max_ok {
            return None;
        }
        Some(OusterParams {
            source: source?,
            metadata,
            info,
            max_points: o.max_points.map(|m| m as usize),
            frames: if frames_ok { o.frames } else { None },
            mount: mount?,
        })
    }
}

/// `key = value` pairs of an ouster node for `lidarflow check`.
pub fn describe(p: &OusterParams) -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    out.push((
        "metadata",
        p.metadata.as_ref().map_or_else(
            || "from the simulator".to_string(),
            |m| m.display().to_string(),
        ),
    ));
    if let Some(info) = &p.info {
        let mode = info.lidar_mode.map_or_else(
            || format!("{}x?", info.columns_per_frame),
            |m| m.to_string(),
        );
        out.push((
            "sensor",
            format!(
                "{} {} ch {} {} (serial {})",
                if info.prod_line.is_empty() {
                    "?"
                } else {
                    &info.prod_line
                },
                info.pixels_per_column,
                mode,
                info.profile,
                info.serial_number
            ),
        ));
    }
    crate::sources::describe_source(&p.source, &mut out);
    crate::sources::describe_mount(p.mount.as_ref(), &mut out);
    if let Some(m) = p.max_points {
        out.push(("max_points", m.to_string()));
    }
    if let Some(f) = p.frames {
        out.push(("frames", f.to_string()));
    }
    out
}

impl KindParams for OusterParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(OusterParams::frame_capacity(self))
    }
    fn replays_at_max(&self) -> bool {
        self.source.replays_at_max()
    }
    fn rate_hz(&self) -> Option<f64> {
        let mode = self.info.as_ref().and_then(|i| i.lidar_mode);
        Some(mode.map_or(10.0, |m| f64::from(m.fps)))
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}
