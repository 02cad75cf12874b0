//! The two partitions of the candidate points: DBSCAN with Open3D's semantics, and
//! Euclidean clustering (connected components of the radius graph).
//!
//! Both work on the points stored in a [`CellGrid`] built for the radius, and write
//! one label per stored point (0 = in no cluster, clusters numbered from 1).

use crate::cells::CellGrid;

/// Relative band around the squared radius inside which the f32 distance is not
/// trusted and the pair is decided in f64 (f32 error is a few 1e-7 relative).
const F32_DOUBT: f64 = 1e-5;
/// Squared radii outside this range skip the f32 test (it could underflow or
/// overflow) and always decide in f64.
const F32_SAFE_SQ_RANGE: (f64, f64) = (1e-30, 1e30);
/// Marks "none" in per-cell and per-point index arrays.
const NONE: u32 = u32::MAX;

/// "Closer than the radius", decided as Open3D / nanoflann decide it: the f64 squared
/// distance `((dx² + dy²) + dz²)` strictly below `radius²` (nanoflann's
/// `RadiusResultSet::addPoint` keeps `dist < radius`, and Open3D converts points to
/// f64). A fast f32 test settles all pairs except those within [`F32_DOUBT`] of the
/// radius.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Radius {
    sq: f64,
    below: f32,
    above: f32,
}

impl Radius {
    /// The test for `radius_m` (finite, > 0).
    pub(crate) fn new(radius_m: f32) -> Self {
        let sq = f64::from(radius_m) * f64::from(radius_m);
        let (below, above) = if sq > F32_SAFE_SQ_RANGE.0 && sq < F32_SAFE_SQ_RANGE.1 {
            (
                (sq * (1.0 - F32_DOUBT)) as f32,
                (sq * (1.0 + F32_DOUBT)) as f32,
            )
        } else {
            (0.0, 0.0)
        };
        Self { sq, below, above }
    }

    /// Whether a squared gap computed in f32 (point-box or box-box) proves that no pair
    /// across it is closer than the radius. Conservative: only outside the doubt band.
    #[inline]
    pub(crate) fn beyond(&self, gap_sq: f32) -> bool {
        self.above > 0.0 && gap_sq >= self.above
    }

    /// Whether stored points `i` and `j` of `grid` are closer than the radius.
    #[inline(always)]
    pub(crate) fn within(&self, grid: &CellGrid, i: usize, j: usize) -> bool {
        let dx = grid.xs[i] - grid.xs[j];
        let dy = grid.ys[i] - grid.ys[j];
        let dz = grid.zs[i] - grid.zs[j];
        let d2 = dx * dx + dy * dy + dz * dz;
        if d2 < self.below {
            true
        } else if d2 >= self.above && self.above > 0.0 {
            false
        } else {
            self.within_exact(grid, i, j)
        }
    }

    /// How many stored points of `range` are closer than the radius to stored point
    /// `i` (itself included when in range). Branch-free over the range; pairs in the
    /// doubt band are then decided exactly.
    #[inline]
    pub(crate) fn count_within(
        &self,
        grid: &CellGrid,
        i: usize,
        range: std::ops::Range<usize>,
    ) -> u32 {
        let (px, py, pz) = (grid.xs[i], grid.ys[i], grid.zs[i]);
        let xs = &grid.xs[range.clone()];
        let ys = &grid.ys[range.clone()];
        let zs = &grid.zs[range.clone()];
        let (mut sure, mut maybe) = (0u32, 0u32);
        for ((&x, &y), &z) in xs.iter().zip(ys).zip(zs) {
            let (dx, dy, dz) = (x - px, y - py, z - pz);
            let d2 = dx * dx + dy * dy + dz * dz;
            sure += u32::from(d2 < self.below);
            maybe += u32::from(d2 < self.above);
        }
        if self.above == 0.0 {
            // Outside the f32-safe range: every pair exactly.
            return range.filter(|&j| self.within_exact(grid, i, j)).count() as u32;
        }
        if maybe > sure {
            sure += range
                .filter(|&j| {
                    let (dx, dy, dz) = (grid.xs[j] - px, grid.ys[j] - py, grid.zs[j] - pz);
                    let d2 = dx * dx + dy * dy + dz * dz;
                    d2 >= self.below && d2 < self.above && self.within_exact(grid, i, j)
                })
                .count() as u32;
        }
        sure
    }

    #[inline(never)]
    fn within_exact(&self, grid: &CellGrid, i: usize, j: usize) -> bool {
        let dx = f64::from(grid.xs[i]) - f64::from(grid.xs[j]);
        let dy = f64::from(grid.ys[i]) - f64::from(grid.ys[j]);
        let dz = f64::from(grid.zs[i]) - f64::from(grid.zs[j]);
        dx * dx + dy * dy + dz * dz < self.sq
    }
}

/// Reusable buffers of the partitions.
#[derive(Debug, Default, Clone)]
pub(crate) struct PartitionBuffers {
    /// Per stored point: neighbours counted so far, itself included (DBSCAN); the
    /// end of its run in its column (ring bridging).
    count: Vec<u32>,
    /// Per stored point: union-find parent.
    parent: Vec<u32>,
    /// Per stored point (read at roots): the component's label.
    root_label: Vec<u32>,
    /// Per cell: its first core point (stored index), or NONE.
    first_core: Vec<u32>,
    /// Per stored point: the label (0 = none).
    pub(crate) label: Vec<u32>,
    /// Per label (index 0 unused): points.
    pub(crate) sizes: Vec<u32>,
    /// Per stored point: x, y, z and the horizontal range from the sensor, metres, in
    /// one 16-byte load (ring bridging).
    xyzr: Vec<[f32; 4]>,
    /// Per column: the largest vertical tolerance of its points, and its x, y bounds
    /// (min x, min y, max x, max y) (ring bridging).
    reach: Vec<(f32, [f32; 4])>,
}

/// The ring-bridging neighbour test of two `[x, y, z, range]` points (see
/// [`PartitionBuffers::ring_bridged`]); inlined, it is the hot loop's body.
#[inline(always)]
fn ring_near(p: [f32; 4], q: [f32; 4], t: f32, t_sq: f32, slope: f32) -> bool {
    let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
    let h = t.max(slope * p[3].min(q[3]));
    (dx * dx + dy * dy < t_sq) & ((q[2] - p[2]).abs() < h)
}

/// Union-find root with path halving (the merge and the split use it too).
#[inline]
pub(crate) fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let grand = parent[parent[x as usize] as usize];
        parent[x as usize] = grand;
        x = grand;
    }
    x
}

/// Joins the sets of `a` and `b` (any members) under the smaller root index.
#[inline]
pub(crate) fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra < rb {
        parent[rb as usize] = ra;
    } else if rb < ra {
        parent[ra as usize] = rb;
    }
}

/// Renumbers a partition after a pass moved points between labels: each stored
/// point's label `l` (0 = none) becomes `renumber[l]`, and `sizes` is recounted for
/// labels `1..=count`.
pub(crate) fn relabel(labels: &mut [u32], sizes: &mut Vec<u32>, renumber: &[u32], count: u32) {
    sizes.clear();
    sizes.resize(count as usize + 1, 0);
    for lab in labels.iter_mut() {
        if *lab != 0 {
            *lab = renumber[*lab as usize];
            sizes[*lab as usize] += 1;
        }
    }
}

impl PartitionBuffers {
    fn reset(&mut self, grid: &CellGrid) {
        let n = grid.xs.len();
        self.parent.clear();
        self.parent.extend(0..n as u32);
        self.root_label.clear();
        self.root_label.resize(n, 0);
        self.label.clear();
        self.label.resize(n, 0);
        self.sizes.clear();
        self.sizes.push(0);
        self.first_core.clear();
        self.first_core.resize(grid.cells(), NONE);
    }

    /// Labels each component's points, numbering components by their first point in
    /// source order (for which `member` holds); others get 0. Returns the count.
    fn number_components(&mut self, grid: &CellGrid, member: impl Fn(usize) -> bool) -> u32 {
        let mut next = 0u32;
        for &stored in &grid.stored_of {
            let s = stored as usize;
            if !member(s) {
                continue;
            }
            let root = find(&mut self.parent, stored) as usize;
            if self.root_label[root] == 0 {
                next += 1;
                self.root_label[root] = next;
                self.sizes.push(0);
            }
            let label = self.root_label[root];
            self.label[s] = label;
            self.sizes[label as usize] += 1;
        }
        next
    }

    /// Joins the points of each cell that are `member`s: a clique cell's all at once
    /// under its first member, other cells pair by pair. Records each cell's first
    /// member in `first_core`.
    fn join_within_cells(
        &mut self,
        grid: &CellGrid,
        radius: Radius,
        member: &impl Fn(usize) -> bool,
    ) {
        for c in 0..grid.cells() {
            let own = grid.range(c);
            let Some(first) = own.clone().find(|&s| member(s)) else {
                continue;
            };
            self.first_core[c] = first as u32;
            if grid.clique[c] {
                for s in own.clone() {
                    if member(s) {
                        self.parent[s] = first as u32;
                    }
                }
            } else {
                for i in own.clone() {
                    for j in i + 1..own.end {
                        if member(i) && member(j) && radius.within(grid, i, j) {
                            union(&mut self.parent, i as u32, j as u32);
                        }
                    }
                }
            }
        }
    }

    /// Joins neighbouring cells' members: two clique cells once any pair of their
    /// members is closer than the radius (none is looked at when they are already
    /// joined), other cells pair by pair.
    fn join_across_cells(
        &mut self,
        grid: &CellGrid,
        radius: Radius,
        member: &impl Fn(usize) -> bool,
    ) {
        for &(a, b) in grid.pairs() {
            self.join_pair(grid, radius, member, a as usize, b as usize);
        }
    }

    /// Joins the members of neighbouring cells `a` and `b` (see
    /// [`PartitionBuffers::join_across_cells`]).
    #[inline]
    fn join_pair(
        &mut self,
        grid: &CellGrid,
        radius: Radius,
        member: &impl Fn(usize) -> bool,
        a: usize,
        b: usize,
    ) {
        let (fa, fb) = (self.first_core[a], self.first_core[b]);
        if fa == NONE || fb == NONE || radius.beyond(grid.gap_sq_between(a, b)) {
            return;
        }
        if grid.clique[a] && grid.clique[b] {
            if find(&mut self.parent, fa) == find(&mut self.parent, fb) {
                return;
            }
            for i in grid.range(a) {
                if !member(i) || radius.beyond(grid.gap_sq_to_cell(i, b)) {
                    continue;
                }
                for j in grid.range(b) {
                    if member(j) && radius.within(grid, i, j) {
                        union(&mut self.parent, fa, fb);
                        return;
                    }
                }
            }
        } else {
            for i in grid.range(a) {
                if !member(i) || radius.beyond(grid.gap_sq_to_cell(i, b)) {
                    continue;
                }
                for j in grid.range(b) {
                    if member(j) && radius.within(grid, i, j) {
                        union(&mut self.parent, i as u32, j as u32);
                    }
                }
            }
        }
    }

    /// DBSCAN (Ester et al., KDD 1996) as Open3D's `PointCloud::ClusterDBSCAN` computes
    /// it (cpp/open3d/geometry/PointCloudCluster.cpp): a point is core when at least
    /// `min_points` points, itself included, are closer than eps; clusters are the
    /// connected components of core points, numbered in the order of their first core
    /// point (Open3D seeds a cluster at each unlabelled core point in index order and
    /// expands it completely before the next); a non-core point within eps of core
    /// points joins the lowest-numbered of their clusters (the first expansion reaches
    /// it); the rest is noise (label 0). Returns the number of clusters.
    pub(crate) fn dbscan(&mut self, grid: &CellGrid, eps: Radius, min_points: u32) -> u32 {
        self.reset(grid);
        let n = grid.xs.len();
        // Counts, itself included: a clique cell's points all see each other, and one
        // holding min_points is all core; other points count neighbours cell by cell
        // until min_points is reached.
        self.count.clear();
        self.count.resize(n, 0);
        for c in 0..grid.cells() {
            let own = grid.range(c);
            let size = own.len() as u32;
            if grid.clique[c] {
                for s in own.clone() {
                    self.count[s] = size;
                }
                if size >= min_points {
                    continue;
                }
            } else {
                for i in own.clone() {
                    self.count[i] = eps.count_within(grid, i, own.clone());
                }
            }
            for i in own {
                let mut count = self.count[i];
                for &other in grid.neighbours(c) {
                    if count >= min_points {
                        break;
                    }
                    let other = other as usize;
                    if !eps.beyond(grid.gap_sq_to_cell(i, other)) {
                        count += eps.count_within(grid, i, grid.range(other));
                    }
                }
                self.count[i] = count;
            }
        }
        let count = std::mem::take(&mut self.count);
        let core = |s: usize| count[s] >= min_points;
        self.join_within_cells(grid, eps, &core);
        self.join_across_cells(grid, eps, &core);
        let clusters = self.number_components(grid, core);

        // Border points join the lowest-numbered cluster of a core point within eps. A
        // clique cell's core points are all one cluster, so a cell is settled by the
        // first core point found within eps.
        for c in 0..grid.cells() {
            for s in grid.range(c) {
                if core(s) || count[s] <= 1 {
                    continue;
                }
                let mut best = u32::MAX;
                let look = |cell: usize, best: &mut u32, labels: &[u32]| {
                    let first = self.first_core[cell];
                    if first == NONE || eps.beyond(grid.gap_sq_to_cell(s, cell)) {
                        return;
                    }
                    if grid.clique[cell] {
                        let label = labels[first as usize];
                        if label < *best
                            && grid.range(cell).any(|j| core(j) && eps.within(grid, s, j))
                        {
                            *best = label;
                        }
                    } else {
                        for j in grid.range(cell) {
                            if core(j) && labels[j] < *best && eps.within(grid, s, j) {
                                *best = labels[j];
                            }
                        }
                    }
                };
                look(c, &mut best, &self.label);
                for &other in grid.neighbours(c) {
                    look(other as usize, &mut best, &self.label);
                }
                if best != u32::MAX {
                    self.label[s] = best;
                    self.sizes[best as usize] += 1;
                }
            }
        }
        self.count = count;
        clusters
    }

    /// Euclidean clustering (Rusu 2009, PhD thesis §4.2; PCL's
    /// `EuclideanClusterExtraction`): the connected components of "closer than the
    /// tolerance", numbered by their first point in source order. Returns the number
    /// of components (sizes are not filtered here).
    /// The grid needs no pair list: the pairs are joined as the rows are swept.
    pub(crate) fn euclidean(&mut self, grid: &CellGrid, tolerance: Radius) -> u32 {
        self.reset(grid);
        let all = |_: usize| true;
        self.join_within_cells(grid, tolerance, &all);
        grid.for_each_pair(|a, b| self.join_pair(grid, tolerance, &all, a as usize, b as usize));
        self.number_components(grid, all)
    }

    /// Euclidean clustering with a vertical tolerance that grows with range
    /// ([`crate::Method::RingBridging`]): the connected components of "p ~ q when
    /// dx² + dy² < t² and |dz| < max(t, slope × min(r_p, r_q))", r the horizontal
    /// range from the sensor, in f32. `grid` holds the points in columns
    /// ([`CellGrid::build_columns`] with side t / √2, so neighbours are at most two
    /// columns apart) with each column's points sorted by z; `by_input` lists the stored
    /// points in input order, which numbers the components (by their first point).
    /// Returns the number of components (sizes are not filtered here).
    ///
    /// Within a column and between two columns, points are visited in z order and a
    /// pair is tested only inside the z window the column's largest tolerance allows;
    /// two columns that are each one component stop at their first near pair; when
    /// point i meets a near point j of the other column, the scan skips the rest of
    /// j's run (consecutive near points, already one component), which spares most
    /// pair tests and unions of dense surfaces and leaves the components as they were.
    /// `ring_pairs` (candidate indices, as `by_input` counts them) are joined too: the
    /// ring neighbours ([`crate::RingNeighbourParams`]).
    pub(crate) fn ring_bridged(
        &mut self,
        grid: &CellGrid,
        tolerance_m: f32,
        slope: f32,
        by_input: &[u32],
        ring_pairs: &[(u32, u32)],
    ) -> u32 {
        self.reset(grid);
        let (xs, ys, zs) = (&grid.xs, &grid.ys, &grid.zs);
        self.xyzr.clear();
        self.xyzr.extend(
            xs.iter()
                .zip(ys)
                .zip(zs)
                .map(|((&x, &y), &z)| [x, y, z, (x * x + y * y).sqrt()]),
        );
        let t = tolerance_m;
        let t_sq = t * t;
        self.reach.clear();
        for c in 0..grid.cells() {
            let mut far = 0.0f32;
            let mut b = [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ];
            for s in grid.range(c) {
                far = far.max(self.xyzr[s][3]);
                b = [
                    b[0].min(xs[s]),
                    b[1].min(ys[s]),
                    b[2].max(xs[s]),
                    b[3].max(ys[s]),
                ];
            }
            self.reach.push((t.max(slope * far), b));
        }
        let pts = &self.xyzr[..];
        let reach = &self.reach;
        let parent = &mut self.parent;
        let near = |i: usize, j: usize| ring_near(pts[i], pts[j], t, t_sq, slope);
        // Within a column (z ascending): first the chains of consecutive near points
        // (runs, already one component each); then each point against the points
        // after its run, up to the first beyond the reach.
        let run_end = &mut self.count;
        run_end.clear();
        run_end.resize(xs.len(), 0);
        for c in 0..grid.cells() {
            let own = grid.range(c);
            let reach = reach[c].0;
            let mut end = own.end as u32;
            for a in own.clone().rev() {
                if a + 1 < own.end && near(a, a + 1) {
                    union(parent, a as u32, a as u32 + 1);
                } else {
                    end = a as u32 + 1;
                }
                run_end[a] = end;
            }
            for a in own.clone() {
                for b in run_end[a] as usize..own.end {
                    if zs[b] - zs[a] >= reach {
                        break;
                    }
                    if near(a, b) {
                        union(parent, a as u32, b as u32);
                    }
                }
            }
        }
        // A column whose points are all one component after the pass above joins a
        // column of the same kind at its first near pair, as clique cells do, and is
        // skipped once they are joined (a facade's columns are mostly such).
        self.first_core.clear();
        for c in 0..grid.cells() {
            let own = grid.range(c);
            let root = find(parent, own.start as u32);
            let whole = own.clone().all(|s| find(parent, s as u32) == root);
            self.first_core
                .push(if whole { own.start as u32 } else { NONE });
        }
        let whole = &self.first_core;
        let run_end = &*run_end;
        grid.for_each_pair(|a, b| {
            let ((ra, ba), (rb, bb)) = (reach[a as usize], reach[b as usize]);
            let gx = (ba[0] - bb[2]).max(bb[0] - ba[2]).max(0.0);
            let gy = (ba[1] - bb[3]).max(bb[1] - ba[3]).max(0.0);
            if gx * gx + gy * gy >= t_sq {
                return;
            }
            let (wa, wb) = (whole[a as usize], whole[b as usize]);
            let both_whole = wa != NONE && wb != NONE;
            if both_whole && find(parent, wa) == find(parent, wb) {
                return;
            }
            // max(t, slope * min(r_i, r_j)) is at most the smaller column's reach.
            let window = ra.min(rb);
            let other = grid.range(b as usize);
            let mut lo = other.start;
            for i in grid.range(a as usize) {
                let zi = zs[i];
                while lo < other.end && zi - zs[lo] >= window {
                    lo += 1;
                }
                let mut j = lo;
                while j < other.end {
                    if zs[j] - zi >= window {
                        break;
                    }
                    if near(i, j) {
                        union(parent, i as u32, j as u32);
                        if both_whole {
                            return;
                        }
                        // The rest of j's run is already j's component.
                        j = run_end[j] as usize;
                    } else {
                        j += 1;
                    }
                }
            }
        });
        // Ring neighbours (candidate indices, input order).
        for &(a, b) in ring_pairs {
            union(&mut self.parent, by_input[a as usize], by_input[b as usize]);
        }
        // Components numbered by their first point in input order.
        let mut next = 0u32;
        for &stored in by_input {
            let s = stored as usize;
            let root = find(&mut self.parent, stored) as usize;
            if self.root_label[root] == 0 {
                next += 1;
                self.root_label[root] = next;
                self.sizes.push(0);
            }
            let label = self.root_label[root];
            self.label[s] = label;
            self.sizes[label as usize] += 1;
        }
        next
    }
}
