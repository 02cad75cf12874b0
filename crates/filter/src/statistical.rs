//! Statistical outlier removal (Open3D's `RemoveStatisticalOutliers`) with an exact
//! k-nearest-neighbour search on a kd-tree, batched per leaf.
//!
//! Why a tree: a LiDAR scan is 100x denser near the sensor than at 50 m, so no single
//! grid cell size suits both. The search is exact and cheaper than one tree query per
//! point because each leaf gathers its candidate leaves once: every point of a leaf
//! with at least k points has its k nearest within the leaf's diagonal, so the leaves
//! within a diagonal of its box hold them all. Each point then only looks at
//! candidates closer than a bound from the triangle inequality: for an
//! already-searched point q of the same leaf, `d_k(p) <= d_k(q) + |p - q|`. It first
//! tries a tighter, unproven limit (the nearest such q's k-th distance, widened by
//! 10 %): if at least k candidates lie within it, they hold the k nearest, which is
//! exact; otherwise it searches again within the proven bound.
//!
//! Distances are computed in f32 (four at a time) and summed in f64. Open3D computes
//! them in f64, so a point's mean distance may differ in the 7th significant digit;
//! the kept set differs only for a point that close to the threshold (a tie).

use lidarflow_cloud::Point;

use crate::is_finite;

/// Fewest points a leaf splits at; leaves also hold at least k points.
const MIN_LEAF_POINTS: usize = 24;

/// Relative slack on the search bounds, far above the rounding of f32 distances
/// (a few 1e-7), so a bound is never below the distance it bounds.
const BOUND_SLACK: f32 = 1e-5;

/// Square of the factor a neighbour's k-th distance is widened by to guess a point's
/// search limit: wide enough that the guess holds k points most of the time, narrow
/// enough to keep few more (measured on the VLP-16 street frames).
const GUESS_WIDEN2: f32 = 1.1 * 1.1;

#[derive(Debug, Clone, Copy)]
struct Entry {
    p: [f32; 3],
    src: u32,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    min: [f32; 3],
    max: [f32; 3],
    start: u32,
    end: u32,
    /// First child (the second is `left + 1`); 0 for a leaf (the root is no child).
    left: u32,
}

/// Scratch of [`statistical`].
#[derive(Debug, Default)]
pub(crate) struct StatisticalScratch {
    entries: Vec<Entry>,
    nodes: Vec<Node>,
    /// Coordinates in tree order, one array per axis.
    xs: Vec<f32>,
    ys: Vec<f32>,
    zs: Vec<f32>,
    stack: Vec<u32>,
    /// Leaves that may hold the neighbours of the current leaf, the leaf first.
    candidates: Vec<u32>,
    /// The candidates' boxes, one array per bound and axis.
    boxes: [Vec<f32>; 6],
    /// Squared distances from the current point to each candidate box.
    box_d2: Vec<f32>,
    /// Squared distances from the current point to one candidate leaf.
    leaf_d2: Vec<f32>,
    /// Squared distances within the bound of the current point.
    near: Vec<f32>,
    /// k-th nearest distance of each searched point of the current leaf.
    own_dk: Vec<f32>,
    /// Squared distances from the current point to the points of its leaf.
    own_d2: Vec<f32>,
    /// k-th nearest distance of the point searched last (a guess for the next leaf).
    last_dk: f32,
    /// Mean k-nearest distance per input point; -1 when not finite.
    mean_m: Vec<f64>,
}

/// Keeps the points whose mean distance to their k nearest (themselves included) is
/// in `(0, mean + std_ratio * std)`, Open3D's rule; returns how many. `k >= 1`.
pub(crate) fn statistical(
    src: &[Point],
    dst: &mut [Point],
    k: usize,
    std_ratio: f32,
    s: &mut StatisticalScratch,
) -> usize {
    s.entries.clear();
    for (i, p) in src.iter().enumerate() {
        if is_finite(p) {
            s.entries.push(Entry {
                p: [p.x, p.y, p.z],
                src: i as u32,
            });
        }
    }
    let n = s.entries.len();
    if n == 0 {
        return 0;
    }
    let k = k.clamp(1, n);
    build(s, k);
    s.mean_m.clear();
    s.mean_m.resize(src.len(), -1.0);
    s.last_dk = f32::INFINITY;
    for leaf in 0..s.nodes.len() {
        if s.nodes[leaf].left == 0 {
            search_leaf(s, leaf, k);
        }
    }
    if n < 2 {
        // Open3D divides 0 by 0 here and keeps nothing; so do we, without the NaN.
        return 0;
    }
    // Open3D: the mean over points with a positive distance, divided by all points with
    // neighbours; the sample standard deviation (n - 1); sums in index order.
    let sum: f64 = s.mean_m.iter().filter(|&&d| d > 0.0).sum();
    let mean = sum / n as f64;
    let squares: f64 = s
        .mean_m
        .iter()
        .filter(|&&d| d > 0.0)
        .map(|&d| (d - mean) * (d - mean))
        .sum();
    let std = (squares / (n - 1) as f64).sqrt();
    let threshold = mean + f64::from(std_ratio) * std;
    let mut out = 0;
    for (p, &d) in src.iter().zip(&s.mean_m) {
        if d > 0.0 && d < threshold {
            dst[out] = *p;
            out += 1;
        }
    }
    out
}

/// Median-split kd-tree over `s.entries` (reordered in place so each node is a range),
/// then the coordinates copied out per axis.
fn build(s: &mut StatisticalScratch, k: usize) {
    let leaf_points = MIN_LEAF_POINTS.max(2 * k);
    s.nodes.clear();
    s.stack.clear();
    s.nodes.push(Node {
        min: [0.0; 3],
        max: [0.0; 3],
        start: 0,
        end: s.entries.len() as u32,
        left: 0,
    });
    s.stack.push(0);
    while let Some(id) = s.stack.pop() {
        let id = id as usize;
        let (start, end) = (s.nodes[id].start as usize, s.nodes[id].end as usize);
        let points = &mut s.entries[start..end];
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for e in points.iter() {
            for a in 0..3 {
                min[a] = min[a].min(e.p[a]);
                max[a] = max[a].max(e.p[a]);
            }
        }
        s.nodes[id].min = min;
        s.nodes[id].max = max;
        // Halves of more than 2k - 1 points keep at least k each. Leaves stay unsorted:
        // sorting them along an axis (to search neighbours in turn) measured slower.
        if points.len() <= leaf_points {
            continue;
        }
        let extent = [max[0] - min[0], max[1] - min[1], max[2] - min[2]];
        let axis = if extent[0] >= extent[1] && extent[0] >= extent[2] {
            0
        } else if extent[1] >= extent[2] {
            1
        } else {
            2
        };
        let half = points.len() / 2;
        points.select_nth_unstable_by(half, |a, b| a.p[axis].total_cmp(&b.p[axis]));
        let left = s.nodes.len() as u32;
        let mid = (start + half) as u32;
        for (lo, hi) in [(start as u32, mid), (mid, end as u32)] {
            s.nodes.push(Node {
                min: [0.0; 3],
                max: [0.0; 3],
                start: lo,
                end: hi,
                left: 0,
            });
        }
        s.nodes[id].left = left;
        s.stack.push(left);
        s.stack.push(left + 1);
    }
    s.xs.clear();
    s.ys.clear();
    s.zs.clear();
    s.xs.extend(s.entries.iter().map(|e| e.p[0]));
    s.ys.extend(s.entries.iter().map(|e| e.p[1]));
    s.zs.extend(s.entries.iter().map(|e| e.p[2]));
}

/// Squared distances from `p` to boxes given as `[min x, min y, min z, max x, max y,
/// max z]` arrays (0 inside), into `out`.
#[inline]
fn box_distances2(p: [f32; 3], boxes: &[Vec<f32>; 6], out: &mut [f32]) {
    let [x0, y0, z0, x1, y1, z1] = boxes;
    let n = out.len();
    let (x0, y0, z0, x1, y1, z1) = (&x0[..n], &y0[..n], &z0[..n], &x1[..n], &y1[..n], &z1[..n]);
    for i in 0..n {
        let dx = (x0[i] - p[0]).max(p[0] - x1[i]).max(0.0);
        let dy = (y0[i] - p[1]).max(p[1] - y1[i]).max(0.0);
        let dz = (z0[i] - p[2]).max(p[2] - z1[i]).max(0.0);
        out[i] = dx * dx + dy * dy + dz * dz;
    }
}

/// Squared distance from `p` to the farthest corner of the box of `node`.
#[inline]
fn far_corner_distance2(p: [f32; 3], node: &Node) -> f32 {
    let mut d2 = 0.0;
    for ((&v, &lo), &hi) in p.iter().zip(&node.min).zip(&node.max) {
        let d = (v - lo).max(hi - v);
        d2 += d * d;
    }
    d2
}

/// Squared gap between two boxes (0 when they touch or overlap).
#[inline]
fn box_gap2(a: &Node, b: &Node) -> f32 {
    let mut d2 = 0.0;
    for axis in 0..3 {
        let gap = (b.min[axis] - a.max[axis])
            .max(a.min[axis] - b.max[axis])
            .max(0.0);
        d2 += gap * gap;
    }
    d2
}

/// Squared distances from `p` to points `range` of the axis arrays, into `out`.
#[inline]
fn distances2(p: [f32; 3], xs: &[f32], ys: &[f32], zs: &[f32], out: &mut [f32]) {
    for (((d2, &x), &y), &z) in out.iter_mut().zip(xs).zip(ys).zip(zs) {
        let (dx, dy, dz) = (x - p[0], y - p[1], z - p[2]);
        *d2 = dx * dx + dy * dy + dz * dz;
    }
}

/// Appends the values of `d2` at most `bound2` to `near[*found..]`.
#[inline]
fn keep_near(d2: &[f32], bound2: f32, near: &mut [f32], found: &mut usize) {
    let mut n = *found;
    for &d in d2 {
        // Branch-free compaction: always store, advance only when near.
        if let Some(slot) = near.get_mut(n) {
            *slot = d;
        }
        n += usize::from(d <= bound2);
    }
    *found = n;
}

/// Moves the values at most `pivot` to the front of `values`; returns how many.
#[inline]
fn partition(values: &mut [f32], pivot: f32) -> usize {
    // Branch-free Lomuto: always swap, advance only past a value at most the pivot
    // (values[..low] <= pivot < values[low..i] holds throughout).
    let mut low = 0;
    for i in 0..values.len() {
        let v = values[i];
        values.swap(low, i);
        low += usize::from(v <= pivot);
    }
    low
}

/// Puts the `r` smallest values of `values` first (`r <= values.len()`), unordered.
#[inline]
fn smallest_first(values: &mut [f32], r: usize) {
    if r == 0 || r >= values.len() {
        return;
    }
    let surplus = values.len() - r;
    if r <= 8 {
        // A few passes of selection sort beat a quickselect on so few.
        for i in 0..r {
            let mut at = i;
            for j in i + 1..values.len() {
                if values[j] < values[at] {
                    at = j;
                }
            }
            values.swap(i, at);
        }
    } else if surplus <= 8 {
        for end in (r..values.len()).rev() {
            let mut at = 0;
            for j in 1..=end {
                if values[j] > values[at] {
                    at = j;
                }
            }
            values.swap(end, at);
        }
    } else {
        values.select_nth_unstable_by(r - 1, f32::total_cmp);
    }
}

/// Sum of the square roots (in f64) of `values`, in four running sums (so the square
/// roots overlap instead of waiting on one chain of additions).
#[inline]
fn sqrt_sum(values: &[f32]) -> f64 {
    let mut acc = [0.0f64; 4];
    let mut chunks = values.chunks_exact(4);
    for c in &mut chunks {
        for l in 0..4 {
            acc[l] += f64::from(c[l]).sqrt();
        }
    }
    for (l, &v) in chunks.remainder().iter().enumerate() {
        acc[l] += f64::from(v).sqrt();
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

/// Sum of the square roots of the k smallest of `values` (`values.len() >= k >= 1`)
/// and the k-th smallest, reordering `values`. `guess` is a value likely near the k-th
/// smallest, used as the first pivot.
#[inline]
fn k_smallest(values: &mut [f32], k: usize, guess: f32) -> (f64, f32) {
    let below = partition(values, guess);
    if below >= k {
        smallest_first(&mut values[..below], k);
    } else {
        smallest_first(&mut values[below..], k - below);
    }
    let nearest = &values[..k];
    let sum = sqrt_sum(nearest);
    let kth = nearest.iter().fold(0.0f32, |a, &b| a.max(b));
    (sum, kth)
}

/// Puts the squared distances from `p` at most `limit2` into `s.near` (its own leaf's,
/// `s.own_d2[..own]`, then the candidate leaves whose box is that near); returns how many.
#[inline]
fn gather(s: &mut StatisticalScratch, p: [f32; 3], own: usize, limit2: f32) -> usize {
    let mut found = 0;
    keep_near(&s.own_d2[..own], limit2, &mut s.near, &mut found);
    for (&c, &box_d2) in s.candidates.iter().zip(&s.box_d2).skip(1) {
        if box_d2 > limit2 {
            continue;
        }
        let c = &s.nodes[c as usize];
        let range = c.start as usize..c.end as usize;
        let d2 = &mut s.leaf_d2[..range.len()];
        distances2(
            p,
            &s.xs[range.clone()],
            &s.ys[range.clone()],
            &s.zs[range],
            d2,
        );
        keep_near(d2, limit2, &mut s.near, &mut found);
    }
    found
}

/// Index and value of the first smallest of `d2` (no NaN), or `None` when empty: the
/// minimum in independent lanes (vectorised), then its first position.
#[inline]
fn nearest_of(d2: &[f32]) -> Option<(usize, f32)> {
    let mut acc = [f32::INFINITY; 8];
    let mut chunks = d2.chunks_exact(8);
    for c in &mut chunks {
        for l in 0..8 {
            acc[l] = if c[l] < acc[l] { c[l] } else { acc[l] };
        }
    }
    for (l, &v) in chunks.remainder().iter().enumerate() {
        acc[l] = if v < acc[l] { v } else { acc[l] };
    }
    let m = acc
        .iter()
        .fold(f32::INFINITY, |m, &v| if v < m { v } else { m });
    d2.iter().position(|&v| v == m).map(|u| (u, m))
}

/// Mean k-nearest distances of the points of one leaf.
fn search_leaf(s: &mut StatisticalScratch, leaf: usize, k: usize) {
    let node = s.nodes[leaf];
    // Every point of the leaf has its k nearest within the leaf's diagonal (the leaf
    // holds at least k points), so only leaves that near its box can hold them.
    let diagonal2 = far_corner_distance2(node.min, &node);
    let reach2 = diagonal2 * (1.0 + BOUND_SLACK) + f32::MIN_POSITIVE;
    s.candidates.clear();
    s.candidates.push(leaf as u32);
    s.stack.clear();
    s.stack.push(0);
    let mut total = 0;
    while let Some(id) = s.stack.pop() {
        let other = &s.nodes[id as usize];
        if box_gap2(other, &node) > reach2 {
            continue;
        }
        if other.left == 0 {
            total += (other.end - other.start) as usize;
            if id as usize != leaf {
                s.candidates.push(id);
            }
        } else {
            s.stack.push(other.left);
            s.stack.push(other.left + 1);
        }
    }
    if s.near.len() < total {
        s.near.resize(total, 0.0);
    }
    let own = node.start as usize..node.end as usize;
    let m = own.len();
    if s.own_dk.len() < m {
        s.own_dk.resize(m, 0.0);
        s.own_d2.resize(m, 0.0);
    }
    let mut widest = 0;
    for b in &mut s.boxes {
        b.clear();
    }
    for &c in &s.candidates {
        let c = &s.nodes[c as usize];
        widest = widest.max((c.end - c.start) as usize);
        for a in 0..3 {
            s.boxes[a].push(c.min[a]);
            s.boxes[3 + a].push(c.max[a]);
        }
    }
    if s.leaf_d2.len() < widest {
        s.leaf_d2.resize(widest, 0.0);
    }
    s.box_d2.clear();
    s.box_d2.resize(s.candidates.len(), 0.0);
    for t in 0..m {
        let j = own.start + t;
        let p = [s.xs[j], s.ys[j], s.zs[j]];
        let own_d2 = &mut s.own_d2[..m];
        distances2(
            p,
            &s.xs[own.clone()],
            &s.ys[own.clone()],
            &s.zs[own.clone()],
            own_d2,
        );
        // The nearest already-searched point q of the leaf bounds p's k-th distance;
        // q's own k-th distance is a good guess of p's.
        let mut bound2 = far_corner_distance2(p, &node);
        // Without one (the leaf's first point), the last point searched gives a guess.
        let mut guess2 = bound2.min(s.last_dk * s.last_dk);
        if let Some((u, d2)) = nearest_of(&own_d2[..t]) {
            let chained = s.own_dk[u] + d2.sqrt();
            bound2 = bound2.min(chained * chained);
            guess2 = s.own_dk[u] * s.own_dk[u];
        }
        let bound2 = bound2 * (1.0 + BOUND_SLACK) + f32::MIN_POSITIVE;
        // First try a tighter, unproven limit: q's k-th distance widened a little. Every
        // candidate within it is kept, so when at least k are, the k nearest are among
        // them; otherwise search again within the proven bound.
        let try2 = (guess2 * GUESS_WIDEN2).min(bound2);
        box_distances2(p, &s.boxes, &mut s.box_d2);
        let mut found = gather(s, p, m, try2);
        if found < k && try2 < bound2 {
            found = gather(s, p, m, bound2);
        }
        if found < k {
            // Unreachable (the bound holds at least the leaf's own k points); stay exact
            // anyway by looking at every point.
            found = s.xs.len();
            if s.near.len() < found {
                s.near.resize(found, 0.0);
            }
            distances2(p, &s.xs, &s.ys, &s.zs, &mut s.near[..found]);
        }
        let (sum, kth2) = k_smallest(&mut s.near[..found], k, guess2);
        // Open3D: the mean of the k distances (sqrt of each squared distance).
        s.mean_m[s.entries[j].src as usize] = sum / k as f64;
        s.own_dk[t] = kth2.sqrt();
        s.last_dk = s.own_dk[t];
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn run(src: &[Point], k: usize, std_ratio: f32) -> Vec<Point> {
        let mut dst = vec![Point::default(); src.len()];
        let n = statistical(
            src,
            &mut dst,
            k,
            std_ratio,
            &mut StatisticalScratch::default(),
        );
        dst.truncate(n);
        dst
    }

    fn line(xs: &[f32]) -> Vec<Point> {
        xs.iter().map(|&x| Point::at(x, 0.0, 0.0)).collect()
    }

    #[test]
    fn matches_open3d_on_a_hand_made_line() {
        // Open3D 0.20 remove_statistical_outlier(nb_neighbors=2, std_ratio=1) keeps
        // [0, 1, 2]: means 0.5, 0.5, 1, 3.5 (self and nearest), mean 1.375, sample std
        // 1.436, threshold 2.81. With nb_neighbors=1 it keeps nothing.
        let src = line(&[0.0, 1.0, 3.0, 10.0]);
        assert_eq!(run(&src, 2, 1.0), src[..3].to_vec());
        assert!(run(&src, 1, 1.0).is_empty());
        // Ratio 0.1: threshold 1.375 + 0.144 = 1.52, still above 1 (point 2).
        assert_eq!(run(&src, 2, 0.1), src[..3].to_vec());
        // Ratio 1.6 tells the sample std (Open3D's) from the population std: 1.375 +
        // 1.6 * 1.436 = 3.67 keeps point 3 (mean 3.5), 1.375 + 1.6 * 1.244 = 3.36 would
        // drop it.
        assert_eq!(run(&src, 2, 1.6), src);
    }

    #[test]
    fn mean_distances_equal_a_brute_force_search_on_uneven_density() {
        // Blobs of very different densities and sparse points: a point's k-th distance
        // often differs from its neighbour's, so the guessed limit both holds and
        // misses (then the proven bound, or in the sparse points all points, decide).
        let mut seed = 3u64;
        let mut unit = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        let mut src = Vec::new();
        for (centre, spread, count) in [
            ([4.0f32, 1.0, -1.5], 0.3f32, 900),
            ([6.0, -2.0, -1.0], 1.5, 600),
            ([3.0, 3.0, 0.5], 0.05, 300),
            ([0.0, 0.0, 0.0], 8.0, 150),
        ] {
            for _ in 0..count {
                let (a, b, c) = (unit(), unit(), unit());
                src.push(Point::at(
                    centre[0] + a * spread,
                    centre[1] + b * spread,
                    centre[2] + c * spread * 0.2,
                ));
            }
        }
        for k in [1, 2, 7, 20, 45] {
            let mut s = StatisticalScratch::default();
            let mut dst = vec![Point::default(); src.len()];
            statistical(&src, &mut dst, k, 2.0, &mut s);
            for (i, p) in src.iter().enumerate() {
                let mut d: Vec<f64> = src
                    .iter()
                    .map(|q| {
                        let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                        f64::from(dx * dx + dy * dy + dz * dz).sqrt()
                    })
                    .collect();
                d.sort_unstable_by(f64::total_cmp);
                let want = d[..k].iter().sum::<f64>() / k as f64;
                let got = s.mean_m[i];
                assert!(
                    (got - want).abs() <= 1e-9 * want.max(1.0),
                    "k {k} point {i}: {got} vs brute force {want}"
                );
            }
        }
    }

    #[test]
    fn degenerate_clouds_keep_nothing_as_in_open3d() {
        assert!(run(&[], 5, 2.0).is_empty());
        assert!(run(&[Point::at(1.0, 2.0, 3.0)], 5, 2.0).is_empty());
        // All equal: every mean distance is 0, and Open3D keeps only positive ones.
        assert!(run(&vec![Point::at(1.0, 1.0, 1.0); 30], 5, 2.0).is_empty());
        assert!(run(
            &[
                Point::at(f32::NAN, 0.0, 0.0),
                Point::at(f32::INFINITY, 0.0, 0.0)
            ],
            2,
            2.0
        )
        .is_empty());
    }

    #[test]
    fn fewer_points_than_k_use_all_of_them() {
        // k = 20 on 3 points: each mean is over the 3 (Open3D returns what it finds).
        let src = line(&[0.0, 1.0, 2.0]);
        // Means: (0 + 1 + 2) / 3 = 1, (0 + 1 + 1) / 3 = 0.667, 1; threshold with ratio 1:
        // 0.889 + 0.192 = 1.08: all kept.
        assert_eq!(run(&src, 20, 1.0), src);
    }

    #[test]
    fn an_isolated_point_is_removed_and_nan_ignored() {
        let mut src: Vec<Point> = (0..200)
            .map(|i| Point::at((i % 20) as f32 * 0.1, (i / 20) as f32 * 0.1, 0.0))
            .collect();
        src.push(Point::at(50.0, 50.0, 50.0));
        src.insert(17, Point::at(f32::NAN, 0.0, 0.0));
        let out = run(&src, 8, 2.0);
        assert!(out.iter().all(|p| p.x < 10.0 && p.x.is_finite()));
        assert!(out.len() >= 190, "{}", out.len());
    }
}
