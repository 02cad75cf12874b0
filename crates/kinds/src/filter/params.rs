//! `kind = "filter"`: its steps (crops, voxel grid, downsampling, outlier removal), in
//! the file's order.

use std::sync::Arc;

use lidarflow_filter::Step;
use lidarflow_graph::read::{
    hint, number_of, Checker, DataKind, Entries, KindDef, KindParams, NodeTable, Value,
    TOML_INT_MAX,
};
use toml::de::DeValue;

use crate::read::Reader;

/// Parameters of a `filter` node: its steps, in the order the file lists them.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// The steps, applied in order.
    pub steps: Vec<Step>,
}

/// Filter step keys, in the spelling of graph files.
pub const FILTER_KEYS: &[&str] = &[
    "remove_invalid",
    "crop_range_m",
    "crop_box",
    "crop_height_m",
    "voxel_m",
    "every_k",
    "random",
    "statistical",
    "radius",
];

/// Smallest `voxel_m`: a millimetre, finer than any LiDAR's range precision (VLP-16
/// ±3 cm); finer still only costs memory, and 1e-300 once became an f32 leaf of 0.
pub const MIN_VOXEL_M: f64 = 0.001;

/// Largest `voxel_m`: a kilometre, beyond any sensor's range (one voxel per frame).
pub const MAX_VOXEL_M: f64 = 1000.0;

impl Reader<'_, '_> {
    /// The steps of a filter node, in file order.
    pub(crate) fn filter(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> FilterParams {
        let mut steps = Vec::new();
        // Each key present is a step; the file's order is the order they run in.
        let mut present: Vec<(usize, &str)> = FILTER_KEYS
            .iter()
            .filter_map(|key| entries.peek(key).map(|(k, _)| (k.span().start, *key)))
            .collect();
        present.sort();
        for (_, key) in present {
            let Some((_, value)) = entries.take(key) else {
                continue;
            };
            let what = format!("`{key}` {at}");
            let step = match key {
                "remove_invalid" => match value.get_ref() {
                    DeValue::Boolean(true) => Some(Step::RemoveInvalid),
                    DeValue::Boolean(false) => None,
                    _ => {
                        self.expected(value, &what, "true");
                        None
                    }
                },
                "crop_range_m" => self
                    .pair(value, &what)
                    .map(|(min_m, max_m)| Step::CropRange { min_m, max_m }),
                "crop_height_m" => self
                    .pair(value, &what)
                    .map(|(min_z_m, max_z_m)| Step::CropHeight { min_z_m, max_z_m }),
                "voxel_m" => self
                    .number(
                        value,
                        &what,
                        &format!("a voxel edge in metres from {MIN_VOXEL_M} to {MAX_VOXEL_M}"),
                        |m| (MIN_VOXEL_M..=MAX_VOXEL_M).contains(&m),
                    )
                    .map(|m| Step::Voxel { leaf_m: m as f32 }),
                "every_k" => self
                    .integer(value, &what, 1..=TOML_INT_MAX, "keep one point in k")
                    .map(|k| Step::EveryK { k: k as usize }),
                "crop_box" => self.crop_box(value, &what),
                "random" => self.random(value, &what),
                "statistical" => self.statistical(value, &what),
                "radius" => self.radius(value, &what),
                _ => None,
            };
            if let Some(step) = step {
                match lidarflow_filter::validate(&[step]) {
                    Ok(()) => steps.push(step),
                    Err(e) => {
                        // The filter names its own fields; say what the user wrote too.
                        let found = self.found(value);
                        self.error(
                            value.span().start,
                            format!("{what} is invalid, found {found}: {e}"),
                        );
                    }
                }
            }
        }
        FilterParams { steps }
    }

    /// `[min, max]` of two numbers (`inf` allowed as a bound via a large value).
    pub(crate) fn pair(&mut self, value: &Value<'_>, what: &str) -> Option<(f32, f32)> {
        let pair = match value.get_ref() {
            DeValue::Array(items) if items.len() == 2 => {
                match (number_of(items[0].get_ref()), number_of(items[1].get_ref())) {
                    (Some(a), Some(b)) if !a.is_nan() && !b.is_nan() && a <= b => {
                        Some((a as f32, b as f32))
                    }
                    _ => None,
                }
            }
            _ => None,
        };
        if pair.is_none() {
            self.expected(value, what, "[min, max] with min <= max");
        }
        pair
    }

    /// Reads an inline table's known keys, reporting unknown ones.
    pub(crate) fn table<'v, 'i>(
        &mut self,
        value: &'v Value<'i>,
        what: &str,
        keys: &[&str],
    ) -> Option<Entries<'v, 'i>> {
        let DeValue::Table(table) = value.get_ref() else {
            self.expected(value, what, &format!("a table {{ {} }}", keys.join(", ")));
            return None;
        };
        let entries = Entries::new(table);
        let unknown: Vec<_> = entries.unread().collect();
        for (key, _) in unknown {
            let word = key.get_ref().as_ref();
            if !keys.contains(&word) {
                let hint = hint(word, keys, "its keys are");
                self.error(
                    key.span().start,
                    format!("unknown key `{word}` in {what}{hint}"),
                );
            }
        }
        Some(entries)
    }

    pub(crate) fn crop_box(&mut self, value: &Value<'_>, what: &str) -> Option<Step> {
        let mut t = self.table(value, what, &["min_m", "max_m", "keep"])?;
        let corner = |this: &mut Self, t: &mut Entries<'_, '_>, key: &str| -> Option<[f32; 3]> {
            let Some((_, v)) = t.take(key) else {
                this.error(
                    value.span().start,
                    format!("{what} needs `{key}` = [x, y, z]"),
                );
                return None;
            };
            let xyz = match v.get_ref() {
                DeValue::Array(items) if items.len() == 3 => {
                    let n: Vec<_> = items
                        .iter()
                        .filter_map(|i| number_of(i.get_ref()))
                        .filter(|x| x.is_finite())
                        .collect();
                    (n.len() == 3).then(|| [n[0] as f32, n[1] as f32, n[2] as f32])
                }
                _ => None,
            };
            if xyz.is_none() {
                this.expected(v, &format!("`{key}` of {what}"), "[x, y, z] in metres");
            }
            xyz
        };
        let min_m = corner(self, &mut t, "min_m");
        let max_m = corner(self, &mut t, "max_m");
        let keep_inside = match t.take("keep") {
            None => Some(false),
            Some((_, v)) => match v.get_ref() {
                DeValue::String(s) if s.as_ref() == "inside" => Some(true),
                DeValue::String(s) if s.as_ref() == "outside" => Some(false),
                _ => {
                    self.expected(v, &format!("`keep` of {what}"), "\"inside\" or \"outside\"");
                    None
                }
            },
        };
        Some(Step::CropBox {
            min_m: min_m?,
            max_m: max_m?,
            keep_inside: keep_inside?,
        })
    }

    pub(crate) fn random(&mut self, value: &Value<'_>, what: &str) -> Option<Step> {
        let mut t = self.table(value, what, &["keep_fraction", "seed"])?;
        let keep_fraction = match t.take("keep_fraction") {
            Some((_, v)) => self.number(
                v,
                &format!("`keep_fraction` of {what}"),
                "a fraction from 0 to 1",
                |f| (0.0..=1.0).contains(&f),
            )? as f32,
            None => {
                self.error(value.span().start, format!("{what} needs `keep_fraction`"));
                return None;
            }
        };
        let seed = match t.take("seed") {
            Some((_, v)) => {
                self.integer(v, &format!("`seed` of {what}"), 0..=TOML_INT_MAX, "")? as u64
            }
            None => 0,
        };
        Some(Step::Random {
            keep_fraction,
            seed,
        })
    }

    pub(crate) fn statistical(&mut self, value: &Value<'_>, what: &str) -> Option<Step> {
        let mut t = self.table(value, what, &["k", "std_ratio"])?;
        let mut k = lidarflow_filter::DEFAULT_STATISTICAL_K;
        let mut std_ratio = lidarflow_filter::DEFAULT_STD_RATIO;
        if let Some((_, v)) = t.take("k") {
            k = self.integer(v, &format!("`k` of {what}"), 2..=10_000, "neighbours")? as usize;
        }
        if let Some((_, v)) = t.take("std_ratio") {
            std_ratio = self.number(
                v,
                &format!("`std_ratio` of {what}"),
                "a positive number",
                |r| r > 0.0,
            )? as f32;
        }
        Some(Step::Statistical { k, std_ratio })
    }

    pub(crate) fn radius(&mut self, value: &Value<'_>, what: &str) -> Option<Step> {
        let mut t = self.table(value, what, &["radius_m", "min_neighbors"])?;
        let mut radius_m = lidarflow_filter::DEFAULT_RADIUS_M;
        let mut min_neighbors = lidarflow_filter::DEFAULT_MIN_NEIGHBORS;
        if let Some((_, v)) = t.take("radius_m") {
            radius_m = self.number(
                v,
                &format!("`radius_m` of {what}"),
                "a radius in metres above 0",
                |r| r > 0.0,
            )? as f32;
        }
        if let Some((_, v)) = t.take("min_neighbors") {
            min_neighbors = self.integer(
                v,
                &format!("`min_neighbors` of {what}"),
                1..=100_000,
                "points",
            )? as usize;
        }
        Some(Step::Radius {
            radius_m,
            min_neighbors,
        })
    }
}

/// `key = value` pairs of a filter node for `lidarflow check`.
fn describe(p: &FilterParams) -> Vec<(&'static str, String)> {
    if p.steps.is_empty() {
        return vec![("steps", "none (frames pass unchanged)".to_string())];
    }
    let steps: Vec<String> = p.steps.iter().map(|s| format!("{s:?}")).collect();
    vec![("steps", steps.join(" -> "))]
}

/// The `filter` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "filter",
    keys: || FILTER_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).filter(t.entries, &t.at())))
}

impl KindParams for FilterParams {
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
