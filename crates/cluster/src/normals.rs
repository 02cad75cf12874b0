//! Surface normals by PCA of each point's neighbourhood, oriented toward the sensor.

use lidarflow_cloud::Point;

use crate::cells::CellGrid;

/// Neighbours a normal needs, the point itself included: three points span a plane.
pub const MIN_NORMAL_NEIGHBOURS: usize = 3;

/// Why [`estimate_normals`] refused its input.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum NormalError {
    /// `k` is below [`MIN_NORMAL_NEIGHBOURS`].
    #[error("k = {k} neighbours cannot span a plane: need at least {MIN_NORMAL_NEIGHBOURS}")]
    TooFewNeighbours {
        /// Value given.
        k: usize,
    },
    /// The search radius is not a finite positive length.
    #[error("radius_m = {radius_m} must be finite and > 0")]
    Radius {
        /// Value given, metres.
        radius_m: f32,
    },
    /// `normals` is shorter than `points`.
    #[error("normals holds {got} entries but there are {needed} points")]
    OutputTooShort {
        /// Points given.
        needed: usize,
        /// Length of `normals`.
        got: usize,
    },
    /// More points than a u32 index addresses.
    #[error("{len} points exceed the {} a frame may hold", u32::MAX - 1)]
    TooManyPoints {
        /// Points given.
        len: usize,
    },
}

/// What [`estimate_normals`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct NormalResult {
    /// Points that got a unit normal.
    pub estimated: usize,
    /// Finite points with fewer than [`MIN_NORMAL_NEIGHBOURS`] neighbours (themselves
    /// included) within the radius, or whose neighbours all coincide: normal [0, 0, 0].
    pub too_few_neighbours: usize,
    /// Points with a NaN or infinite coordinate: normal [0, 0, 0], and never anyone's
    /// neighbour.
    pub invalid_points: usize,
}

/// Grid levels of the neighbour search, finest first: cells of radius / 2^(LEVELS-1),
/// ..., radius / 2, radius. A point's neighbours are searched in the 27 cells around
/// it at the finest level where that is provably complete (at least k points closer
/// than the cell size), so dense surfaces scan few candidates and sparse points end at
/// the radius-sized cells. Four levels: the ring-1 block of the level that succeeds
/// holds at most ~12 k points on a surface (its cell is at most twice the k-th
/// neighbour distance), whatever the density.
pub const NORMAL_GRID_LEVELS: usize = 4;

/// Square of the factor the previous query's k-th distance is widened by to guess the
/// current one's selection limit: adjacent queries' k-th distances are mostly within
/// 10 % of each other, and a miss only costs selecting among all inside candidates.
const GUESS_WIDEN_SQ: f32 = 1.1 * 1.1;

/// Reusable buffers of [`estimate_normals`]; no allocation once they have seen a
/// frame at least as large.
#[derive(Debug, Default, Clone)]
pub struct NormalWorkspace {
    xyz: Vec<[f32; 3]>,
    index: Vec<u32>,
    grids: [CellGrid; NORMAL_GRID_LEVELS],
    /// Per finite point: still waiting for its neighbourhood.
    pending: Vec<bool>,
    /// Squared distances of one query to its candidates.
    dist: Vec<f32>,
    /// Neighbours of one query: squared distance bits above the stored index (sorting
    /// the u64 sorts by distance, ties by index).
    near: Vec<u64>,
    /// Squared k-th neighbour distance of the last query that had k neighbours.
    last_kth_sq: f32,
}

impl NormalWorkspace {
    /// Empty buffers; they grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Writes a unit normal for each point into `normals[..points.len()]`: the direction
/// of least variance (smallest eigenvector of the covariance) of the up to `k` nearest
/// points closer than `radius_m` (the point itself included; Open3D's
/// `KDTreeSearchParamHybrid(radius, max_nn)`), flipped to face the sensor origin
/// (`n · (0 − p) ≥ 0`). Points with too few neighbours and non-finite points get
/// `[0, 0, 0]` (never NaN); see [`NormalResult`]. Every point takes part, whatever its
/// label. The neighbour search is exact (see [`NORMAL_GRID_LEVELS`]); ties at the
/// k-th distance may pick a different point than a k-d tree would.
pub fn estimate_normals(
    points: &[Point],
    k: usize,
    radius_m: f32,
    normals: &mut [[f32; 3]],
    ws: &mut NormalWorkspace,
) -> Result<NormalResult, NormalError> {
    if k < MIN_NORMAL_NEIGHBOURS {
        return Err(NormalError::TooFewNeighbours { k });
    }
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(NormalError::Radius { radius_m });
    }
    if normals.len() < points.len() {
        return Err(NormalError::OutputTooShort {
            needed: points.len(),
            got: normals.len(),
        });
    }
    if points.len() >= u32::MAX as usize {
        return Err(NormalError::TooManyPoints { len: points.len() });
    }
    let mut result = NormalResult::default();
    ws.xyz.clear();
    ws.index.clear();
    for (i, p) in points.iter().enumerate() {
        normals[i] = [0.0; 3];
        if p.x.is_finite() && p.y.is_finite() && p.z.is_finite() {
            ws.xyz.push([p.x, p.y, p.z]);
            ws.index.push(i as u32);
        } else {
            result.invalid_points += 1;
        }
    }
    ws.pending.clear();
    ws.pending.resize(ws.xyz.len(), true);
    ws.last_kth_sq = f32::INFINITY;
    let radius_sq = radius_m * radius_m;
    let mut waiting = ws.xyz.len();
    for level in 0..NORMAL_GRID_LEVELS {
        if waiting == 0 {
            break;
        }
        let last = level + 1 == NORMAL_GRID_LEVELS;
        let cell_m = radius_m / (1u32 << (NORMAL_GRID_LEVELS - 1 - level)) as f32;
        // Points outside the 27 cells around a query are at least one cell size away:
        // the candidates closer than `bound` are complete. The last level's cell is the
        // radius, so there every neighbour is a candidate.
        let bound_sq = if last { radius_sq } else { cell_m * cell_m };
        // One comparison for both: "< radius²" at the last level, "<= cell²" below it.
        let inside_below = if last { bound_sq } else { bound_sq.next_up() };
        let grid = &mut ws.grids[level];
        grid.build_plain(&ws.xyz, cell_m);
        let grid = &ws.grids[level];
        // The 3 x 3 x 3 cells around a query cell are 9 runs of stored points, one per
        // neighbour row (cells x-1..=x+1 are adjacent in storage), found by sweeping
        // the 9 neighbour rows of each row alongside it: 9 hash lookups per row.
        let mut sweeps = [(0u32, 0u32, 0i64, 0i64); 9];
        let mut block = [(0u32, 0u32, [f32::NEG_INFINITY; 3], [f32::INFINITY; 3]); 9];
        for &(row, first, end) in grid.rows() {
            let (y, z) = CellGrid::row_yz(row);
            let mut rows = 0;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    if let Some(r) = grid.row_at(y + dy, z + dz) {
                        let (_, f2, e2) = grid.rows()[r];
                        sweeps[rows] = (f2, e2, y + dy, z + dz);
                        rows += 1;
                    }
                }
            }
            for c in first as usize..end as usize {
                let own = grid.range(c);
                if !own.clone().any(|s| ws.pending[grid.source[s] as usize]) {
                    continue;
                }
                let x = grid.cell_x(c);
                let (mut runs, mut most) = (0, 0);
                for (cursor, end2, y2, z2) in sweeps[..rows].iter_mut() {
                    while *cursor < *end2 && grid.cell_x(*cursor as usize) < x - 1 {
                        *cursor += 1;
                    }
                    let mut last = *cursor;
                    while last < *end2 && grid.cell_x(last as usize) <= x + 1 {
                        last += 1;
                    }
                    if last == *cursor {
                        continue;
                    }
                    let span = grid.span(*cursor as usize, last as usize);
                    let (x_lo, x_hi) = (
                        grid.cell_x(*cursor as usize),
                        grid.cell_x(last as usize - 1),
                    );
                    let (lo, hi) = grid
                        .span_box(x_lo, x_hi, *y2, *z2)
                        .unwrap_or(([f32::NEG_INFINITY; 3], [f32::INFINITY; 3]));
                    most += span.len();
                    block[runs] = (span.start as u32, span.end as u32, lo, hi);
                    runs += 1;
                }
                if !last && most < k {
                    continue; // fewer than k candidates: no query here can finish
                }
                if ws.dist.len() < most {
                    ws.dist.resize(most, 0.0);
                }
                for s in own {
                    let source = grid.source[s] as usize;
                    if !ws.pending[source] {
                        continue;
                    }
                    let p = [grid.xs[s], grid.ys[s], grid.zs[s]];
                    let is_inside = |d2: f32| d2 < inside_below;
                    let reaches = |bmin: [f32; 3], bmax: [f32; 3]| {
                        let mut gap_sq = 0.0f32;
                        for a in 0..3 {
                            let g = (bmin[a] - p[a]).max(p[a] - bmax[a]).max(0.0);
                            gap_sq += g * g;
                        }
                        gap_sq <= bound_sq
                    };
                    // The previous query's k-th distance, widened, as a tighter unproven
                    // limit: when at least k candidates are inside both, the k smallest
                    // keys are among them (every key within it sorts before every
                    // key beyond it), so the selection runs on fewer keys.
                    let try_sq = ws.last_kth_sq * GUESS_WIDEN_SQ;
                    // Pass 1 (vectorised): distances to the runs that reach within the
                    // bound, how many are inside it, and how many also within `try_sq`.
                    let dist = &mut ws.dist;
                    let (mut m, mut inside, mut within, mut reached) =
                        (0usize, 0usize, 0usize, 0u32);
                    for (r, &(lo, hi, bmin, bmax)) in block[..runs].iter().enumerate() {
                        if !reaches(bmin, bmax) {
                            continue;
                        }
                        reached |= 1 << r;
                        let (lo, hi) = (lo as usize, hi as usize);
                        let out = &mut dist[m..m + (hi - lo)];
                        let xs = &grid.xs[lo..hi];
                        let ys = &grid.ys[lo..hi];
                        let zs = &grid.zs[lo..hi];
                        for (d, ((&x, &y), &z)) in out.iter_mut().zip(xs.iter().zip(ys).zip(zs)) {
                            let (dx, dy, dz) = (x - p[0], y - p[1], z - p[2]);
                            let d2 = dx * dx + dy * dy + dz * dz;
                            *d = d2;
                            inside += usize::from(is_inside(d2));
                            within += usize::from(is_inside(d2) & (d2 <= try_sq));
                        }
                        m += hi - lo;
                    }
                    if !last && inside < k {
                        continue; // not provably complete here: try the next level
                    }
                    ws.pending[source] = false;
                    waiting -= 1;
                    let limit_sq = if within >= k { try_sq } else { f32::INFINITY };
                    let keep = |d2: f32| is_inside(d2) & (d2 <= limit_sq);
                    // Pass 2 (branch-free): the kept candidates as sortable keys.
                    if ws.near.len() < m {
                        ws.near.resize(m, 0);
                    }
                    let near = &mut ws.near;
                    let (mut m, mut found) = (0usize, 0usize);
                    for (r, &(lo, hi, _, _)) in block[..runs].iter().enumerate() {
                        if reached & (1 << r) == 0 {
                            continue;
                        }
                        let len = (hi - lo) as usize;
                        for (o, &d2) in dist[m..m + len].iter().enumerate() {
                            near[found] =
                                (u64::from(d2.to_bits()) << 32) | (u64::from(lo) + o as u64);
                            found += usize::from(keep(d2));
                        }
                        m += len;
                    }
                    let near = &mut near[..found];
                    let near = if near.len() > k {
                        smallest_first(near, k);
                        &near[..k]
                    } else {
                        &near[..]
                    };
                    if near.len() == k {
                        let kth = near.iter().fold(0u64, |a, &b| a.max(b));
                        ws.last_kth_sq = f32::from_bits((kth >> 32) as u32);
                    }
                    let normal = if near.len() >= MIN_NORMAL_NEIGHBOURS {
                        plane_normal(grid, near, p)
                    } else {
                        None
                    };
                    let target = ws.index[source] as usize;
                    match normal {
                        Some(n) => {
                            normals[target] = n;
                            result.estimated += 1;
                        }
                        None => result.too_few_neighbours += 1,
                    }
                }
            }
        }
    }
    Ok(result)
}

/// Moves the `k` smallest of the distinct `keys` (0 < k < len) to the front, in any
/// order: Hoare quickselect with a median-of-three pivot, which on the short slices
/// here (tens of keys) is several times cheaper than the general `select_nth_unstable`;
/// long slices go to the latter (guaranteed O(n)).
fn smallest_first(keys: &mut [u64], k: usize) {
    if keys.len() > 256 {
        keys.select_nth_unstable(k - 1);
        return;
    }
    let (mut lo, mut hi) = (0usize, keys.len() - 1);
    // Invariant: the k smallest lie in keys[..=hi], and keys[..lo] are all among them.
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        let (a, b, c) = (keys[lo], keys[mid], keys[hi]);
        let pivot = a.max(b).min(a.min(b).max(c));
        let (mut i, mut j) = (lo, hi);
        loop {
            while keys[i] < pivot {
                i += 1;
            }
            while keys[j] > pivot {
                j -= 1;
            }
            if i >= j {
                break;
            }
            keys.swap(i, j);
            i += 1;
            j -= 1;
        }
        // keys[lo..=j] <= pivot <= keys[j + 1..=hi].
        if k - 1 <= j {
            hi = j;
        } else {
            lo = j + 1;
        }
    }
}

/// The unit normal of the neighbourhood `near` (stored indices into `grid`) facing the
/// origin from `p`, or `None` when the neighbours coincide.
fn plane_normal(grid: &CellGrid, near: &[u64], p: [f32; 3]) -> Option<[f32; 3]> {
    // Covariance in f64 about the neighbourhood mean, coordinates relative to p.
    let (mut sx, mut sy, mut sz) = (0.0f64, 0.0, 0.0);
    for &key in near {
        let j = key as u32 as usize;
        sx += f64::from(grid.xs[j] - p[0]);
        sy += f64::from(grid.ys[j] - p[1]);
        sz += f64::from(grid.zs[j] - p[2]);
    }
    let inv = 1.0 / near.len() as f64;
    let mean = [sx * inv, sy * inv, sz * inv];
    let mut a = [[0.0f64; 3]; 3];
    for &key in near {
        let j = key as u32 as usize;
        let d = [
            f64::from(grid.xs[j] - p[0]) - mean[0],
            f64::from(grid.ys[j] - p[1]) - mean[1],
            f64::from(grid.zs[j] - p[2]) - mean[2],
        ];
        for r in 0..3 {
            for c in r..3 {
                a[r][c] += d[r] * d[c];
            }
        }
    }
    a[1][0] = a[0][1];
    a[2][0] = a[0][2];
    a[2][1] = a[1][2];
    let n = smallest_eigenvector(a)?;
    // Face the sensor: n · (origin − p) >= 0.
    let toward = -(n[0] * f64::from(p[0]) + n[1] * f64::from(p[1]) + n[2] * f64::from(p[2]));
    let sign = if toward < 0.0 { -1.0 } else { 1.0 };
    Some(n.map(|v| (v * sign) as f32))
}

/// Unit eigenvector of the smallest eigenvalue of the symmetric positive semi-definite
/// `a`, or `None` when `a` is zero. Eigenvalues in closed form (Smith, "Eigenvalues of
/// a symmetric 3 x 3 matrix", CACM 4(4), 1961); the eigenvector is the largest cross
/// product of two rows of `a − λI` (orthogonal to both, so in its null space).
fn smallest_eigenvector(a: [[f64; 3]; 3]) -> Option<[f64; 3]> {
    let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    if scale.is_nan() || scale <= 0.0 || scale.is_infinite() {
        return None;
    }
    let a = a.map(|row| row.map(|v| v / scale));
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    let p1 = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let p2 = (a[0][0] - q).powi(2) + (a[1][1] - q).powi(2) + (a[2][2] - q).powi(2) + 2.0 * p1;
    if p2 <= 1e-30 {
        // Isotropic: every direction is an eigenvector.
        return Some([0.0, 0.0, 1.0]);
    }
    let p = (p2 / 6.0).sqrt();
    let b = [
        [(a[0][0] - q) / p, a[0][1] / p, a[0][2] / p],
        [a[1][0] / p, (a[1][1] - q) / p, a[1][2] / p],
        [a[2][0] / p, a[2][1] / p, (a[2][2] - q) / p],
    ];
    let det_b = b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[2][1])
        - b[0][1] * (b[1][0] * b[2][2] - b[1][2] * b[2][0])
        + b[0][2] * (b[1][0] * b[2][1] - b[1][1] * b[2][0]);
    let phi = (det_b / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    // Smallest of q + 2p cos(φ + 2πk/3).
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let m = [
        [a[0][0] - lambda, a[0][1], a[0][2]],
        [a[1][0], a[1][1] - lambda, a[1][2]],
        [a[2][0], a[2][1], a[2][2] - lambda],
    ];
    let candidates = [cross(m[0], m[1]), cross(m[0], m[2]), cross(m[1], m[2])];
    let (best, best_sq) = candidates
        .iter()
        .map(|v| (*v, dot(*v, *v)))
        .fold(([0.0; 3], 0.0), |acc, c| if c.1 > acc.1 { c } else { acc });
    let row_sq = m.iter().map(|r| dot(*r, *r)).fold(0.0f64, f64::max);
    if best_sq > 1e-24 * row_sq * row_sq && best_sq > 0.0 {
        return Some(best.map(|v| v / best_sq.sqrt()));
    }
    // The two smallest eigenvalues coincide (collinear neighbours): `a − λI` has rank
    // one, its rows all along the line; any direction orthogonal to it will do.
    let line = *m
        .iter()
        .max_by(|x, y| dot(**x, **x).total_cmp(&dot(**y, **y)))?;
    let axis = if line[0].abs() <= line[1].abs() && line[0].abs() <= line[2].abs() {
        [1.0, 0.0, 0.0]
    } else if line[1].abs() <= line[2].abs() {
        [0.0, 1.0, 0.0]
    } else {
        [0.0, 0.0, 1.0]
    };
    let n = cross(line, axis);
    let len = dot(n, n).sqrt();
    (len > 0.0).then(|| n.map(|v| v / len))
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u64) -> f32 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    #[test]
    fn smallest_first_selects_the_k_smallest() {
        let mut seed = 9u64;
        for len in [2usize, 3, 5, 17, 40, 100, 300] {
            for k in [1, len / 2, len - 1] {
                if k == 0 || k >= len {
                    continue;
                }
                let mut keys: Vec<u64> = (0..len as u64)
                    .map(|i| {
                        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                        (seed >> 40) << 20 | i
                    })
                    .collect();
                let mut sorted = keys.clone();
                sorted.sort_unstable();
                smallest_first(&mut keys, k);
                let mut front = keys[..k].to_vec();
                front.sort_unstable();
                assert_eq!(front, sorted[..k], "len {len} k {k}");
            }
        }
    }

    #[test]
    fn smallest_eigenvector_of_diagonal_matrices() {
        let n = smallest_eigenvector([[3.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 2.0]]);
        let n = n.unwrap();
        assert!((n[1].abs() - 1.0).abs() < 1e-9, "{n:?}");
        assert_eq!(smallest_eigenvector([[0.0; 3]; 3]), None);
        // Rank one (a line along x): a unit normal orthogonal to x.
        let n = smallest_eigenvector([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]).unwrap();
        assert!(n[0].abs() < 1e-9 && (dot(n, n) - 1.0).abs() < 1e-9, "{n:?}");
    }

    #[test]
    fn a_tilted_plane_gets_its_normal_facing_the_sensor() {
        // Plane through (5, 0, -1) with normal (0.3, 0.1, 1) normalised, sampled randomly.
        let normal = {
            let v = [0.3f32, 0.1, 1.0];
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            v.map(|c| c / l)
        };
        let (u, w) = ([1.0f32, 0.0, -0.3], [0.0f32, 1.0, -0.1]);
        let mut seed = 3;
        let pts: Vec<Point> = (0..2000)
            .map(|_| {
                let (a, b) = (lcg(&mut seed) * 4.0, lcg(&mut seed) * 4.0);
                Point::at(
                    5.0 + a * u[0] + b * w[0],
                    a * u[1] + b * w[1],
                    -1.0 + a * u[2] + b * w[2],
                )
            })
            .collect();
        let mut normals = vec![[9.0; 3]; pts.len()];
        let r = estimate_normals(&pts, 20, 1.0, &mut normals, &mut NormalWorkspace::new()).unwrap();
        assert_eq!(r.estimated + r.too_few_neighbours, pts.len());
        assert!(r.estimated > 1990, "{r:?}");
        for (p, n) in pts.iter().zip(&normals) {
            if *n == [0.0; 3] {
                continue;
            }
            let along = n[0] * normal[0] + n[1] * normal[1] + n[2] * normal[2];
            assert!(along.abs() > 0.9999, "{n:?}");
            // Toward the origin.
            assert!(n[0] * -p.x + n[1] * -p.y + n[2] * -p.z >= 0.0);
        }
    }

    #[test]
    fn a_sphere_around_the_sensor_gets_inward_radial_normals() {
        let mut seed = 11;
        let radius = 10.0f32;
        let pts: Vec<Point> = (0..5000)
            .map(|_| loop {
                let v = [lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)];
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                if l > 0.1 && l <= 1.0 {
                    break Point::at(
                        v[0] / l * radius,
                        v[1] / l * radius,
                        v[2] / l * radius + 0.0,
                    );
                }
            })
            .collect();
        let mut normals = vec![[0.0; 3]; pts.len()];
        let r = estimate_normals(&pts, 30, 2.0, &mut normals, &mut NormalWorkspace::new()).unwrap();
        assert_eq!(r.estimated, pts.len());
        for (p, n) in pts.iter().zip(&normals) {
            let inward = [-p.x / radius, -p.y / radius, -p.z / radius];
            let cos = n[0] * inward[0] + n[1] * inward[1] + n[2] * inward[2];
            // A 30-point patch of a 10 m sphere bends ~3° at most.
            assert!(cos > 0.995, "{p:?} {n:?}");
        }
    }

    #[test]
    fn sparse_nan_and_equal_points_get_zero_normals() {
        let mut pts = vec![Point::at(0.0, 0.0, 0.0), Point::at(50.0, 0.0, 0.0)];
        pts.push(Point::at(f32::NAN, 1.0, 1.0));
        pts.push(Point::at(1.0, f32::INFINITY, 1.0));
        pts.extend(std::iter::repeat_n(Point::at(3.0, 3.0, 3.0), 5));
        let mut normals = vec![[1.0; 3]; pts.len()];
        let r = estimate_normals(&pts, 10, 0.5, &mut normals, &mut NormalWorkspace::new()).unwrap();
        assert_eq!(
            r,
            NormalResult {
                estimated: 0,
                too_few_neighbours: 7,
                invalid_points: 2
            }
        );
        assert!(normals.iter().all(|n| *n == [0.0; 3]));
        assert_eq!(
            estimate_normals(&[], 10, 0.5, &mut [], &mut NormalWorkspace::new()).unwrap(),
            NormalResult::default()
        );
    }

    /// Normal from the brute-force hybrid search: the up to `k` nearest by (squared f32
    /// distance, then input index) closer than `radius_m`, PCA as `plane_normal`.
    fn brute_force_normal(pts: &[Point], i: usize, k: usize, radius_m: f32) -> [f32; 3] {
        let p = [pts[i].x, pts[i].y, pts[i].z];
        let mut near: Vec<(u32, usize)> = pts
            .iter()
            .enumerate()
            .filter_map(|(j, q)| {
                let (dx, dy, dz) = (q.x - p[0], q.y - p[1], q.z - p[2]);
                let d2 = dx * dx + dy * dy + dz * dz;
                (d2 < radius_m * radius_m).then_some((d2.to_bits(), j))
            })
            .collect();
        near.sort_unstable();
        near.truncate(k);
        if near.len() < MIN_NORMAL_NEIGHBOURS {
            return [0.0; 3];
        }
        let mut grid = CellGrid::default();
        let xyz: Vec<[f32; 3]> = near
            .iter()
            .map(|&(_, j)| [pts[j].x, pts[j].y, pts[j].z])
            .collect();
        grid.build_plain(&xyz, radius_m);
        let keys: Vec<u64> = (0..xyz.len() as u64).collect();
        plane_normal(&grid, &keys, p).unwrap_or([0.0; 3])
    }

    #[test]
    fn normals_equal_a_brute_force_search_on_uneven_density() {
        // Flat blobs of very different densities plus sparse points: adjacent queries'
        // k-th distances differ, so the guessed selection limit both holds and misses.
        let mut seed = 5u64;
        let mut pts = Vec::new();
        for (centre, spread, count) in [
            ([4.0f32, 1.0, -1.5], 0.3f32, 900),
            ([6.0, -2.0, -1.0], 1.5, 600),
            ([3.0, 3.0, 0.5], 0.08, 300),
            ([0.0, 0.0, 0.0], 6.0, 200),
        ] {
            for _ in 0..count {
                let (a, b, c) = (lcg(&mut seed), lcg(&mut seed), lcg(&mut seed));
                pts.push(Point::at(
                    centre[0] + a * spread,
                    centre[1] + b * spread,
                    centre[2] + c * spread * 0.1 + 0.2 * a * spread,
                ));
            }
        }
        let (k, radius_m) = (12, 0.8);
        let mut normals = vec![[0.0; 3]; pts.len()];
        estimate_normals(&pts, k, radius_m, &mut normals, &mut NormalWorkspace::new()).unwrap();
        for (i, n) in normals.iter().enumerate() {
            let want = brute_force_normal(&pts, i, k, radius_m);
            let diff = n
                .iter()
                .zip(&want)
                .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(diff < 1e-5, "point {i}: {n:?} vs brute force {want:?}");
        }
    }

    #[test]
    fn bad_arguments_are_refused() {
        let pts = [Point::at(0.0, 0.0, 0.0)];
        let ws = &mut NormalWorkspace::new();
        assert_eq!(
            estimate_normals(&pts, 2, 1.0, &mut [[0.0; 3]], ws),
            Err(NormalError::TooFewNeighbours { k: 2 })
        );
        assert!(matches!(
            estimate_normals(&pts, 5, f32::NAN, &mut [[0.0; 3]], ws),
            Err(NormalError::Radius { .. })
        ));
        assert_eq!(
            estimate_normals(&pts, 5, 1.0, &mut [], ws),
            Err(NormalError::OutputTooShort { needed: 1, got: 0 })
        );
    }
}
