//! `kind = "velodyne"`: the model, where packets come from, and decoder options.

use std::path::PathBuf;
use std::str::FromStr;

use lidarflow_graph::read::{fields, hint, Check, DataKind, Kind, KindDef, KindParams};
use lidarflow_velodyne::{Model, ReturnMode};
use serde::Deserialize;

use crate::sources::{
    describe_source, source, SensorPort, SimScene, SimSource, Source, SourceTable, Speed,
};
use lidarflow_cloud::Mount;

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
    /// Where the sensor sits on the robot; `None`: points stay in the sensor's frame.
    pub mount: Option<Mount>,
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

/// A `velodyne` node's own keys as the file writes them (where packets come from is
/// [`SourceTable`]).
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct VelodyneTable {
    model: Option<String>,
    rpm: Option<u64>,
    return_mode: Option<String>,
    calibration: Option<String>,
    cut_angle_deg: Option<f64>,
    fov_deg: Option<Vec<f64>>,
    min_range_m: Option<f64>,
    max_range_m: Option<f64>,
    max_points: Option<u64>,
    frames: Option<u64>,
}

/// Velodyne's data port; `velodyne` sources spell it out.
const VELODYNE_PORT: SensorPort = SensorPort {
    number: 2368,
    optional: false,
    // velodyne_driver's topic (ros-drivers/velodyne, `velodyne_driver/src/driver/driver.cpp`).
    bag_topic: "/velodyne_packets",
};

const MODEL_NAMES: &[&str] = &["VLP-16", "Puck Hi-Res", "VLP-32C", "HDL-32E"];

const RETURN_MODES: &[&str] = &["strongest", "last", "dual"];

/// The `velodyne` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<VelodyneParams>();

impl Kind for VelodyneParams {
    const NAME: &'static str = "velodyne";
    fn keys() -> Vec<&'static str> {
        // `model`, then where packets come from, then the decoder's keys.
        let mut keys = fields::<VelodyneTable>();
        keys.splice(1..1, fields::<SourceTable>());
        keys
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let v: VelodyneTable = t.read()?;
        let s: SourceTable = t.read()?;
        let at = t.at();
        let name = t.name;
        let model = match v.model.as_deref() {
            Some(m) => match Model::from_str(m) {
                Ok(model) => Some(model),
                Err(_) => {
                    let hint = hint(m, MODEL_NAMES, "supported models are");
                    t.error_at("model", format!("unknown Velodyne model `{m}` {at}{hint}"));
                    None
                }
            },
            None if t.has("model") => {
                t.expect("model", "a string such as \"VLP-16\"", false);
                None
            }
            None => {
                t.missing(format!(
                    "node `{name}` (kind velodyne) has no `model`; add `model = \"VLP-16\"` \
                     (or Puck Hi-Res, VLP-32C, HDL-32E)"
                ));
                None
            }
        };
        let source = source(t, &s, VELODYNE_PORT);
        let mount = crate::sources::mount(t, &s);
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
            mount: None,
        };
        let rpm_range = i128::from(MIN_RPM)..=i128::from(MAX_RPM);
        if t.integer("rpm", v.rpm, rpm_range, "revolutions per minute") {
            params.rpm = v.rpm.map_or(params.rpm, |r| r as u32);
        }
        let modes = "\"strongest\", \"last\" or \"dual\"";
        if t.expect("return_mode", modes, true) {
            params.return_mode = match v.return_mode.as_deref() {
                None => None,
                Some("strongest") => Some(ReturnMode::Strongest),
                Some("last") => Some(ReturnMode::Last),
                Some("dual") => Some(ReturnMode::Dual),
                Some(other) => {
                    let hint = hint(other, RETURN_MODES, "the modes are");
                    t.error_at(
                        "return_mode",
                        format!("unknown `return_mode` `{other}` {at}{hint}"),
                    );
                    None
                }
            };
        }
        params.calibration = match v.calibration.as_deref() {
            Some(c) => t.file_path("calibration", c, "a file path"),
            None => {
                t.expect("calibration", "a file path", true);
                None
            }
        };
        let angle = "an angle from 0 to less than 360 degrees";
        if t.number("cut_angle_deg", v.cut_angle_deg, angle, |a| {
            (0.0..360.0).contains(&a)
        }) {
            params.cut_angle_deg = v.cut_angle_deg.map_or(0.0, |a| a as f32);
        }
        let fov = match v.fov_deg.as_deref() {
            Some(&[a, b]) if (0.0..=360.0).contains(&a) && (0.0..=360.0).contains(&b) && a != b => {
                Some((a as f32, b as f32))
            }
            _ => None,
        };
        let fov_ok = fov.is_some() || (v.fov_deg.is_none() && !t.has("fov_deg"));
        if t.expect(
            "fov_deg",
            "[min, max] in degrees from 0 to 360, min != max (clockwise from min, e.g. \
             [270, 90] for the front half)",
            fov_ok,
        ) {
            params.fov_deg = fov;
        }
        for (key, value, slot) in [
            ("min_range_m", v.min_range_m, &mut params.min_range_m),
            ("max_range_m", v.max_range_m, &mut params.max_range_m),
        ] {
            let metres = "a distance in metres, 0 or more";
            if t.number(key, value, metres, |m| (0.0..=1e4).contains(&m)) {
                *slot = value.map_or(*slot, |m| m as f32);
            }
        }
        if params.min_range_m > params.max_range_m {
            t.missing(format!(
                "node `{name}`: min_range_m ({}) is above max_range_m ({}), so every point would be dropped",
                params.min_range_m, params.max_range_m
            ));
        }
        if t.integer(
            "max_points",
            v.max_points,
            1..=100_000_000,
            "points per frame",
        ) {
            params.max_points = v.max_points.map(|m| m as usize);
        }
        if t.integer("frames", v.frames, 1..=i128::from(i64::MAX), "frames") {
            params.frames = v.frames;
        }
        params.model = model?;
        params.source = source?;
        params.mount = mount?;
        Some(params)
    }
}

/// `key = value` pairs of a velodyne node for `lidarflow check`.
pub fn describe(p: &VelodyneParams) -> Vec<(&'static str, String)> {
    let mut out = vec![("model", p.model.name().to_string())];
    describe_source(&p.source, &mut out);
    crate::sources::describe_mount(p.mount.as_ref(), &mut out);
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
