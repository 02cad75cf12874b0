//! `kind = "ground"`: the segmentation method (RANSAC plane or concentric zones) and its
//! settings.

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams, TOML_INT_MAX};
use lidarflow_segment::{RansacParams, ZoneParams};
use serde::Deserialize;

use crate::read::set_f32;

/// Parameters of a `ground` node.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundParams {
    /// The method and its parameters.
    pub method: lidarflow_segment::Method,
}

/// A `ground` node's table as the file writes it: the method, and the keys of both.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct GroundTable {
    method: Option<String>,
    sensor_height_m: Option<f32>,
    min_range_m: Option<f32>,
    max_range_m: Option<f32>,
    ground_thickness_m: Option<f32>,
    max_step_m: Option<f32>,
    min_uprightness: Option<f32>,
    distance_m: Option<f32>,
    iterations: Option<u32>,
    seed: Option<u64>,
    max_tilt_deg: Option<f32>,
}

/// The zones method's keys.
const ZONE_KEYS: &[&str] = &[
    "sensor_height_m",
    "min_range_m",
    "max_range_m",
    "ground_thickness_m",
    "max_step_m",
    "min_uprightness",
];

/// The RANSAC method's keys.
const RANSAC_KEYS: &[&str] = &["distance_m", "iterations", "seed", "max_tilt_deg"];

impl Kind for GroundParams {
    const NAME: &'static str = "ground";
    fn keys() -> Vec<&'static str> {
        fields::<GroundTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let g: GroundTable = t.read()?;
        t.choice("method", g.method.as_deref(), &["zones", "ransac"]);
        let ransac = g.method.as_deref() == Some("ransac");
        let (own, others, name) = if ransac {
            (RANSAC_KEYS, ZONE_KEYS, "method ransac")
        } else {
            (ZONE_KEYS, RANSAC_KEYS, "method zones")
        };
        t.foreign(others, name);
        let method = if ransac {
            let mut p = RansacParams::default();
            set_f32(t, "distance_m", g.distance_m, &mut p.distance_m);
            set_f32(t, "max_tilt_deg", g.max_tilt_deg, &mut p.max_tilt_deg);
            if t.integer("iterations", g.iterations, 1..=10_000_000, "hypotheses") {
                p.iterations = g.iterations.unwrap_or(p.iterations);
            }
            if t.integer("seed", g.seed, 0..=TOML_INT_MAX, "") {
                p.seed = g.seed.unwrap_or(p.seed);
            }
            lidarflow_segment::Method::Ransac(p)
        } else {
            let mut p = ZoneParams::default();
            set_f32(
                t,
                "sensor_height_m",
                g.sensor_height_m,
                &mut p.sensor_height_m,
            );
            set_f32(t, "min_range_m", g.min_range_m, &mut p.min_range_m);
            set_f32(t, "max_range_m", g.max_range_m, &mut p.max_range_m);
            set_f32(
                t,
                "ground_thickness_m",
                g.ground_thickness_m,
                &mut p.ground_thickness_m,
            );
            set_f32(t, "max_step_m", g.max_step_m, &mut p.max_step_m);
            set_f32(
                t,
                "min_uprightness",
                g.min_uprightness,
                &mut p.min_uprightness,
            );
            lidarflow_segment::Method::Zones(p)
        };
        // The method's own check, said at its first key written.
        let first = own
            .iter()
            .find_map(|key| t.value(key))
            .map(|v| v.span().start);
        if let (Err(e), Some(first)) = (lidarflow_segment::validate(&method), first) {
            let at = t.at();
            t.error(first, format!("{at}: {e}"));
        }
        Some(GroundParams { method })
    }
}

/// `key = value` pairs of a ground node for `lidarflow check`.
fn describe(p: &GroundParams) -> Vec<(&'static str, String)> {
    vec![("method", format!("{:?}", p.method))]
}

/// The `ground` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<GroundParams>();

impl KindParams for GroundParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}
