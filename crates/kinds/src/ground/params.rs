//! `kind = "ground"`: the segmentation method (RANSAC plane or concentric zones) and its
//! settings.

use std::sync::Arc;

use lidarflow_graph::read::{
    Checker, DataKind, Entries, KindDef, KindParams, NodeTable, TOML_INT_MAX,
};
use lidarflow_segment::{RansacParams, ZoneParams};

use crate::read::Reader;

/// Parameters of a `ground` node.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundParams {
    /// The method and its parameters.
    pub method: lidarflow_segment::Method,
}

/// Every key a `ground` node may have besides the common ones.
pub const GROUND_KEYS: &[&str] = &[
    "method",
    "sensor_height_m",
    "min_range_m",
    "max_range_m",
    "ground_thickness_m",
    "max_step_m",
    "min_uprightness",
    "distance_m",
    "iterations",
    "seed",
    "max_tilt_deg",
];

impl Reader<'_, '_> {
    /// A ground node's method.
    pub(crate) fn ground(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> GroundParams {
        let method_name = self.choice(entries, "method", at, &["zones", "ransac"], "zones");
        let (own, others): (&[&str], &[&str]) = match method_name.as_str() {
            "ransac" => (
                &["distance_m", "iterations", "seed", "max_tilt_deg"],
                &[
                    "sensor_height_m",
                    "min_range_m",
                    "max_range_m",
                    "ground_thickness_m",
                    "max_step_m",
                    "min_uprightness",
                ],
            ),
            _ => (
                &[
                    "sensor_height_m",
                    "min_range_m",
                    "max_range_m",
                    "ground_thickness_m",
                    "max_step_m",
                    "min_uprightness",
                ],
                &["distance_m", "iterations", "seed", "max_tilt_deg"],
            ),
        };
        self.foreign_keys(entries, others, &format!("method {method_name}"), at);
        let mut start = None;
        let method = if method_name == "ransac" {
            let mut p = RansacParams::default();
            for key in own {
                let Some((_, v)) = entries.take(key) else {
                    continue;
                };
                start.get_or_insert(v.span().start);
                let what = format!("`{key}` {at}");
                match *key {
                    "distance_m" => self.set_f32(v, &what, &mut p.distance_m),
                    "max_tilt_deg" => self.set_f32(v, &what, &mut p.max_tilt_deg),
                    "iterations" => {
                        if let Some(n) = self.integer(v, &what, 1..=10_000_000, "hypotheses") {
                            p.iterations = n as u32;
                        }
                    }
                    _ => {
                        if let Some(n) = self.integer(v, &what, 0..=TOML_INT_MAX, "") {
                            p.seed = n as u64;
                        }
                    }
                }
            }
            lidarflow_segment::Method::Ransac(p)
        } else {
            let mut p = ZoneParams::default();
            for key in own {
                let Some((_, v)) = entries.take(key) else {
                    continue;
                };
                start.get_or_insert(v.span().start);
                let what = format!("`{key}` {at}");
                let slot = match *key {
                    "sensor_height_m" => &mut p.sensor_height_m,
                    "min_range_m" => &mut p.min_range_m,
                    "max_range_m" => &mut p.max_range_m,
                    "ground_thickness_m" => &mut p.ground_thickness_m,
                    "max_step_m" => &mut p.max_step_m,
                    _ => &mut p.min_uprightness,
                };
                self.set_f32(v, &what, slot);
            }
            lidarflow_segment::Method::Zones(p)
        };
        if let (Err(e), Some(at_value)) = (lidarflow_segment::validate(&method), start) {
            self.error(at_value, format!("{at}: {e}"));
        }
        GroundParams { method }
    }
}

/// `key = value` pairs of a ground node for `lidarflow check`.
fn describe(p: &GroundParams) -> Vec<(&'static str, String)> {
    vec![("method", format!("{:?}", p.method))]
}

/// The `ground` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "ground",
    keys: || GROUND_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).ground(t.entries, &t.at())))
}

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
