//! `kind = "cluster"`: the clustering method, the box fit, the object merge.

use std::sync::Arc;

use lidarflow_cluster::{
    BoxFit, DbscanParams, EuclideanParams, ObjectMergeParams, RingBridgingParams,
};

use lidarflow_graph::read::{Checker, DataKind, Entries, KindDef, KindParams, NodeTable};
use toml::de::DeValue;

use crate::read::Reader;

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

/// Every key a `cluster` node may have besides the common ones.
pub const CLUSTER_KEYS: &[&str] = &[
    "method",
    "tolerance_m",
    "min_cluster_points",
    "max_cluster_points",
    "eps_m",
    "min_points",
    "ring_spacing_deg",
    "ring_gaps",
    "object_merge",
    "merge_max_gap_m",
    "merge_min_part_width_m",
    "merge_min_overlap",
    "merge_max_length_m",
    "merge_max_width_m",
    "merge_max_height_m",
    "merge_min_range_m",
    "box_fit",
    "max_clusters",
];

/// The object-merge keys of a `bridging` cluster node: the eight of [`CLUSTER_KEYS`]
/// from `object_merge` on (one list, so the two cannot drift apart; a test checks the
/// slice holds exactly the merge keys).
const MERGE_KEYS: &[&str] = CLUSTER_KEYS.split_at(8).1.split_at(8).0;

impl Reader<'_, '_> {
    /// A cluster node's method and box settings.
    pub(crate) fn cluster(&mut self, entries: &mut Entries<'_, '_>, at: &str) -> ClusterParams {
        let method_name = self.choice(
            entries,
            "method",
            at,
            &["euclidean", "dbscan", "bridging"],
            "euclidean",
        );
        const SIZES: [&str; 3] = ["tolerance_m", "min_cluster_points", "max_cluster_points"];
        const BRIDGING: [&str; 5] = [
            "tolerance_m",
            "min_cluster_points",
            "max_cluster_points",
            "ring_spacing_deg",
            "ring_gaps",
        ];
        let bridging_keys: Vec<&str> = BRIDGING.iter().chain(MERGE_KEYS).copied().collect();
        let not_dbscan: Vec<&str> = bridging_keys.clone();
        let not_euclidean: Vec<&str> = ["eps_m", "min_points", "ring_spacing_deg", "ring_gaps"]
            .iter()
            .chain(MERGE_KEYS)
            .copied()
            .collect();
        let (own, others): (&[&str], &[&str]) = match method_name.as_str() {
            "dbscan" => (&["eps_m", "min_points"], &not_dbscan),
            "bridging" => (&bridging_keys, &["eps_m", "min_points"]),
            _ => (&SIZES, &not_euclidean),
        };
        self.foreign_keys(entries, others, &format!("method {method_name}"), at);
        let mut start = None;
        // tolerance, min points, max points, ring spacing (rad), ring gaps
        let mut p = EuclideanParams::default();
        let mut bridging = RingBridgingParams::default();
        let mut eps = DbscanParams::default();
        let mut merge = ObjectMergeParams::default();
        let mut merge_on = false;
        let mut merge_key_at = None;
        for key in own {
            let Some((_, v)) = entries.take(key) else {
                continue;
            };
            start.get_or_insert(v.span().start);
            if key.starts_with("merge_") {
                merge_key_at.get_or_insert(v.span().start);
            }
            let what = format!("`{key}` {at}");
            let count = |this: &mut Self| {
                this.integer(v, &what, 1..=i128::from(u32::MAX), "points")
                    .map(|n| n as u32)
            };
            match *key {
                "eps_m" => self.set_f32(v, &what, &mut eps.eps_m),
                "min_points" => {
                    if let Some(n) = count(self) {
                        eps.min_points = n;
                    }
                }
                "tolerance_m" => self.set_f32(v, &what, &mut p.tolerance_m),
                "min_cluster_points" => {
                    if let Some(n) = count(self) {
                        p.min_points = n;
                    }
                }
                "max_cluster_points" => {
                    if let Some(n) = count(self) {
                        p.max_points = n;
                    }
                }
                "ring_spacing_deg" => {
                    let mut deg = bridging.ring_spacing_rad.to_degrees();
                    self.set_f32(v, &what, &mut deg);
                    bridging.ring_spacing_rad = deg.to_radians();
                }
                "object_merge" => match v.get_ref() {
                    DeValue::Boolean(on) => merge_on = *on,
                    _ => self.expected(v, &what, "true or false"),
                },
                "merge_max_gap_m" => self.set_f32(v, &what, &mut merge.max_gap_m),
                "merge_min_part_width_m" => self.set_f32(v, &what, &mut merge.min_part_width_m),
                "merge_min_overlap" => self.set_f32(v, &what, &mut merge.min_overlap),
                "merge_max_length_m" => self.set_f32(v, &what, &mut merge.max_length_m),
                "merge_max_width_m" => self.set_f32(v, &what, &mut merge.max_width_m),
                "merge_max_height_m" => self.set_f32(v, &what, &mut merge.max_height_m),
                "merge_min_range_m" => self.set_f32(v, &what, &mut merge.min_range_m),
                _ => self.set_f32(v, &what, &mut bridging.ring_gaps),
            }
        }
        let method = match method_name.as_str() {
            "dbscan" => lidarflow_cluster::Method::Dbscan(eps),
            "bridging" => lidarflow_cluster::Method::RingBridging(RingBridgingParams {
                tolerance_m: p.tolerance_m,
                min_points: p.min_points,
                max_points: p.max_points,
                object_merge: merge_on.then_some(merge),
                ..bridging
            }),
            _ => lidarflow_cluster::Method::Euclidean(p),
        };
        if let (false, Some(at_value)) = (merge_on, merge_key_at) {
            self.error(
                at_value,
                format!("{at}: merge_* keys take effect only with `object_merge = true`"),
            );
        }
        if let (Err(e), Some(at_value)) = (lidarflow_cluster::validate(&method), start) {
            self.error(at_value, format!("{at}: {e}"));
        }
        let box_fit = match self
            .choice(entries, "box_fit", at, &["l-shape", "pca"], "l-shape")
            .as_str()
        {
            "pca" => BoxFit::Pca,
            _ => BoxFit::LShape,
        };
        let mut max_clusters = DEFAULT_MAX_CLUSTERS;
        if let Some((_, v)) = entries.take("max_clusters") {
            if let Some(n) = self.integer(
                v,
                &format!("`max_clusters` {at}"),
                1..=65_535,
                "boxes per frame",
            ) {
                max_clusters = n as usize;
            }
        }
        ClusterParams {
            method,
            box_fit,
            max_clusters,
        }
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

/// The `cluster` kind, for the registry.
pub const KIND: KindDef = KindDef {
    name: "cluster",
    keys: || CLUSTER_KEYS.to_vec(),
    read,
};

fn read(c: &mut Checker<'_>, t: &mut NodeTable<'_, '_, '_>) -> Option<Arc<dyn KindParams>> {
    Some(Arc::new(Reader(c).cluster(t.entries, &t.at())))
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
        let all: Vec<&str> = CLUSTER_KEYS.iter().copied().filter(is_merge).collect();
        assert_eq!(all, MERGE_KEYS);
    }
}
