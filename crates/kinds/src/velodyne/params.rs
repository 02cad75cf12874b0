//! `kind = "velodyne"`: the model, where packets come from, and decoder options.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use lidarflow_graph::read::{
    hint, number_of, Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value,
};
use lidarflow_velodyne::{Model, ReturnMode};
use toml::de::DeValue;

use crate::read::Reader;
use crate::sources::{describe_source, SensorPort, SimScene, SimSource, Source, Speed};

/// Parameters of a `velodyne` node.
#[derive(Debug, Clone, PartialEq)]
pub struct VelodyneParams {
    /// Sensor model (the packets' product byte is only a cross-check).
    pub model: Model,
    /// Where packets come from.
    pub source: Source,
    /// Rotation rate the sensor is set to, revolutions per minute (sizes the frames).
    pub rpm: u32,
    /// Return mode; `None` reads it from each packet.
    pub return_mode: Option<ReturnMode>,
    /// VeloView XML or ROS YAML calibration overriding the built-in tables.
    pub calibration: Option<PathBuf>,
    /// Azimuth where one frame ends and the next begins, degrees.
    pub cut_angle_deg: f32,
    /// Keep only azimuths in `[min, max]` degrees (clockwise from min).
    pub fov_deg: Option<(f32, f32)>,
    /// Nearer points are dropped, metres.
    pub min_range_m: f32,
    /// Farther points are dropped, metres.
    pub max_range_m: f32,
    /// Points one frame may hold; `None` sizes it from the model, rpm and return mode.
    pub max_points: Option<usize>,
    /// Stop after publishing this many frames; `None` runs until the source ends.
    pub frames: Option<u64>,
}

/// Default `rpm`: Velodyne's factory setting, 10 revolutions per second.
pub const DEFAULT_RPM: u32 = 600;

/// Slowest rotation Velodyne sensors support, rpm.
pub const MIN_RPM: u32 = 300;

/// Fastest rotation Velodyne sensors support, rpm.
pub const MAX_RPM: u32 = 1200;

/// Default nearest range: 0.4 m, inside which Velodyne sensors report their own housing
/// and near-field noise (velodyne-decoder's and ros-drivers' `min_range` default is 0.4).
pub const DEFAULT_MIN_RANGE_M: f32 = 0.4;

/// Default farthest range: 200 m, beyond every model's rated range, so nothing real is cut.
pub const DEFAULT_MAX_RANGE_M: f32 = 200.0;

/// Headroom on the computed frame size: the rotation rate drifts a little around its
/// setting, and a frame split late by a packet holds a few more firings.
pub const FRAME_SIZE_MARGIN: f64 = 1.05;

impl VelodyneParams {
    /// Points one frame can hold: `max_points`, or one revolution at `rpm` of every
    /// laser (both returns unless the return mode is known to be single), plus margin.
    pub fn frame_capacity(&self) -> usize {
        if let Some(max) = self.max_points {
            return max;
        }
        let spec = self.model.spec();
        let revolution_ns = 60e9 / f64::from(self.rpm.max(1));
        let sequences = revolution_ns / f64::from(spec.sequence_ns.max(1));
        let lasers_per_sequence = match spec.layout {
            lidarflow_velodyne::model::BlockLayout::TwoSequencesOf16 => 16.0,
            lidarflow_velodyne::model::BlockLayout::OneSequenceOf32 => 32.0,
        };
        let returns = match self.return_mode {
            Some(ReturnMode::Strongest | ReturnMode::Last) => 1.0,
            Some(ReturnMode::Dual) | None => 2.0,
        };
        (sequences * lasers_per_sequence * returns * FRAME_SIZE_MARGIN).ceil() as usize
    }
}

/// Every key a `velodyne` node may have besides the common ones.
pub const VELODYNE_KEYS: &[&str] = &[
    "model",
    "source",
    "speed",
    "loop",
    "seconds",
    "seed",
    "rpm",
    "return_mode",
    "calibration",
    "cut_angle_deg",
    "fov_deg",
    "min_range_m",
    "max_range_m",
    "max_points",
    "frames",
    "recv_buffer_bytes",
    "multicast_group",
    "sensor_address",
];

/// Velodyne's data port; `velodyne` sources spell it out.
const VELODYNE_PORT: SensorPort = SensorPort {
    number: 2368,
    optional: false,
};

const MODEL_NAMES: &[&str] = &["VLP-16", "Puck Hi-Res", "VLP-32C", "HDL-32E"];

const RETURN_MODES: &[&str] = &["strongest", "last", "dual"];

impl Reader<'_, '_> {
    /// Reads and checks a `velodyne` node's parameters (None when a required one is
    /// missing or wrong; every problem is reported).
    pub(crate) fn velodyne(
        &mut self,
        entries: &mut Entries<'_, '_>,
        name: &str,
        name_span: Range<usize>,
        base_dir: &Path,
    ) -> Option<VelodyneParams> {
        let at = format!("in node `{name}`");
        let model = match entries.take("model") {
            None => {
                self.error(
                    name_span.start,
                    format!(
                        "node `{name}` (kind velodyne) has no `model`; add `model = \"VLP-16\"` \
                         (or Puck Hi-Res, VLP-32C, HDL-32E)"
                    ),
                );
                None
            }
            Some((_, value)) => match value.get_ref() {
                DeValue::String(s) => match Model::from_str(s) {
                    Ok(model) => Some(model),
                    Err(_) => {
                        let hint = hint(s, MODEL_NAMES, "supported models are");
                        self.error(
                            value.span().start,
                            format!("unknown Velodyne model `{s}` {at}{hint}"),
                        );
                        None
                    }
                },
                _ => {
                    let found = self.found(value);
                    self.error(
                        value.span().start,
                        format!("`model` {at} must be a string such as \"VLP-16\", found {found}"),
                    );
                    None
                }
            },
        };
        let source = self.source(entries, name, name_span.clone(), base_dir, VELODYNE_PORT);
        let mut params = VelodyneParams {
            model: model.unwrap_or(Model::Vlp16),
            source: source.clone().unwrap_or(Source::Sim(SimSource {
                scene: SimScene::Street,
                speed: Speed::Factor(1.0),
                seconds: None,
                seed: 0,
            })),
            rpm: DEFAULT_RPM,
            return_mode: None,
            calibration: None,
            cut_angle_deg: 0.0,
            fov_deg: None,
            min_range_m: DEFAULT_MIN_RANGE_M,
            max_range_m: DEFAULT_MAX_RANGE_M,
            max_points: None,
            frames: None,
        };
        if let Some((_, v)) = entries.take("rpm") {
            let rpm = self.integer(
                v,
                &format!("`rpm` {at}"),
                i128::from(MIN_RPM)..=i128::from(MAX_RPM),
                "revolutions per minute",
            );
            if let Some(rpm) = rpm.and_then(|r| u32::try_from(r).ok()) {
                params.rpm = rpm;
            }
        }
        if let Some((_, v)) = entries.take("return_mode") {
            params.return_mode = match v.get_ref() {
                DeValue::String(s) => match s.as_ref() {
                    "strongest" => Some(ReturnMode::Strongest),
                    "last" => Some(ReturnMode::Last),
                    "dual" => Some(ReturnMode::Dual),
                    other => {
                        let hint = hint(other, RETURN_MODES, "the modes are");
                        self.error(
                            v.span().start,
                            format!("unknown `return_mode` `{other}` {at}{hint}"),
                        );
                        None
                    }
                },
                _ => {
                    let found = self.found(v);
                    self.error(
                        v.span().start,
                        format!(
                            "`return_mode` {at} must be \"strongest\", \"last\" or \"dual\", found {found}"
                        ),
                    );
                    None
                }
            };
        }
        if let Some((_, v)) = entries.take("calibration") {
            params.calibration = self.path(v, &format!("`calibration` {at}"), base_dir);
        }
        if let Some((_, v)) = entries.take("cut_angle_deg") {
            let angle = self.number(
                v,
                &format!("`cut_angle_deg` {at}"),
                "an angle from 0 to less than 360 degrees",
                |a| (0.0..360.0).contains(&a),
            );
            if let Some(angle) = angle {
                params.cut_angle_deg = angle as f32;
            }
        }
        if let Some((_, v)) = entries.take("fov_deg") {
            params.fov_deg = self.fov(v, &at);
        }
        for (key, slot) in [
            ("min_range_m", &mut params.min_range_m),
            ("max_range_m", &mut params.max_range_m),
        ] {
            if let Some((_, v)) = entries.take(key) {
                let metres = self.number(
                    v,
                    &format!("`{key}` {at}"),
                    "a distance in metres, 0 or more",
                    |m| (0.0..=1e4).contains(&m),
                );
                if let Some(metres) = metres {
                    *slot = metres as f32;
                }
            }
        }
        if params.min_range_m > params.max_range_m {
            self.error(
                name_span.start,
                format!(
                    "node `{name}`: min_range_m ({}) is above max_range_m ({}), so every point would be dropped",
                    params.min_range_m, params.max_range_m
                ),
            );
        }
        if let Some((_, v)) = entries.take("max_points") {
            let max = self.integer(
                v,
                &format!("`max_points` {at}"),
                1..=100_000_000,
                "points per frame",
            );
            params.max_points = max.and_then(|m| usize::try_from(m).ok());
        }
        params.frames = self.frame_limit(entries, &at);
        let (model, source) = (model?, source?);
        params.model = model;
        params.source = source;
        Some(params)
    }

    pub(crate) fn fov(&mut self, value: &Value<'_>, at: &str) -> Option<(f32, f32)> {
        let bounds = match value.get_ref() {
            DeValue::Array(items) if items.len() == 2 => {
                let a = number_of(items[0].get_ref());
                let b = number_of(items[1].get_ref());
                match (a, b) {
                    (Some(a), Some(b))
                        if (0.0..=360.0).contains(&a) && (0.0..=360.0).contains(&b) && a != b =>
                    {
                        Some((a as f32, b as f32))
                    }
                    _ => None,
                }
            }
            _ => None,
        };
        if bounds.is_none() {
            let found = self.found(value);
            self.error(
                value.span().start,
                format!(
                    "`fov_deg` {at} must be [min, max] in degrees from 0 to 360, min != max \
                     (clockwise from min, e.g. [270, 90] for the front half), found {found}"
                ),
            );
        }
        bounds
    }
}

/// `key = value` pairs of a velodyne node for `lidarflow check`.
pub fn describe(p: &VelodyneParams) -> Vec<(&'static str, String)> {
    let mut out = vec![("model", p.model.name().to_string())];
    describe_source(&p.source, &mut out);
    out.push(("rpm", p.rpm.to_string()));
    out.push((
        "return_mode",
        p.return_mode.map_or_else(
            || "from packets".to_string(),
            |m| format!("{m:?}").to_lowercase(),
        ),
    ));
    if let Some(c) = &p.calibration {
        out.push(("calibration", c.display().to_string()));
    }
    out.push(("cut_angle_deg", p.cut_angle_deg.to_string()));
    if let Some((a, b)) = p.fov_deg {
        out.push(("fov_deg", format!("[{a}, {b}]")));
    }
    out.push(("min_range_m", p.min_range_m.to_string()));
    out.push(("max_range_m", p.max_range_m.to_string()));
    if let Some(f) = p.frames {
        out.push(("frames", f.to_string()));
    }
    out
}

/// The `velodyne` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "velodyne",
    keys: || VELODYNE_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    let params = Reader(c).velodyne(t.entries, t.name, t.name_span.clone(), t.base_dir)?;
    Some(Arc::new(params))
}

impl KindParams for VelodyneParams {
    fn consumes(&self) -> Option<DataKind> {
        None
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn frame_capacity(&self) -> Option<usize> {
        Some(VelodyneParams::frame_capacity(self))
    }
    fn replays_at_max(&self) -> bool {
        self.source.replays_at_max()
    }
    fn rate_hz(&self) -> Option<f64> {
        Some(f64::from(self.rpm) / 60.0)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}
