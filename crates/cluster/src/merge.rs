//! Shape-aware joining of clusters split along the line of sight
//! ([`crate::ObjectMergeParams`]).
//!
//! A car seen end-on by a sparse spinning sensor shows its body's front (or rear) face
//! in one scan ring and its cabin, 0.8-1.7 m further back, in the next ring up: two
//! clusters apart along the line of sight by more than any tolerance that keeps a
//! pedestrian apart from what stands behind them. This pass joins two clusters only
//! when the pair looks like that: they cover the same bearings, the nearer one is the
//! lower, both are wider than a person, together they fit a car's footprint and
//! height, and they are not right beside the sensor. Each cluster is summarised in polar form around the sensor (bearing
//! interval, range interval, height interval), so the pass costs one sweep over the
//! points plus a sweep over the clusters sorted by bearing.

use crate::cells::CellGrid;
use crate::partition::{find, relabel};
use crate::ObjectMergeParams;

/// A full turn, radians.
const TURN_RAD: f32 = 2.0 * std::f32::consts::PI;

/// Polar summary of one cluster (or of a joined group, at its root).
#[derive(Debug, Clone, Copy, Default)]
struct Extent {
    /// Reference bearing's unit vector (x, y): the cluster's first point.
    ref_dir: [f32; 2],
    /// Smallest and largest tan of a point's bearing relative to `ref_dir` (while
    /// summing points), then the absolute bearings (radians, may leave (-π, π]).
    lo: f32,
    hi: f32,
    /// Horizontal range interval, metres.
    r_min: f32,
    r_max: f32,
    /// Height interval, metres.
    z_min: f32,
    z_max: f32,
    /// Points summed so far.
    points: u32,
    /// Every point lies within 90° of the reference bearing and off the sensor axis.
    polar: bool,
}

impl Extent {
    /// Bearing width, radians.
    fn width_rad(&self) -> f32 {
        self.hi - self.lo
    }

    /// Width across the line of sight at the nearest range, metres.
    fn width_m(&self) -> f32 {
        self.width_rad() * self.r_min
    }

    /// The same extent with its bearings moved by whole turns to lie nearest `centre`.
    fn aligned_to(mut self, centre: f32) -> Self {
        let mine = 0.5 * (self.lo + self.hi);
        let turns = ((centre - mine) / TURN_RAD).round();
        self.lo += turns * TURN_RAD;
        self.hi += turns * TURN_RAD;
        self
    }

    /// The union of two extents (`other` already aligned).
    fn union(&self, other: &Self) -> Self {
        Self {
            ref_dir: self.ref_dir,
            lo: self.lo.min(other.lo),
            hi: self.hi.max(other.hi),
            r_min: self.r_min.min(other.r_min),
            r_max: self.r_max.max(other.r_max),
            z_min: self.z_min.min(other.z_min),
            z_max: self.z_max.max(other.z_max),
            points: self.points + other.points,
            polar: self.polar && other.polar,
        }
    }

    /// Whether the extent alone fits the footprint and height limits.
    fn fits(&self, p: &ObjectMergeParams) -> bool {
        let across = self.width_m();
        let along = self.r_max - self.r_min;
        let (long, short) = if across > along {
            (across, along)
        } else {
            (along, across)
        };
        long <= p.max_length_m
            && short <= p.max_width_m
            && self.z_max - self.z_min <= p.max_height_m
    }
}

/// Reusable buffers of the merge pass.
#[derive(Debug, Default, Clone)]
pub(crate) struct MergeBuffers {
    /// Per label (index 0 unused): its extent; at a group's root, the group's.
    extent: Vec<Extent>,
    /// Per label: union-find parent (a label).
    parent: Vec<u32>,
    /// Labels that may take part, sorted by their bearing interval's start.
    candidates: Vec<u32>,
    /// Per old label: the new label.
    renumber: Vec<u32>,
}

/// Whether the groups summarised by `a` and `b` (`b` aligned to `a`) are one object
/// split along the line of sight (the rules of [`ObjectMergeParams`]).
fn joins(a: &Extent, b: &Extent, p: &ObjectMergeParams) -> bool {
    let (near, far) = if a.r_min <= b.r_min { (a, b) } else { (b, a) };
    let overlap_rad = near.hi.min(far.hi) - near.lo.max(far.lo);
    let narrower_rad = near.width_rad().min(far.width_rad());
    near.polar
        && far.polar
        && overlap_rad >= 0.0
        && overlap_rad >= p.min_overlap * narrower_rad
        && far.r_min - near.r_max <= p.max_gap_m
        && near.z_max < far.z_max
        && near.width_m().min(far.width_m()) >= p.min_part_width_m
        && near.r_min >= p.min_range_m
        && a.union(b).fits(p)
}

impl MergeBuffers {
    /// Joins the clusters `labels[s] ∈ 1..=found` of the stored points of `grid` that
    /// [`joins`] accepts, renumbers the groups in the order of their lowest label (so
    /// still by first point in input order when the labels were), rewrites `labels`
    /// and `sizes` (index 0 unused) and returns the new count.
    pub(crate) fn merge(
        &mut self,
        grid: &CellGrid,
        labels: &mut [u32],
        sizes: &mut Vec<u32>,
        found: u32,
        p: &ObjectMergeParams,
    ) -> u32 {
        let n_labels = found as usize + 1;
        self.extent.clear();
        self.extent.resize(n_labels, Extent::default());
        // One pass over the points: bearings as tangents relative to each cluster's
        // first point (monotone within ±90°, so the extremes need one atan each).
        for (s, &lab) in labels.iter().enumerate() {
            if lab == 0 {
                continue;
            }
            let (x, y, z) = (grid.xs[s], grid.ys[s], grid.zs[s]);
            let r = (x * x + y * y).sqrt();
            let e = &mut self.extent[lab as usize];
            if e.points == 0 {
                let dir = if r > 0.0 { [x / r, y / r] } else { [1.0, 0.0] };
                *e = Extent {
                    ref_dir: dir,
                    lo: 0.0,
                    hi: 0.0,
                    r_min: r,
                    r_max: r,
                    z_min: z,
                    z_max: z,
                    points: 1,
                    polar: r > 0.0,
                };
                continue;
            }
            let along = e.ref_dir[0] * x + e.ref_dir[1] * y;
            let across = e.ref_dir[0] * y - e.ref_dir[1] * x;
            if along > 0.0 {
                let t = across / along;
                e.lo = e.lo.min(t);
                e.hi = e.hi.max(t);
            } else {
                e.polar = false;
            }
            e.r_min = e.r_min.min(r);
            e.r_max = e.r_max.max(r);
            e.z_min = e.z_min.min(z);
            e.z_max = e.z_max.max(z);
            e.points += 1;
        }
        self.candidates.clear();
        self.parent.clear();
        self.parent.extend(0..n_labels as u32);
        for lab in 1..n_labels {
            let e = &mut self.extent[lab];
            if e.points == 0 {
                continue;
            }
            let bearing = e.ref_dir[1].atan2(e.ref_dir[0]);
            (e.lo, e.hi) = (bearing + e.lo.atan(), bearing + e.hi.atan());
            let usable = e.polar
                && e.lo.is_finite()
                && e.hi.is_finite()
                && e.width_m() >= p.min_part_width_m
                && e.fits(p);
            if usable {
                self.candidates.push(lab as u32);
            }
        }
        let extent = &mut self.extent;
        self.candidates
            .sort_unstable_by(|&a, &b| extent[a as usize].lo.total_cmp(&extent[b as usize].lo));
        // Sweep: each candidate against those whose bearing interval starts before
        // its own ends, going round the circle once.
        let m = self.candidates.len();
        for i in 0..m {
            let a = self.candidates[i];
            let start = extent[a as usize];
            for step in 1..m {
                let k = (i + step) % m;
                let b = self.candidates[k];
                let wrap = if k < i { TURN_RAD } else { 0.0 };
                if extent[b as usize].lo + wrap > start.hi {
                    break;
                }
                let (ra, rb) = (find(&mut self.parent, a), find(&mut self.parent, b));
                if ra == rb {
                    continue;
                }
                let ea = extent[ra as usize];
                let eb = extent[rb as usize].aligned_to(0.5 * (ea.lo + ea.hi));
                if joins(&ea, &eb, p) {
                    let (root, child) = if ra < rb { (ra, rb) } else { (rb, ra) };
                    self.parent[child as usize] = root;
                    extent[root as usize] = if root == ra {
                        ea.union(&eb)
                    } else {
                        eb.union(&ea)
                    };
                }
            }
        }
        // Renumber: roots are their group's lowest label, so visiting labels in order
        // numbers the groups by their lowest label.
        self.renumber.clear();
        self.renumber.resize(n_labels, 0);
        let mut next = 0u32;
        for lab in 1..n_labels as u32 {
            let root = find(&mut self.parent, lab);
            if root == lab {
                next += 1;
                self.renumber[lab as usize] = next;
            } else {
                self.renumber[lab as usize] = self.renumber[root as usize];
            }
        }
        if next == found {
            return found;
        }
        relabel(labels, sizes, &self.renumber, next);
        next
    }
}
