//! People in front of walls ([`crate::WallSplitParams`]): a pedestrian standing within
//! the tolerance of a facade (or a tree) is one component with it, and is lost in a
//! cluster tens of metres long. Seen from the sensor, the wall goes on above the
//! person's head at the same bearings, farther away; the person's points are the low
//! ones clearly nearer than that. So, per tall cluster and per bearing bin, the wall's
//! range is the nearest of its points above person height; the low points at least
//! `min_depth_m` nearer stand in front. They are grouped by ring bridging's relation
//! among themselves, and a group no wider than a person splits off as a cluster of
//! its own. A hedge or a shop front in front of the facade is wider and stays.
//!
//! Two guards keep walls and trees whole. The wall's range is the *nearest* point
//! above person height, not the farthest (with the farthest, a trunk stood "in front
//! of" its crown and a facade "in front of" its recessed windows: 32 % more clusters
//! of other things on the benchmark's street). And the wall must show beside the
//! part, as the face below a recessed window does not (it goes on at its own range):
//! the cluster has low points in the bins next to the part, and none of them is
//! nearer than the part's nearest point plus `min_depth_m`.
//!
//! The pass costs one sweep over the clustered points, a radix sort of the tall
//! clusters' points by (cluster, bearing bin), and a grouping of the few points in
//! front of a wall, each against those of the next few bins. Bins do not wrap at the
//! bearing seam (straight behind the sensor, −x): a person straddling it comes out as
//! two parts.

use lidarflow_cloud::sort::radix_sort_by_key;

use crate::cells::CellGrid;
use crate::partition::{find, relabel, union};
use crate::WallSplitParams;

/// Largest group of in-front points of one cluster that is grouped; a bigger one (a
/// row of hedges before a long facade) is left as it is.
const MAX_FRONT_POINTS: usize = 4096;

/// Reusable buffers of the split.
#[derive(Debug, Default, Clone)]
pub(crate) struct SplitBuffers {
    /// Per label: lowest and highest z.
    z_lo: Vec<f32>,
    z_hi: Vec<f32>,
    /// The tall clusters' stored points and their (label, bearing bin) keys, sorted.
    order: Vec<u32>,
    key: Vec<u64>,
    sort_scratch: (Vec<u32>, Vec<u64>),
    /// Stored points in front of their cluster's wall and their bearing bins, by
    /// label and bin.
    front: Vec<(u32, u32)>,
    /// Bearing bins in a turn, and the bits of a bin in `key` (below the label's).
    bins: u32,
    bin_bits: u32,
    /// Union-find over positions in `front` (one label's group at a time).
    parent: Vec<u32>,
    /// Per position in the group (at part roots): the part, and its new label (0: it
    /// stays with the wall).
    part: Vec<Part>,
    new_label: Vec<u32>,
    /// New label of each label after renumbering; first point seen per label.
    renumber: Vec<u32>,
}

/// The bearing of finite (x, y), radians in [−π, π]: `atan2` to within 1e-5 rad (a
/// 0.4° bin is 7e-3) without its branches and range reduction; 0 at the origin. An
/// 11th-order polynomial of atan on [0, 1] (1.7e-6 rad off at most), then the octant.
fn bearing_rad(x: f32, y: f32) -> f32 {
    lidarflow_cloud::angle::atan2_by(y, x, |a| {
        let s = a * a;
        a * (0.999_977_26
            + s * (-0.332_623_47
                + s * (0.193_543_46 + s * (-0.116_432_87 + s * (0.052_653_32 - 0.011_721_2 * s)))))
    })
}

/// Bearing bins on each side of a part where the wall must show behind it.
const FLANK_BINS: u32 = 2;

/// A group of in-front points: count, x-y bounds, bearing bins, nearest range.
#[derive(Debug, Clone, Copy)]
struct Part {
    points: u32,
    /// Min x, min y, max x, max y.
    bounds: [f32; 4],
    bins: (u32, u32),
    min_range_m: f32,
}

impl Default for Part {
    fn default() -> Self {
        Self {
            points: 0,
            bounds: [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ],
            bins: (u32::MAX, 0),
            min_range_m: f32::INFINITY,
        }
    }
}

impl Part {
    /// Adds stored point `s`, in bearing bin `bin`.
    fn add(&mut self, s: usize, bin: u32, (xs, ys): (&[f32], &[f32])) {
        let (x, y) = (xs[s], ys[s]);
        let b = &mut self.bounds;
        *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        self.bins = (self.bins.0.min(bin), self.bins.1.max(bin));
        self.min_range_m = self.min_range_m.min((x * x + y * y).sqrt());
        self.points += 1;
    }
}

impl SplitBuffers {
    /// Splits people off the walls they stand in front of; the partition is `labels`
    /// per stored point (0 = none) and `sizes` per label, `found` labels; `by_input`
    /// lists the stored points in input order (the new numbering follows first
    /// points, as before); the last is ring bridging's vertical tolerance (t, slope).
    /// Returns the new number of labels.
    pub(crate) fn split(
        &mut self,
        grid: &CellGrid,
        (labels, sizes): (&mut [u32], &mut Vec<u32>),
        found: u32,
        by_input: &[u32],
        p: &WallSplitParams,
        (t, slope): (f32, f32),
    ) -> u32 {
        let n_labels = found as usize + 1;
        let (xs, ys, zs) = (&grid.xs, &grid.ys, &grid.zs);
        self.z_lo.clear();
        self.z_lo.resize(n_labels, f32::INFINITY);
        self.z_hi.clear();
        self.z_hi.resize(n_labels, f32::NEG_INFINITY);
        for (s, &lab) in labels.iter().enumerate() {
            let l = lab as usize;
            self.z_lo[l] = self.z_lo[l].min(zs[s]);
            self.z_hi[l] = self.z_hi[l].max(zs[s]);
        }
        let tall = |l: usize, z_lo: &[f32], z_hi: &[f32]| {
            l != 0 && z_hi[l] - z_lo[l] >= p.min_wall_height_m
        };
        self.order.clear();
        self.key.clear();
        let turn = 2.0 * std::f32::consts::PI;
        let bins = (turn / p.bearing_bin_rad).ceil() as u32;
        let bin_of = |s: usize| {
            let bearing = bearing_rad(xs[s], ys[s]) + std::f32::consts::PI;
            ((bearing / p.bearing_bin_rad) as u32).min(bins - 1)
        };
        self.bins = bins;
        self.bin_bits = u32::BITS - (bins - 1).leading_zeros();
        let bin_mask = (1u64 << self.bin_bits) - 1;
        for (s, &lab) in labels.iter().enumerate() {
            if tall(lab as usize, &self.z_lo, &self.z_hi) {
                let bin = u64::from(bin_of(s));
                self.order.push(s as u32);
                self.key.push((u64::from(lab) << self.bin_bits) | bin);
            }
        }
        if self.order.is_empty() {
            return found;
        }
        let bits = self.bin_bits + (u32::BITS - found.leading_zeros());
        radix_sort_by_key(
            &mut self.order,
            &mut self.key,
            &mut self.sort_scratch.0,
            &mut self.sort_scratch.1,
            bits,
        );
        // Per (label, bin): the wall's range above person height, then the low points
        // in front of it.
        self.front.clear();
        let range = |s: usize| (xs[s] * xs[s] + ys[s] * ys[s]).sqrt();
        let mut a = 0;
        while a < self.order.len() {
            let k = self.key[a];
            let mut b = a;
            while b < self.order.len() && self.key[b] == k {
                b += 1;
            }
            let head = self.z_lo[(k >> self.bin_bits) as usize] + p.person_height_m;
            let wall = self.order[a..b]
                .iter()
                .map(|&s| s as usize)
                .filter(|&s| zs[s] >= head)
                .map(range)
                .fold(f32::INFINITY, f32::min);
            for &s in &self.order[a..b] {
                let s = s as usize;
                if zs[s] < head && wall.is_finite() && range(s) + p.min_depth_m <= wall {
                    self.front.push((s as u32, (k & bin_mask) as u32));
                }
            }
            a = b;
        }
        // Group each label's in-front points (contiguous: sorted by label first).
        let mut next = found;
        let mut a = 0;
        while a < self.front.len() {
            let lab = labels[self.front[a].0 as usize];
            let mut b = a;
            while b < self.front.len() && labels[self.front[b].0 as usize] == lab {
                b += 1;
            }
            let group = a..b;
            a = b;
            if group.len() > MAX_FRONT_POINTS || group.len() < p.min_part_points as usize {
                continue;
            }
            let m = group.len();
            self.parent.clear();
            self.parent.extend(0..m as u32);
            let pts = &self.front[group.clone()];
            for i in 0..m {
                let (si, bin_i) = (pts[i].0 as usize, pts[i].1);
                let r_i = range(si);
                // Points in bins farther apart than this are farther apart than t
                // (their distance is at least r_i·sin of their bearing difference).
                let reach = if t < r_i {
                    ((t / r_i).asin() / p.bearing_bin_rad) as u32 + 1
                } else {
                    self.bins // within t of the sensor: every bin
                };
                for j in i + 1..m {
                    let (sj, bin_j) = (pts[j].0 as usize, pts[j].1);
                    if bin_j - bin_i > reach {
                        break; // sorted by bin: so are all after it
                    }
                    let (dx, dy) = (xs[si] - xs[sj], ys[si] - ys[sj]);
                    let h = t.max(slope * r_i.min(range(sj)));
                    if dx * dx + dy * dy < t * t && (zs[si] - zs[sj]).abs() < h {
                        union(&mut self.parent, i as u32, j as u32);
                    }
                }
            }
            self.part.clear();
            self.part.resize(m, Part::default());
            for i in 0..m {
                let root = find(&mut self.parent, i as u32) as usize;
                self.part[root].add(pts[i].0 as usize, pts[i].1, (xs, ys));
            }
            // Person-sized parts (at their roots) with the wall visible beside them
            // become labels of their own.
            self.new_label.clear();
            self.new_label.resize(m, 0);
            let head = self.z_lo[lab as usize] + p.person_height_m;
            for i in 0..m {
                let part = &self.part[i];
                let [x0, y0, x1, y1] = part.bounds;
                let wide = (x1 - x0).max(y1 - y0);
                if part.points >= p.min_part_points
                    && wide <= p.max_part_width_m
                    && part.points < sizes[lab as usize]
                    && self.wall_beside(lab, part, head, p.min_depth_m, (xs, ys, zs))
                {
                    next += 1;
                    sizes[lab as usize] -= part.points;
                    sizes.push(part.points);
                    self.new_label[i] = next;
                }
            }
            for (i, &(s, _)) in pts.iter().enumerate() {
                let root = find(&mut self.parent, i as u32) as usize;
                if self.new_label[root] != 0 {
                    labels[s as usize] = self.new_label[root];
                }
            }
        }
        if next == found {
            return found;
        }
        // Number the labels by their first point in input order again.
        self.renumber.clear();
        self.renumber.resize(next as usize + 1, 0);
        let mut count = 0u32;
        for &s in by_input {
            let lab = labels[s as usize] as usize;
            if lab != 0 && self.renumber[lab] == 0 {
                count += 1;
                self.renumber[lab] = count;
            }
        }
        relabel(labels, sizes, &self.renumber, count);
        count
    }
}

impl SplitBuffers {
    /// Whether label `lab` has points below `head` in the bearing bins just beside
    /// `part` (either side), all at least `min_depth_m` farther than the part: a
    /// person before a wall, not a stretch of the facade's own face (under a recessed
    /// window, say), which goes on at the same range beside it.
    fn wall_beside(
        &self,
        lab: u32,
        part: &Part,
        head: f32,
        min_depth_m: f32,
        (xs, ys, zs): (&[f32], &[f32], &[f32]),
    ) -> bool {
        let (lo, hi) = part.bins;
        // (Not across the seam: the last bin is `bins - 1`.)
        let last = (hi + FLANK_BINS).min(self.bins - 1);
        let flanks = (lo.saturating_sub(FLANK_BINS)..lo).chain(hi + 1..=last);
        let mut seen = false;
        for bin in flanks {
            let key = (u64::from(lab) << self.bin_bits) | u64::from(bin);
            let first = self.key.partition_point(|&k| k < key);
            for (&k, &s) in self.key[first..].iter().zip(&self.order[first..]) {
                if k != key {
                    break;
                }
                let s = s as usize;
                if zs[s] >= head {
                    continue;
                }
                if (xs[s] * xs[s] + ys[s] * ys[s]).sqrt() < part.min_range_m + min_depth_m {
                    return false;
                }
                seen = true;
            }
        }
        seen
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use crate::{cluster, BoxFit, Method, RingBridgingParams, WallSplitParams, Workspace};
    use lidarflow_cloud::{label, ClusterBox, Point};

    /// What a ray hit: the facade, a window recessed into it, or one of the boxes
    /// standing in front of it.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Hit {
        Wall,
        Window,
        Person,
        Hedge,
        Pole,
    }

    /// Floor and facade of the scenes, metres: 1.73 m below the sensor, x = 8.
    const FLOOR: f64 = -1.73;
    const WALL_X: f64 = 8.0;

    /// An opening or a box: what it is, its x (a box's front face, a window's back),
    /// its y and z ranges.
    type Shape = (Hit, f64, (f64, f64), (f64, f64));

    /// A VLP-16-like scan (16 rings 2° apart, columns 0.2° apart from -40° to 40°,
    /// firing order) of a facade at x = 8 m from the floor to 3 m above the sensor,
    /// with `windows` recessed into it and `boxes` before it (the nearest hit wins);
    /// the floor itself is not in the cloud.
    fn scene(windows: &[Shape], boxes: &[Shape]) -> (Vec<Point>, Vec<Hit>) {
        let (mut points, mut hits) = (Vec::new(), Vec::new());
        let inside = |(_, _, (y0, y1), (z0, z1)): &Shape, (y, z): (f64, f64)| {
            (*y0..=*y1).contains(&y) && (*z0..=*z1).contains(&z)
        };
        for column in 0..400 {
            let az = (-40.0 + 0.2 * f64::from(column)).to_radians();
            for ring in 0..16u8 {
                let el = (-15.0 + 2.0 * f64::from(ring)).to_radians();
                let along = |x: f64| (x * az.tan(), x / az.cos() * el.tan());
                let wall = windows
                    .iter()
                    .find(|w| inside(w, along(WALL_X)))
                    .map_or((Hit::Wall, WALL_X), |w| (w.0, w.1));
                let (kind, x) = boxes
                    .iter()
                    .filter(|b| inside(b, along(b.1)))
                    .map(|b| (b.0, b.1))
                    .fold(wall, |a, b| if b.1 < a.1 { b } else { a });
                let (y, z) = along(x);
                if !(FLOOR..=3.0).contains(&z) {
                    continue;
                }
                let mut p = Point::at(x as f32, y as f32, z as f32);
                p.ring = ring;
                p.label = label::NOT_GROUND;
                points.push(p);
                hits.push(kind);
            }
        }
        (points, hits)
    }

    /// The facade with a person (0.5 m wide, 1.73 m tall) 0.25 m before it at y = 0
    /// and a 3 m wide, 1 m tall hedge 0.25 m before it at y = 1-4 m.
    fn facade_scene() -> (Vec<Point>, Vec<Hit>) {
        scene(
            &[],
            &[
                (Hit::Person, WALL_X - 0.25, (-0.25, 0.25), (FLOOR, 0.0)),
                (Hit::Hedge, WALL_X - 0.25, (1.0, 4.0), (FLOOR, FLOOR + 1.0)),
            ],
        )
    }

    fn ids(split: bool, input: &[Point]) -> Vec<u16> {
        let method = Method::RingBridging(RingBridgingParams {
            tolerance_m: 0.34,
            min_points: 3,
            wall_split: split.then(WallSplitParams::default),
            ..RingBridgingParams::default()
        });
        let mut out = vec![Point::default(); input.len()];
        let mut boxes = vec![ClusterBox::default(); 64];
        let mut ws = Workspace::new();
        cluster(
            &method,
            BoxFit::default(),
            input,
            &mut out,
            &mut boxes,
            &mut ws,
        )
        .unwrap();
        out.iter().map(|p| p.cluster).collect()
    }

    /// The ids carried by the points that `kind`'s rays hit.
    fn ids_of(ids: &[u16], hits: &[Hit], kind: Hit) -> Vec<u16> {
        let mut v: Vec<u16> = ids
            .iter()
            .zip(hits)
            .filter(|(_, &h)| h == kind)
            .map(|(&id, _)| id)
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }

    #[test]
    fn a_person_before_a_facade_splits_off_and_a_hedge_stays() {
        let (points, hits) = facade_scene();
        let person = hits.iter().filter(|&&h| h == Hit::Person).count();
        assert!(person >= 20, "the person has {person} points");
        // Without the pass, person, hedge and facade are one cluster.
        let joined = ids(false, &points);
        assert_eq!(ids_of(&joined, &hits, Hit::Wall), [1]);
        assert_eq!(ids_of(&joined, &hits, Hit::Person), [1]);
        assert_eq!(ids_of(&joined, &hits, Hit::Hedge), [1]);
        // With it, the person is a cluster of their own, all of them and nothing else.
        let split = ids(true, &points);
        let (wall, own) = (
            ids_of(&split, &hits, Hit::Wall),
            ids_of(&split, &hits, Hit::Person),
        );
        assert_eq!(wall.len(), 1, "the facade stays one cluster: {wall:?}");
        assert_eq!(own.len(), 1, "the person is one cluster: {own:?}");
        assert_ne!(own, wall);
        assert_ne!(own, [0]);
        // The hedge is wider than a person: it stays with the facade.
        assert_eq!(ids_of(&split, &hits, Hit::Hedge), wall);
    }

    #[test]
    fn the_face_under_a_recessed_window_stays_with_its_facade() {
        // A 1 m window 0.3 m deep from 0.2 m above the sensor up: the face below it is
        // nearer than every point above person height at those bearings, but the
        // facade goes on beside it at the same range (the side check alone keeps it).
        let (points, hits) = scene(&[(Hit::Window, WALL_X + 0.3, (-0.5, 0.5), (0.2, 3.0))], &[]);
        assert!(hits.contains(&Hit::Window));
        let split = ids(true, &points);
        assert_eq!(ids_of(&split, &hits, Hit::Wall), [1]);
        assert_eq!(ids_of(&split, &hits, Hit::Window), [1]);
    }

    #[test]
    fn split_off_parts_are_numbered_by_their_first_point_in_input_order() {
        // Sweeping from -40°: the facade, then a person before it at -26°, then a
        // pole (a tall cluster of its own, 3 m before the facade) at 0°. The person's
        // new label comes last (3); renumbered, the ids follow the input: 1, 2, 3.
        let (points, hits) = scene(
            &[],
            &[
                (Hit::Person, WALL_X - 0.25, (-4.25, -3.75), (FLOOR, 0.0)),
                (Hit::Pole, 5.0, (-0.1, 0.1), (FLOOR, 3.0)),
            ],
        );
        let joined = ids(false, &points);
        assert_eq!(ids_of(&joined, &hits, Hit::Person), [1]);
        assert_eq!(ids_of(&joined, &hits, Hit::Pole), [2]);
        let split = ids(true, &points);
        assert_eq!(ids_of(&split, &hits, Hit::Wall), [1]);
        assert_eq!(ids_of(&split, &hits, Hit::Person), [2]);
        assert_eq!(ids_of(&split, &hits, Hit::Pole), [3]);
    }

    #[test]
    fn out_of_range_parameters_are_refused_by_name() {
        let d = WallSplitParams::default();
        for (bad, name) in [
            (
                WallSplitParams {
                    min_wall_height_m: 0.0,
                    ..d
                },
                "min_wall_height_m",
            ),
            (
                WallSplitParams {
                    person_height_m: f32::NAN,
                    ..d
                },
                "person_height_m",
            ),
            (
                WallSplitParams {
                    min_depth_m: -0.1,
                    ..d
                },
                "min_depth_m",
            ),
            (
                WallSplitParams {
                    bearing_bin_rad: 1e-5,
                    ..d
                },
                "bearing_bin_rad",
            ),
            (
                WallSplitParams {
                    bearing_bin_rad: 4.0,
                    ..d
                },
                "bearing_bin_rad",
            ),
            (
                WallSplitParams {
                    max_part_width_m: 0.0,
                    ..d
                },
                "max_part_width_m",
            ),
            (
                WallSplitParams {
                    min_part_points: 0,
                    ..d
                },
                "min_part_points",
            ),
        ] {
            let method = Method::RingBridging(RingBridgingParams {
                wall_split: Some(bad),
                ..RingBridgingParams::default()
            });
            match crate::validate(&method) {
                Err(crate::ClusterError::WallSplit { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{name}: {other:?}"),
            }
        }
        let good = Method::RingBridging(RingBridgingParams {
            wall_split: Some(d),
            ..RingBridgingParams::default()
        });
        assert!(crate::validate(&good).is_ok());
    }

    #[test]
    fn the_bearing_is_atan2_within_2_5e_6_rad() {
        let mut worst = 0.0f32;
        for k in 0..=72_000 {
            let angle = -std::f32::consts::PI + k as f32 * (std::f32::consts::TAU / 72_000.0);
            for r in [0.01f32, 1.0, 37.5, 250.0] {
                let (x, y) = (r * angle.cos(), r * angle.sin());
                worst = worst.max((super::bearing_rad(x, y) - y.atan2(x)).abs());
            }
        }
        assert!(worst < 2.5e-6, "{worst}");
        assert_eq!(super::bearing_rad(0.0, 0.0), 0.0);
    }

    #[test]
    fn a_person_needs_to_stand_clearly_in_front() {
        // The person's points moved along their rays to 0.1 m before the facade (less
        // than min_depth_m): a pilaster, say, which stays with its wall.
        let (mut points, hits) = facade_scene();
        for (p, &h) in points.iter_mut().zip(&hits) {
            if h == Hit::Person {
                let k = 7.9 / p.x;
                (p.x, p.y, p.z) = (p.x * k, p.y * k, p.z * k);
            }
        }
        let split = ids(true, &points);
        assert_eq!(
            ids_of(&split, &hits, Hit::Person),
            ids_of(&split, &hits, Hit::Wall)
        );
    }
}
