//! `kind = "filter"`: its steps (crops, voxel grid, downsampling, outlier removal), in
//! the file's order.

use lidarflow_filter::Step;
use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams, TOML_INT_MAX};
use serde::Deserialize;
use toml::de::DeValue;

/// Parameters of a `filter` node: its steps, in the order the file lists them.
#[derive(Debug, Clone, PartialEq)]
pub struct FilterParams {
    /// The steps, applied in order.
    pub steps: Vec<Step>,
}

/// Smallest `voxel_m`: a millimetre, finer than any LiDAR's range precision (VLP-16
/// ±3 cm); finer still only costs memory, and 1e-300 once became an f32 leaf of 0.
pub const MIN_VOXEL_M: f64 = 0.001;

/// Largest `voxel_m`: a kilometre, beyond any sensor's range (one voxel per frame).
pub const MAX_VOXEL_M: f64 = 1000.0;

/// A `filter` node's table as the file writes it: each key present is a step.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct FilterTable {
    remove_invalid: Option<bool>,
    crop_range_m: Option<Vec<f64>>,
    crop_box: Option<CropBoxTable>,
    crop_height_m: Option<Vec<f64>>,
    voxel_m: Option<f64>,
    every_k: Option<u64>,
    random: Option<RandomTable>,
    statistical: Option<StatisticalTable>,
    radius: Option<RadiusTable>,
}

/// `crop_box = { min_m = [x, y, z], max_m = [x, y, z], keep = "inside" }`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct CropBoxTable {
    min_m: Option<Vec<f64>>,
    max_m: Option<Vec<f64>>,
    keep: Option<String>,
}

/// `random = { keep_fraction = 0.5, seed = 1 }`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RandomTable {
    keep_fraction: Option<f64>,
    seed: Option<u64>,
}

/// `statistical = { k = 20, std_ratio = 2 }`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct StatisticalTable {
    k: Option<u64>,
    std_ratio: Option<f64>,
}

/// `radius = { radius_m = 0.5, min_neighbors = 3 }`.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct RadiusTable {
    radius_m: Option<f64>,
    min_neighbors: Option<u64>,
}

/// The `filter` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<FilterParams>();

impl Kind for FilterParams {
    const NAME: &'static str = "filter";
    fn keys() -> Vec<&'static str> {
        fields::<FilterTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let f: FilterTable = t.read()?;
        // Each key present is a step; the file's order is the order they run in.
        let mut present: Vec<(usize, &str)> = fields::<FilterTable>()
            .into_iter()
            .filter_map(|key| t.key(key).map(|k| (k.span().start, key)))
            .collect();
        present.sort();
        let mut steps = Vec::new();
        for (_, key) in present {
            let step = match key {
                "remove_invalid" => {
                    let fine = t.expect(key, "true", f.remove_invalid.is_some());
                    (fine && f.remove_invalid == Some(true)).then_some(Step::RemoveInvalid)
                }
                "crop_range_m" => pair(t, key, f.crop_range_m.as_deref())
                    .map(|(min_m, max_m)| Step::CropRange { min_m, max_m }),
                "crop_height_m" => pair(t, key, f.crop_height_m.as_deref())
                    .map(|(min_z_m, max_z_m)| Step::CropHeight { min_z_m, max_z_m }),
                "voxel_m" => {
                    let expect =
                        format!("a voxel edge in metres from {MIN_VOXEL_M} to {MAX_VOXEL_M}");
                    let ok = |m| (MIN_VOXEL_M..=MAX_VOXEL_M).contains(&m);
                    (t.number(key, f.voxel_m, &expect, ok))
                        .then_some(f.voxel_m)
                        .flatten()
                        .map(|m| Step::Voxel { leaf_m: m as f32 })
                }
                "every_k" => (t.integer(key, f.every_k, 1..=TOML_INT_MAX, "keep one point in k"))
                    .then_some(f.every_k)
                    .flatten()
                    .map(|k| Step::EveryK { k: k as usize }),
                "crop_box" => crop_box(t, f.crop_box.as_ref()),
                "random" => random(t, f.random.as_ref()),
                "statistical" => statistical(t, f.statistical.as_ref()),
                "radius" => radius(t, f.radius.as_ref()),
                _ => None,
            };
            if let Some(step) = step {
                match lidarflow_filter::validate(&[step]) {
                    Ok(()) => steps.push(step),
                    Err(e) => {
                        // The filter names its own fields; say what the user wrote too.
                        let what = t.what(key);
                        let found = t.found(key);
                        t.error_at(key, format!("{what} is invalid, found {found}: {e}"));
                    }
                }
            }
        }
        Some(FilterParams { steps })
    }
}

/// `[min, max]` of two numbers at `key` (`inf` allowed as a bound).
fn pair(t: &mut Check<'_, '_, '_, '_>, key: &str, value: Option<&[f64]>) -> Option<(f32, f32)> {
    let pair = match value {
        Some(&[a, b]) if !a.is_nan() && !b.is_nan() && a <= b => Some((a as f32, b as f32)),
        _ => None,
    };
    t.expect(key, "[min, max] with min <= max", pair.is_some())
        .then_some(pair)
        .flatten()
}

/// True when `key` is an inline table with the keys of `T` (reported if it is not).
fn is_table<T: serde::de::DeserializeOwned>(t: &mut Check<'_, '_, '_, '_>, key: &str) -> bool {
    let keys = fields::<T>().join(", ");
    let table = matches!(t.value(key).map(|v| v.get_ref()), Some(DeValue::Table(_)));
    t.expect(key, &format!("a table {{ {keys} }}"), table) && table
}

fn crop_box(t: &mut Check<'_, '_, '_, '_>, b: Option<&CropBoxTable>) -> Option<Step> {
    if !is_table::<CropBoxTable>(t, "crop_box") {
        return None;
    }
    let what = t.what("crop_box");
    let corner = |t: &mut Check<'_, '_, '_, '_>, key: &str, value: Option<&Vec<f64>>| {
        let path = format!("crop_box.{key}");
        if !t.has(&path) {
            t.error_at("crop_box", format!("{what} needs `{key}` = [x, y, z]"));
            return None;
        }
        let xyz = match value.map(Vec::as_slice) {
            Some(&[x, y, z]) if x.is_finite() && y.is_finite() && z.is_finite() => {
                Some([x as f32, y as f32, z as f32])
            }
            _ => None,
        };
        t.expect(&path, "[x, y, z] in metres", xyz.is_some())
            .then_some(xyz)
            .flatten()
    };
    let min_m = corner(t, "min_m", b.and_then(|b| b.min_m.as_ref()));
    let max_m = corner(t, "max_m", b.and_then(|b| b.max_m.as_ref()));
    let keep = b.and_then(|b| b.keep.as_deref());
    let keep_inside = match keep {
        None if !t.has("crop_box.keep") => Some(false),
        Some("inside") => Some(true),
        Some("outside") => Some(false),
        _ => None,
    };
    if !t.expect(
        "crop_box.keep",
        "\"inside\" or \"outside\"",
        keep_inside.is_some(),
    ) {
        return None;
    }
    Some(Step::CropBox {
        min_m: min_m?,
        max_m: max_m?,
        keep_inside: keep_inside?,
    })
}

fn random(t: &mut Check<'_, '_, '_, '_>, r: Option<&RandomTable>) -> Option<Step> {
    if !is_table::<RandomTable>(t, "random") {
        return None;
    }
    let keep_fraction = r.and_then(|r| r.keep_fraction);
    if !t.has("random.keep_fraction") {
        let what = t.what("random");
        t.error_at("random", format!("{what} needs `keep_fraction`"));
        return None;
    }
    let fraction_ok = t.number(
        "random.keep_fraction",
        keep_fraction,
        "a fraction from 0 to 1",
        |f| (0.0..=1.0).contains(&f),
    );
    let seed = r.and_then(|r| r.seed);
    let seed_ok = t.integer("random.seed", seed, 0..=TOML_INT_MAX, "");
    (fraction_ok && seed_ok).then_some(Step::Random {
        keep_fraction: keep_fraction? as f32,
        seed: seed.unwrap_or(0),
    })
}

fn statistical(t: &mut Check<'_, '_, '_, '_>, s: Option<&StatisticalTable>) -> Option<Step> {
    if !is_table::<StatisticalTable>(t, "statistical") {
        return None;
    }
    let k = s.and_then(|s| s.k);
    let std_ratio = s.and_then(|s| s.std_ratio);
    let k_ok = t.integer("statistical.k", k, 2..=10_000, "neighbours");
    let ratio_ok = t.number(
        "statistical.std_ratio",
        std_ratio,
        "a positive number",
        |r| r > 0.0,
    );
    (k_ok && ratio_ok).then(|| Step::Statistical {
        k: k.map_or(lidarflow_filter::DEFAULT_STATISTICAL_K, |k| k as usize),
        std_ratio: std_ratio.map_or(lidarflow_filter::DEFAULT_STD_RATIO, |r| r as f32),
    })
}

fn radius(t: &mut Check<'_, '_, '_, '_>, r: Option<&RadiusTable>) -> Option<Step> {
    if !is_table::<RadiusTable>(t, "radius") {
        return None;
    }
    let radius_m = r.and_then(|r| r.radius_m);
    let min_neighbors = r.and_then(|r| r.min_neighbors);
    let radius_ok = t.number(
        "radius.radius_m",
        radius_m,
        "a radius in metres above 0",
        |r| r > 0.0,
    );
    let neighbors_ok = t.integer("radius.min_neighbors", min_neighbors, 1..=100_000, "points");
    (radius_ok && neighbors_ok).then(|| Step::Radius {
        radius_m: radius_m.map_or(lidarflow_filter::DEFAULT_RADIUS_M, |r| r as f32),
        min_neighbors: min_neighbors
            .map_or(lidarflow_filter::DEFAULT_MIN_NEIGHBORS, |n| n as usize),
    })
}

/// `key = value` pairs of a filter node for `lidarflow check`.
fn describe(p: &FilterParams) -> Vec<(&'static str, String)> {
    if p.steps.is_empty() {
        return vec![("steps", "none (frames pass unchanged)".to_string())];
    }
    let steps: Vec<String> = p.steps.iter().map(|s| format!("{s:?}")).collect();
    vec![("steps", steps.join(" -> "))]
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
