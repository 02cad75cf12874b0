//! Object recall and precision of clusters against the simulator's cars and pedestrians.
//!
//! Objects: the true cars and pedestrians of a frame whose visible-point centroid lies
//! within [`Matching::max_range_m`] (x, y) of the sensor. An object is **found** when a
//! cluster's centroid lies within [`Matching::match_m`], in x and y, of the centroid of
//! its visible points (one cluster per object, nearest pairs first). Precision per
//! class: of the clusters within range whose points are mostly that class, the fraction
//! matched to an object of that class.

use std::collections::{HashMap, HashSet};

use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_sim::Class;

use crate::Frame;

/// How clusters are matched to objects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Matching {
    /// Objects and clusters farther than this (x, y from the sensor) are not scored, m.
    pub max_range_m: f64,
    /// A cluster centroid this close (x, y) to an object's centroid finds it, m.
    pub match_m: f64,
    /// Print one line per missed object (with at least `min_points` visible points) to
    /// stderr: its range, points, how many are ground-labelled, and the clusters its
    /// points are in.
    pub explain_misses: bool,
}

impl Default for Matching {
    /// `bench/cluster`'s: objects within 30 m, found within 0.5 m.
    fn default() -> Self {
        Self {
            max_range_m: 30.0,
            match_m: 0.5,
            explain_misses: false,
        }
    }
}

/// Recall / precision counts of one class.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ClassScore {
    /// Objects within range with at least one visible point.
    pub objects: u64,
    /// Of those, found.
    pub found: u64,
    /// Objects within range with at least `min_points` visible points.
    pub objects_dense: u64,
    /// Of those, found.
    pub found_dense: u64,
    /// Clusters within range whose points are mostly this class.
    pub clusters: u64,
    /// Of those, matched to an object of this class.
    pub clusters_matched: u64,
    /// Why objects (>= min_points visible) were missed: most of their points in no
    /// cluster; in a cluster mostly of other objects (merged); in their own cluster
    /// whose centroid is still off (split or offset).
    pub missed_unclustered: u64,
    /// See `missed_unclustered`.
    pub missed_merged: u64,
    /// See `missed_unclustered`.
    pub missed_offset: u64,
    /// Why mostly-this-class clusters matched nothing: their object was matched by
    /// another cluster (split), or not.
    pub unmatched_split: u64,
    /// See `unmatched_split`.
    pub unmatched_other: u64,
}

impl ClassScore {
    /// Found over objects (NaN for none).
    pub fn recall(&self) -> f64 {
        ratio(self.found, self.objects)
    }
    /// Found over objects with at least `min_points` visible points.
    pub fn recall_dense(&self) -> f64 {
        ratio(self.found_dense, self.objects_dense)
    }
    /// Matched over mostly-this-class clusters.
    pub fn precision(&self) -> f64 {
        ratio(self.clusters_matched, self.clusters)
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

/// The scores of the frames added so far.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct ObjectScore {
    /// Frames scored.
    pub frames: usize,
    /// Cars (parked and driving).
    pub car: ClassScore,
    /// Pedestrians.
    pub pedestrian: ClassScore,
    /// Clusters within range, and how many are mostly ground-truth "stuff" or other
    /// things (buildings, poles, trees): real obstacles, not false positives.
    pub clusters_in_range: u64,
    /// See `clusters_in_range`.
    pub clusters_other: u64,
    /// Of `clusters_other`, those mostly of true ground (road, sidewalk, curb): no
    /// obstacle there at all, a false positive of the ground stage.
    pub clusters_ground: u64,
}

const SCORED: [Class; 2] = [Class::Car, Class::Pedestrian];

impl ObjectScore {
    /// Scores one frame's clusters: `out` is the frame's points as the clusterer wrote
    /// them (same order as `frame.points`, cluster ids set), `boxes[i]` cluster `i + 1`'s
    /// box, `min_points` the clusterer's smallest cluster.
    pub fn add_frame(
        &mut self,
        frame: &Frame,
        out: &[Point],
        boxes: &[ClusterBox],
        min_points: u32,
        matching: &Matching,
    ) {
        self.frames += 1;
        // Objects: centroid (x, y) of the visible points of each car / pedestrian.
        let mut objects: HashMap<u32, (Class, f64, f64, u64)> = HashMap::new();
        for (p, t) in frame.points.iter().zip(&frame.truth) {
            if SCORED.contains(&t.class) && t.object_id != 0 {
                let e = objects.entry(t.object_id).or_insert((t.class, 0.0, 0.0, 0));
                e.1 += f64::from(p.x);
                e.2 += f64::from(p.y);
                e.3 += 1;
            }
        }
        let objects: Vec<(u32, Class, f64, f64, u64)> = objects
            .into_iter()
            .map(|(id, (c, sx, sy, n))| (id, c, sx / n as f64, sy / n as f64, n))
            .filter(|o| o.2.hypot(o.3) <= matching.max_range_m)
            .collect();
        // Per object: its points per cluster id (0 = none); per cluster: its majority object.
        let mut spread: HashMap<u32, HashMap<u16, u64>> = HashMap::new();
        let mut members: Vec<HashMap<u32, u32>> = vec![HashMap::new(); boxes.len()];
        // Each cluster's class votes.
        let mut votes: Vec<HashMap<u8, u32>> = vec![HashMap::new(); boxes.len()];
        for (o, t) in out.iter().zip(&frame.truth) {
            if SCORED.contains(&t.class) && t.object_id != 0 {
                *spread
                    .entry(t.object_id)
                    .or_default()
                    .entry(o.cluster)
                    .or_insert(0) += 1;
            }
            if let Some(k) = usize::from(o.cluster).checked_sub(1) {
                if k < boxes.len() {
                    *members[k].entry(t.object_id).or_insert(0) += 1;
                    *votes[k].entry(t.class as u8).or_insert(0) += 1;
                }
            }
        }
        let majority_object: Vec<u32> = members
            .iter()
            .map(|m| {
                m.iter()
                    .max_by_key(|(id, n)| (**n, std::cmp::Reverse(**id)))
                    .map_or(0, |(id, _)| *id)
            })
            .collect();
        let majority: Vec<Option<Class>> = votes
            .iter()
            .map(|v| {
                v.iter()
                    .max_by_key(|(c, n)| (**n, std::cmp::Reverse(**c)))
                    .and_then(|(c, _)| Class::from_u8(*c))
            })
            .collect();
        let in_range: Vec<bool> = boxes
            .iter()
            .map(|b| {
                f64::from(b.centroid[0]).hypot(f64::from(b.centroid[1])) <= matching.max_range_m
            })
            .collect();
        // Greedy one-to-one matching, nearest pairs first.
        let mut pairs = Vec::new();
        for (oi, o) in objects.iter().enumerate() {
            for (bi, b) in boxes.iter().enumerate() {
                let d = (f64::from(b.centroid[0]) - o.2).hypot(f64::from(b.centroid[1]) - o.3);
                if d <= matching.match_m {
                    pairs.push((d, oi, bi));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut object_found = vec![false; objects.len()];
        let mut box_used: Vec<Option<Class>> = vec![None; boxes.len()];
        let mut found_ids = HashSet::new();
        for (_, oi, bi) in pairs {
            if !object_found[oi] && box_used[bi].is_none() {
                object_found[oi] = true;
                box_used[bi] = Some(objects[oi].1);
                found_ids.insert(objects[oi].0);
            }
        }
        for (oi, o) in objects.iter().enumerate() {
            let score = if o.1 == Class::Car {
                &mut self.car
            } else {
                &mut self.pedestrian
            };
            score.objects += 1;
            score.found += u64::from(object_found[oi]);
            if o.4 < u64::from(min_points) {
                continue;
            }
            score.objects_dense += 1;
            score.found_dense += u64::from(object_found[oi]);
            if object_found[oi] {
                continue;
            }
            let Some(parts) = spread.get(&o.0) else {
                continue;
            };
            // Where did most of its points go?
            let (&cluster, _) = parts
                .iter()
                .max_by_key(|(c, n)| (**n, std::cmp::Reverse(**c)))
                .unwrap_or((&0, &0));
            if matching.explain_misses {
                explain_miss(frame, out, boxes, o.0, o.2, o.3, parts);
            }
            match usize::from(cluster).checked_sub(1) {
                None => score.missed_unclustered += 1,
                Some(k) if majority_object.get(k) != Some(&o.0) => score.missed_merged += 1,
                Some(_) => score.missed_offset += 1,
            }
        }
        for bi in 0..boxes.len() {
            if !in_range[bi] {
                continue;
            }
            self.clusters_in_range += 1;
            let score = match majority[bi] {
                Some(Class::Car) => &mut self.car,
                Some(Class::Pedestrian) => &mut self.pedestrian,
                other => {
                    self.clusters_other += 1;
                    self.clusters_ground += u64::from(other.is_some_and(Class::is_ground));
                    continue;
                }
            };
            score.clusters += 1;
            if box_used[bi] == majority[bi] {
                score.clusters_matched += 1;
            } else if found_ids.contains(&majority_object[bi]) {
                score.unmatched_split += 1;
            } else {
                score.unmatched_other += 1;
            }
        }
    }
}

/// One line on stderr about a missed object (see [`Matching::explain_misses`]).
fn explain_miss(
    frame: &Frame,
    out: &[Point],
    boxes: &[ClusterBox],
    id: u32,
    cx: f64,
    cy: f64,
    spread: &HashMap<u16, u64>,
) {
    let mut class = None;
    let (mut n, mut ground, mut z) = (0, 0, (f32::INFINITY, f32::NEG_INFINITY));
    for (p, t) in frame.points.iter().zip(&frame.truth) {
        if t.object_id == id {
            class = Some(t.class);
            n += 1;
            ground += usize::from(p.label == label::GROUND);
            z = (z.0.min(p.z), z.1.max(p.z));
        }
    }
    let mut parts: Vec<(u16, u64)> = spread.iter().map(|(&c, &k)| (c, k)).collect();
    parts.sort_by_key(|&(c, k)| (std::cmp::Reverse(k), c));
    let text: Vec<String> = parts
        .iter()
        .map(|&(c, k)| {
            let Some(b) = usize::from(c).checked_sub(1).and_then(|i| boxes.get(i)) else {
                return format!("none:{k}");
            };
            let size = out.iter().filter(|p| p.cluster == c).count();
            let d = (f64::from(b.centroid[0]) - cx).hypot(f64::from(b.centroid[1]) - cy);
            format!(
                "#{c}:{k}/{size} at {:.2} m, box {:.1}x{:.1}x{:.1} z {:.2}..{:.2}",
                d,
                b.obb_size[0],
                b.obb_size[1],
                b.obb_size[2],
                b.centroid[2] - 0.5 * b.obb_size[2],
                b.centroid[2] + 0.5 * b.obb_size[2]
            )
        })
        .collect();
    eprintln!(
        "miss {:?} id {id} range {:.1} bearing {:.0} deg: {n} pts ({ground} ground) z {:.2}..{:.2}; {}",
        class,
        cx.hypot(cy),
        cy.atan2(cx).to_degrees(),
        z.0,
        z.1,
        text.join("; ")
    );
}
