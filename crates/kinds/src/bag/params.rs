//! `kind = "bag"`: the ROS 2 bag, its PointCloud2 topic and the replay's pace.

use std::path::PathBuf;

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

use crate::read::NumberOrWord;
use crate::sources::{speed, Speed};

/// Default `max_points`: an OS1-128 at 2048 columns, single return (as `ros2_in`'s).
pub const DEFAULT_BAG_MAX_POINTS: usize = crate::ros2_in::DEFAULT_ROS2_IN_MAX_POINTS;

/// Parameters of a `bag` source.
#[derive(Debug, Clone, PartialEq)]
pub struct BagParams {
    /// The bag: its folder, or its `.db3` or `.mcap` file (resolved against the graph
    /// file's folder).
    pub path: PathBuf,
    /// The `sensor_msgs/msg/PointCloud2` topic played.
    pub topic: String,
    /// Pace: a factor of the recorded one, or `max` (a batch run).
    pub speed: Speed,
    /// Start again at the end.
    pub looping: bool,
    /// The most points a cloud may have (sizes the frames of the chain).
    pub max_points: usize,
}

/// A `bag` node's table as written.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct BagTable {
    /// [`BagParams::path`].
    path: Option<String>,
    /// [`BagParams::topic`].
    topic: Option<String>,
    /// [`BagParams::speed`].
    speed: Option<NumberOrWord>,
    /// [`BagParams::looping`].
    #[serde(rename = "loop")]
    looping: Option<bool>,
    /// [`BagParams::max_points`].
    max_points: Option<i64>,
}

/// The `bag` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<BagParams>();

impl Kind for BagParams {
    const NAME: &'static str = "bag";
    fn keys() -> Vec<&'static str> {
        fields::<BagTable>()
    }
    /// `None` when `path` or `topic` is missing or a value is wrong (reported).
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let b: BagTable = t.read()?;
        let name = t.name;
        let at = t.at();
        for (key, example) in [("path", "\"drive_bag\""), ("topic", "\"/points\"")] {
            if !t.has(key) {
                t.missing(format!(
                    "node `{name}` (kind bag) has no `{key}`; add `{key} = {example}` (the \
                     bag's folder or file, and its PointCloud2 topic)"
                ));
            }
        }
        let topic = crate::ros2::ros_name(t, "topic", b.topic, false);
        let speed = match t.has("speed") {
            true => speed(t, "speed", b.speed.as_ref()),
            false => Some(Speed::Factor(1.0)),
        };
        let looping = t
            .expect("loop", "true or false", true)
            .then_some(b.looping.unwrap_or(false));
        let max_points = crate::read::max_points(
            t,
            b.max_points,
            DEFAULT_BAG_MAX_POINTS,
            crate::ros2_in::MAX_ROS2_IN_POINTS,
        );
        let path = t.file_path(
            "path",
            b.path.as_deref().unwrap_or(""),
            "a bag's folder or file",
        )?;
        if let Err(e) = lidarflow_rosbag::storage_file(&path) {
            t.error_at("path", format!("`path` {at}: {e}"));
            return None;
        }
        Some(BagParams {
            path,
            topic: topic?,
            speed: speed?,
            looping: looping?,
            max_points: max_points?,
        })
    }
}

impl KindParams for BagParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(self.max_points)
    }
    fn replays_at_max(&self) -> bool {
        self.speed == Speed::Max
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        vec![
            ("path", self.path.display().to_string()),
            ("topic", self.topic.clone()),
            (
                "speed",
                match self.speed {
                    Speed::Factor(f) => f.to_string(),
                    Speed::Max => "max".to_string(),
                },
            ),
            ("loop", self.looping.to_string()),
            ("max_points", self.max_points.to_string()),
        ]
    }
}
