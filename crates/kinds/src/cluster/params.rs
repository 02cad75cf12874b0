//! `kind = "cluster"`: the clustering method, the box fit, the object merge.

use lidarflow_cluster::{
    BoxFit, DbscanParams, EuclideanParams, ObjectMergeParams, RingBridgingParams,
    RingNeighbourParams, WallSplitParams,
};

use lidarflow_graph::read::{fields, Check, DataKind, Kind, KindDef, KindParams};
use serde::Deserialize;

use crate::read::set_f32;

/// Parameters of a `cluster` node.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterParams {
    /// The method and its parameters.
    pub method: lidarflow_cluster::Method,
    /// How each cluster's oriented box is fitted.
    pub box_fit: BoxFit,
    /// Boxes one frame may carry (the box topic's size); the largest clusters are kept.
    pub max_clusters: usize,
}

/// Default `max_clusters`: a street scan clustered at 0.5 m yields up to ~300 clusters
/// (cars, poles, trees, and many facade fragments); 512 keeps them all at 36 kB per
/// box frame.
pub const DEFAULT_MAX_CLUSTERS: usize = 512;

/// A `cluster` node's table as the file writes it: the method, the keys of every method,
/// the box settings.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ClusterTable {
    method: Option<String>,
    tolerance_m: Option<f32>,
    min_cluster_points: Option<u64>,
    max_cluster_points: Option<u64>,
    eps_m: Option<f32>,
    min_points: Option<u64>,
    ring_spacing_deg: Option<f32>,
    ring_gaps: Option<f32>,
    ring_neighbours: Option<bool>,
    ring_max_step_deg: Option<f32>,
    wall_split: Option<bool>,
    object_merge: Option<bool>,
    merge_max_gap_m: Option<f32>,
    merge_min_part_width_m: Option<f32>,
    merge_min_overlap: Option<f32>,
    merge_max_length_m: Option<f32>,
    merge_max_width_m: Option<f32>,
    merge_max_height_m: Option<f32>,
    merge_min_range_m: Option<f32>,
    box_fit: Option<String>,
    max_clusters: Option<u64>,
}

/// The object-merge keys of a `bridging` cluster node.
const MERGE_KEYS: &[&str] = &[
    "object_merge",
    "merge_max_gap_m",
    "merge_min_part_width_m",
    "merge_min_overlap",
    "merge_max_length_m",
    "merge_max_width_m",
    "merge_max_height_m",
    "merge_min_range_m",
];

/// The euclidean method's keys (the bridging method's first three).
const SIZE_KEYS: &[&str] = &["tolerance_m", "min_cluster_points", "max_cluster_points"];

/// The bridging method's keys besides the merge keys.
const BRIDGING_KEYS: &[&str] = &[
    "tolerance_m",
    "min_cluster_points",
    "max_cluster_points",
    "ring_spacing_deg",
    "ring_gaps",
    "ring_neighbours",
    "ring_max_step_deg",
    "wall_split",
];

/// The dbscan method's keys.
const DBSCAN_KEYS: &[&str] = &["eps_m", "min_points"];

/// The `cluster` kind, for the registry.
pub const KIND: KindDef = KindDef::of::<ClusterParams>();

impl Kind for ClusterParams {
    const NAME: &'static str = "cluster";
    fn keys() -> Vec<&'static str> {
        fields::<ClusterTable>()
    }
    fn read(t: &mut Check<'_, '_, '_, '_>) -> Option<Self> {
        let c: ClusterTable = t.read()?;
        t.choice(
            "method",
            c.method.as_deref(),
            &["euclidean", "dbscan", "bridging"],
        );
        // An unknown method (reported) reads as the default one.
        let method_name = ["dbscan", "bridging"]
            .into_iter()
            .find(|m| c.method.as_deref() == Some(*m))
            .unwrap_or("euclidean");
        let bridging_keys: Vec<&str> = BRIDGING_KEYS.iter().chain(MERGE_KEYS).copied().collect();
        let not_euclidean: Vec<&str> = DBSCAN_KEYS
            .iter()
            .chain(&BRIDGING_KEYS[SIZE_KEYS.len()..])
            .chain(MERGE_KEYS)
            .copied()
            .collect();
        let (own, others): (&[&str], &[&str]) = match method_name {
            "dbscan" => (DBSCAN_KEYS, &bridging_keys),
            "bridging" => (&bridging_keys, DBSCAN_KEYS),
            _ => (SIZE_KEYS, &not_euclidean),
        };
        t.foreign(others, &format!("method {method_name}"));
        let is_own = |key: &str| own.contains(&key);
        let f32_key =
            |t: &mut Check<'_, '_, '_, '_>, key: &str, value: Option<f32>, slot: &mut f32| {
                if is_own(key) {
                    set_f32(t, key, value, slot);
                }
            };
        let count =
            |t: &mut Check<'_, '_, '_, '_>, key: &str, value: Option<u64>, slot: &mut u32| {
                if is_own(key) && t.integer(key, value, 1..=i128::from(u32::MAX), "points") {
                    if let Some(n) = value {
                        *slot = n as u32;
                    }
                }
            };
        let mut p = EuclideanParams::default();
        let mut bridging = RingBridgingParams::default();
        let mut eps = DbscanParams::default();
        let mut merge = ObjectMergeParams::default();
        f32_key(t, "tolerance_m", c.tolerance_m, &mut p.tolerance_m);
        count(
            t,
            "min_cluster_points",
            c.min_cluster_points,
            &mut p.min_points,
        );
        count(
            t,
            "max_cluster_points",
            c.max_cluster_points,
            &mut p.max_points,
        );
        f32_key(t, "eps_m", c.eps_m, &mut eps.eps_m);
        count(t, "min_points", c.min_points, &mut eps.min_points);
        let mut deg = bridging.ring_spacing_rad.to_degrees();
        f32_key(t, "ring_spacing_deg", c.ring_spacing_deg, &mut deg);
        bridging.ring_spacing_rad = deg.to_radians();
        f32_key(t, "ring_gaps", c.ring_gaps, &mut bridging.ring_gaps);
        let mut neighbours = RingNeighbourParams::default();
        let mut neighbours_on = false;
        if is_own("ring_neighbours") && t.expect("ring_neighbours", "true or false", true) {
            neighbours_on = c.ring_neighbours.unwrap_or(false);
        }
        let mut step_deg = neighbours.max_step_rad.to_degrees();
        f32_key(t, "ring_max_step_deg", c.ring_max_step_deg, &mut step_deg);
        if c.ring_max_step_deg.is_some() {
            // Unwritten, the default stays exact (degrees and back would round it).
            neighbours.max_step_rad = step_deg.to_radians();
        }
        let mut split_on = false;
        if is_own("wall_split") && t.expect("wall_split", "true or false", true) {
            split_on = c.wall_split.unwrap_or(false);
        }
        let mut merge_on = false;
        if is_own("object_merge") && t.expect("object_merge", "true or false", true) {
            merge_on = c.object_merge.unwrap_or(false);
        }
        f32_key(
            t,
            "merge_max_gap_m",
            c.merge_max_gap_m,
            &mut merge.max_gap_m,
        );
        f32_key(
            t,
            "merge_min_part_width_m",
            c.merge_min_part_width_m,
            &mut merge.min_part_width_m,
        );
        f32_key(
            t,
            "merge_min_overlap",
            c.merge_min_overlap,
            &mut merge.min_overlap,
        );
        f32_key(
            t,
            "merge_max_length_m",
            c.merge_max_length_m,
            &mut merge.max_length_m,
        );
        f32_key(
            t,
            "merge_max_width_m",
            c.merge_max_width_m,
            &mut merge.max_width_m,
        );
        f32_key(
            t,
            "merge_max_height_m",
            c.merge_max_height_m,
            &mut merge.max_height_m,
        );
        f32_key(
            t,
            "merge_min_range_m",
            c.merge_min_range_m,
            &mut merge.min_range_m,
        );
        let method = match method_name {
            "dbscan" => lidarflow_cluster::Method::Dbscan(eps),
            "bridging" => lidarflow_cluster::Method::RingBridging(RingBridgingParams {
                tolerance_m: p.tolerance_m,
                min_points: p.min_points,
                max_points: p.max_points,
                ring_neighbours: neighbours_on.then_some(neighbours),
                wall_split: split_on.then_some(WallSplitParams {
                    min_part_points: p.min_points.max(1),
                    ..WallSplitParams::default()
                }),
                object_merge: merge_on.then_some(merge),
                ..bridging
            }),
            _ => lidarflow_cluster::Method::Euclidean(p),
        };
        // Problems of several keys together are said at the first of them written.
        let first_of = |t: &Check<'_, '_, '_, '_>, keys: &[&str]| {
            keys.iter()
                .find_map(|key| t.value(key))
                .map(|v| v.span().start)
        };
        let merge_keys: Vec<&str> = own
            .iter()
            .copied()
            .filter(|k| k.starts_with("merge_"))
            .collect();
        if let (false, Some(first)) = (merge_on, first_of(t, &merge_keys)) {
            let at = t.at();
            t.error(
                first,
                format!("{at}: merge_* keys take effect only with `object_merge = true`"),
            );
        }
        if let (false, Some(first)) = (
            neighbours_on,
            first_of(t, &["ring_max_step_deg"]).filter(|_| is_own("ring_max_step_deg")),
        ) {
            let at = t.at();
            t.error(
                first,
                format!("{at}: ring_max_step_deg takes effect only with `ring_neighbours = true`"),
            );
        }
        if let (Err(e), Some(first)) = (lidarflow_cluster::validate(&method), first_of(t, own)) {
            let at = t.at();
            t.error(first, format!("{at}: {e}"));
        }
        t.choice("box_fit", c.box_fit.as_deref(), &["l-shape", "pca"]);
        let box_fit = match c.box_fit.as_deref() {
            Some("pca") => BoxFit::Pca,
            _ => BoxFit::LShape,
        };
        let mut max_clusters = DEFAULT_MAX_CLUSTERS;
        if t.integer(
            "max_clusters",
            c.max_clusters,
            1..=65_535,
            "boxes per frame",
        ) {
            max_clusters = c.max_clusters.map_or(max_clusters, |n| n as usize);
        }
        Some(ClusterParams {
            method,
            box_fit,
            max_clusters,
        })
    }
}

/// `key = value` pairs of a cluster node for `lidarflow check`.
fn describe(p: &ClusterParams) -> Vec<(&'static str, String)> {
    vec![
        ("method", format!("{:?}", p.method)),
        ("box_fit", format!("{:?}", p.box_fit)),
        ("max_clusters", p.max_clusters.to_string()),
    ]
}

impl KindParams for ClusterParams {
    fn consumes(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn produces(&self) -> Option<DataKind> {
        Some(DataKind::Points)
    }
    fn max_boxes(&self) -> Option<usize> {
        Some(self.max_clusters)
    }
    fn describe(&self) -> Vec<(&'static str, String)> {
        describe(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_keys_are_exactly_the_merge_entries_of_the_cluster_keys() {
        let is_merge = |k: &&str| *k == "object_merge" || k.starts_with("merge_");
        assert_eq!(MERGE_KEYS.len(), 8);
        assert!(MERGE_KEYS.iter().all(is_merge), "{MERGE_KEYS:?}");
        let all: Vec<&str> = fields::<ClusterTable>()
            .into_iter()
            .filter(is_merge)
            .collect();
        assert_eq!(all, MERGE_KEYS);
    }
}
