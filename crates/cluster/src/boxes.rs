//! One box per cluster: centroid, axis-aligned box, and an oriented box whose yaw is
//! found by L-shape fitting or PCA in the ground plane (z up).

use std::f64::consts::{FRAC_PI_2, PI};

use lidarflow_cloud::ClusterBox;

/// How the oriented box's heading is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoxFit {
    /// Search-based L-shape fitting with the variance criterion (Zhang, Xu, Dong and
    /// Dolan, "Efficient L-Shape Fitting for Vehicle Detection Using Laser Scanners",
    /// IEEE IV 2017, §III: search the heading over [0, 90°), score each candidate
    /// rectangle by the variance criterion, keep the best). The default: it fits the
    /// two visible sides of a car, where PCA follows the point distribution.
    #[default]
    LShape,
    /// The major axis of the 2-D covariance of the points' x, y (principal component
    /// analysis): cheaper, good for elongated objects seen whole.
    Pca,
}

/// Steps of the L-shape heading search, degrees, coarse to fine: 5° over [0°, 90°),
/// then 1° within ± half a coarse step (rounded up: ±3°) of the best, then 0.2° within
/// ±0.6°: 30 evaluations instead of the 90 of the paper's plain 1° scan, ending at 0.1°
/// quantisation. The variance criterion of a rectangle's outline is smooth at the 5°
/// scale, so its optimum lies within half a step of the best coarse heading (the tests
/// pin headings of noisy L-shapes to 2°).
pub const LSHAPE_STEPS_DEG: [f64; 3] = [5.0, 1.0, 0.2];
/// Most points the L-shape heading search scores per candidate heading; bigger
/// clusters are sampled with an even stride (the box extent still uses every point).
/// 64 points outline a car's two sides at a 10 cm spacing along 6 m, finer than the
/// 1.5-3 cm range noise lets the criterion resolve a heading from, while a 5 000-point
/// facade costs no more than a car. (128 cost twice as much: the search was a fifth of
/// the whole filter, ground and cluster chain on a street frame, `bench/chain`.)
pub const LSHAPE_MAX_FIT_POINTS: usize = 64;

/// Clusters with fewer points get the PCA heading even under [`BoxFit::LShape`]: a
/// handful of returns does not outline two sides, and the search's fixed cost (30
/// headings) would dominate a frame of many small clusters.
pub const LSHAPE_MIN_POINTS: usize = 10;

/// Reusable buffers of the box fit.
#[derive(Debug, Default, Clone)]
pub(crate) struct BoxBuffers {
    /// The cluster's points, gathered.
    pub(crate) x: Vec<f32>,
    pub(crate) y: Vec<f32>,
    pub(crate) z: Vec<f32>,
    /// Centred (and sampled) x, y for the heading search.
    fit_x: Vec<f32>,
    fit_y: Vec<f32>,
}

impl BoxBuffers {
    /// The box of the points gathered in `x`, `y`, `z` (at least one).
    pub(crate) fn fit(&mut self, id: u32, fit: BoxFit) -> ClusterBox {
        let n = self.x.len();
        let (mut sx, mut sy, mut sz) = (0.0f64, 0.0f64, 0.0f64);
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for i in 0..n {
            let p = [self.x[i], self.y[i], self.z[i]];
            sx += f64::from(p[0]);
            sy += f64::from(p[1]);
            sz += f64::from(p[2]);
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let inv = 1.0 / n.max(1) as f64;
        let centroid = [sx * inv, sy * inv, sz * inv];

        // Centre x, y on the centroid (precision), sampling for the L-shape search.
        let fit = if n < LSHAPE_MIN_POINTS {
            BoxFit::Pca
        } else {
            fit
        };
        let stride = match fit {
            BoxFit::LShape => n.div_ceil(LSHAPE_MAX_FIT_POINTS).max(1),
            BoxFit::Pca => 1,
        };
        self.fit_x.clear();
        self.fit_y.clear();
        for i in (0..n).step_by(stride) {
            self.fit_x.push((f64::from(self.x[i]) - centroid[0]) as f32);
            self.fit_y.push((f64::from(self.y[i]) - centroid[1]) as f32);
        }
        let theta = match fit {
            BoxFit::LShape => lshape_heading(&self.fit_x, &self.fit_y),
            BoxFit::Pca => pca_heading(&self.fit_x, &self.fit_y),
        };

        // Extent along e1 = (cos θ, sin θ) and e2 = (−sin θ, cos θ), every point.
        let (s, c) = theta.sin_cos();
        let (mut lo1, mut hi1, mut lo2, mut hi2) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for i in 0..n {
            let x = f64::from(self.x[i]) - centroid[0];
            let y = f64::from(self.y[i]) - centroid[1];
            let c1 = x * c + y * s;
            let c2 = y * c - x * s;
            lo1 = lo1.min(c1);
            hi1 = hi1.max(c1);
            lo2 = lo2.min(c2);
            hi2 = hi2.max(c2);
        }
        let (m1, m2) = ((lo1 + hi1) / 2.0, (lo2 + hi2) / 2.0);
        let center_x = centroid[0] + m1 * c - m2 * s;
        let center_y = centroid[1] + m1 * s + m2 * c;
        let (len1, len2) = (hi1 - lo1, hi2 - lo2);
        let (yaw, length, width) = if len1 >= len2 {
            (theta, len1, len2)
        } else {
            (theta + FRAC_PI_2, len2, len1)
        };
        ClusterBox {
            id,
            point_count: n as u32,
            centroid: centroid.map(|v| v as f32),
            aabb_min: lo,
            aabb_max: hi,
            obb_center: [
                center_x as f32,
                center_y as f32,
                ((f64::from(lo[2]) + f64::from(hi[2])) / 2.0) as f32,
            ],
            obb_size: [length as f32, width as f32, hi[2] - lo[2]],
            obb_yaw_rad: half_turn_yaw(yaw),
        }
    }
}

/// `yaw` (radians, |yaw| < 2π) as the equivalent axis direction in (−π/2, π/2], in f32.
fn half_turn_yaw(yaw: f64) -> f32 {
    let mut y = yaw.rem_euclid(PI);
    if y > FRAC_PI_2 {
        y -= PI;
    }
    // (−π/2, π/2] in f64; f32 rounding can land on −π/2 itself: that is +π/2.
    let y = y as f32;
    if y <= -std::f32::consts::FRAC_PI_2 {
        std::f32::consts::FRAC_PI_2
    } else {
        y
    }
}

/// The heading θ in about [−6°, 96°) maximising the variance criterion of Zhang
/// et al. 2017 over centred points `x`, `y`, searched coarse to fine
/// ([`LSHAPE_STEPS_DEG`]).
fn lshape_heading(x: &[f32], y: &[f32]) -> f64 {
    let coarse = LSHAPE_STEPS_DEG[0];
    let mut best = (f64::NEG_INFINITY, 0.0);
    // Headings by rotation recurrence (one sin_cos per step size, not per heading).
    let (step_s, step_c) = coarse.to_radians().sin_cos();
    let (mut s, mut c) = (0.0f64, 1.0f64);
    for k in 0..(90.0 / coarse).round() as i32 {
        let score = variance_criterion(x, y, s, c);
        if score > best.0 {
            best = (score, (f64::from(k) * coarse).to_radians());
        }
        (s, c) = (s * step_c + c * step_s, c * step_c - s * step_s);
    }
    for pair in LSHAPE_STEPS_DEG.windows(2) {
        let (span, step) = (pair[0], pair[1]);
        let center = best.1;
        // Half the previous step each side, rounded up to whole steps.
        let steps = (span / step / 2.0).ceil() as i32;
        let (step_s, step_c) = step.to_radians().sin_cos();
        let (mut s, mut c) = (center - f64::from(steps) * step.to_radians()).sin_cos();
        for k in -steps..=steps {
            if k != 0 {
                let score = variance_criterion(x, y, s, c);
                if score > best.0 {
                    best = (score, center + (f64::from(k) * step).to_radians());
                }
            }
            (s, c) = (s * step_c + c * step_s, c * step_c - s * step_s);
        }
    }
    best.1
}

/// SIMD-friendly lane count of the criterion loops.
const LANES: usize = 8;

/// Zhang et al. 2017, variance criterion: project the points on e1 = (cos θ, sin θ)
/// and e2 = (−sin θ, cos θ) (C1, C2); each point's distance to the nearer of the two
/// rectangle edges along each axis is D1, D2; points nearer an e1 edge form E1, the
/// others E2 (ties neither); the score is −var(E1) − var(E2) (higher is better).
/// `s`, `c`: sine and cosine of the heading θ.
fn variance_criterion(x: &[f32], y: &[f32], s: f64, c: f64) -> f64 {
    let (s, c) = (s as f32, c as f32);
    // Pass 1: the rectangle (bounds of C1, C2), in lanes the compiler vectorises.
    let mut lo1 = [f32::INFINITY; LANES];
    let mut hi1 = [f32::NEG_INFINITY; LANES];
    let mut lo2 = [f32::INFINITY; LANES];
    let mut hi2 = [f32::NEG_INFINITY; LANES];
    let chunks = x.len() / LANES * LANES;
    for (xc, yc) in x[..chunks]
        .chunks_exact(LANES)
        .zip(y[..chunks].chunks_exact(LANES))
    {
        for l in 0..LANES {
            let c1 = xc[l] * c + yc[l] * s;
            let c2 = yc[l] * c - xc[l] * s;
            lo1[l] = if c1 < lo1[l] { c1 } else { lo1[l] };
            hi1[l] = if c1 > hi1[l] { c1 } else { hi1[l] };
            lo2[l] = if c2 < lo2[l] { c2 } else { lo2[l] };
            hi2[l] = if c2 > hi2[l] { c2 } else { hi2[l] };
        }
    }
    for (&px, &py) in x[chunks..].iter().zip(&y[chunks..]) {
        let c1 = px * c + py * s;
        let c2 = py * c - px * s;
        lo1[0] = lo1[0].min(c1);
        hi1[0] = hi1[0].max(c1);
        lo2[0] = lo2[0].min(c2);
        hi2[0] = hi2[0].max(c2);
    }
    let fold_min = |v: [f32; LANES]| v.iter().fold(f32::INFINITY, |m, &a| m.min(a));
    let fold_max = |v: [f32; LANES]| v.iter().fold(f32::NEG_INFINITY, |m, &a| m.max(a));
    let (lo1, hi1, lo2, hi2) = (fold_min(lo1), fold_max(hi1), fold_min(lo2), fold_max(hi2));
    // Pass 2: count, sum and sum of squares of E1 and E2, branch-free.
    let mut acc = [[0.0f32; LANES]; 6];
    let add = |l: usize, px: f32, py: f32, acc: &mut [[f32; LANES]; 6]| {
        let c1 = px * c + py * s;
        let c2 = py * c - px * s;
        let d1 = (hi1 - c1).min(c1 - lo1);
        let d2 = (hi2 - c2).min(c2 - lo2);
        let in1 = if d1 < d2 { 1.0 } else { 0.0 };
        let in2 = if d2 < d1 { 1.0 } else { 0.0 };
        acc[0][l] += in1;
        acc[1][l] += in1 * d1;
        acc[2][l] += in1 * d1 * d1;
        acc[3][l] += in2;
        acc[4][l] += in2 * d2;
        acc[5][l] += in2 * d2 * d2;
    };
    for (xc, yc) in x[..chunks]
        .chunks_exact(LANES)
        .zip(y[..chunks].chunks_exact(LANES))
    {
        for l in 0..LANES {
            add(l, xc[l], yc[l], &mut acc);
        }
    }
    for (&px, &py) in x[chunks..].iter().zip(&y[chunks..]) {
        add(0, px, py, &mut acc);
    }
    let sum = |k: usize| f64::from(acc[k].iter().sum::<f32>());
    -variance(sum(0), sum(1), sum(2)) - variance(sum(3), sum(4), sum(5))
}

/// Population variance from count, sum and sum of squares (0 for an empty set).
fn variance(n: f64, sum: f64, sum_sq: f64) -> f64 {
    if n < 0.5 {
        return 0.0;
    }
    // One division: this runs twice per candidate heading of every cluster.
    let inv = 1.0 / n;
    let mean = sum * inv;
    (sum_sq * inv - mean * mean).max(0.0)
}

/// Direction of the major axis of the covariance of centred `x`, `y`:
/// θ = ½ atan2(2 Sxy, Sxx − Syy). 0 when the points show no direction.
fn pca_heading(x: &[f32], y: &[f32]) -> f64 {
    let (mut sxx, mut syy, mut sxy) = (0.0f64, 0.0f64, 0.0f64);
    for (&px, &py) in x.iter().zip(y) {
        let (px, py) = (f64::from(px), f64::from(py));
        sxx += px * px;
        syy += py * py;
        sxy += px * py;
    }
    0.5 * (2.0 * sxy).atan2(sxx - syy)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn fit_points(points: &[[f32; 3]], fit: BoxFit) -> ClusterBox {
        let mut b = BoxBuffers::default();
        for p in points {
            b.x.push(p[0]);
            b.y.push(p[1]);
            b.z.push(p[2]);
        }
        b.fit(7, fit)
    }

    /// Axis difference of two headings, degrees in [0, 90].
    fn axis_error_deg(a: f64, b: f64) -> f64 {
        let d = (a - b).rem_euclid(PI);
        d.min(PI - d).to_degrees()
    }

    #[test]
    fn half_turn_yaw_stays_in_the_half_open_interval() {
        for k in -40..=40 {
            let yaw = f64::from(k) * 0.157;
            let y = half_turn_yaw(yaw);
            assert!(y > -std::f32::consts::FRAC_PI_2 && y <= std::f32::consts::FRAC_PI_2);
            assert!(axis_error_deg(f64::from(y), yaw) < 1e-4);
        }
        assert_eq!(half_turn_yaw(-FRAC_PI_2), std::f32::consts::FRAC_PI_2);
        assert_eq!(half_turn_yaw(FRAC_PI_2), std::f32::consts::FRAC_PI_2);
    }

    #[test]
    fn axis_aligned_rectangle_gives_its_own_box() {
        let mut pts = Vec::new();
        for i in 0..=40 {
            let t = i as f32 / 40.0;
            pts.push([1.0 + 4.0 * t, 2.0, 0.2]);
            pts.push([1.0 + 4.0 * t, 4.0, 1.4]);
        }
        for fit in [BoxFit::LShape, BoxFit::Pca] {
            let b = fit_points(&pts, fit);
            assert_eq!(b.id, 7);
            assert_eq!(b.point_count, pts.len() as u32);
            assert_eq!(b.aabb_min, [1.0, 2.0, 0.2]);
            assert_eq!(b.aabb_max, [5.0, 4.0, 1.4]);
            assert!(b.obb_yaw_rad.abs() < 1e-3, "{fit:?}: {}", b.obb_yaw_rad);
            for (got, want) in b.obb_size.iter().zip([4.0, 2.0, 1.2]) {
                assert!((got - want).abs() < 1e-3, "{fit:?}: {:?}", b.obb_size);
            }
            for (got, want) in b.obb_center.iter().zip([3.0, 3.0, 0.8]) {
                assert!((got - want).abs() < 1e-3, "{fit:?}: {:?}", b.obb_center);
            }
            for (got, want) in b.centroid.iter().zip([3.0, 3.0, 0.8]) {
                assert!((got - want).abs() < 1e-4);
            }
        }
    }

    /// The two sides of a 4.5 x 1.8 m car facing a sensor at the origin, rotated by
    /// `yaw` about its centre at `center`, sampled every 5 cm with ±1 cm noise.
    fn l_shape(yaw: f64, center: [f64; 2], seed: u64) -> Vec<[f32; 3]> {
        let (half_l, half_w) = (2.25, 0.9);
        let (s, c) = yaw.sin_cos();
        let corners = [
            (-half_l, -half_w),
            (half_l, -half_w),
            (half_l, half_w),
            (-half_l, half_w),
        ];
        let world = |(u, v): (f64, f64)| [center[0] + u * c - v * s, center[1] + u * s + v * c];
        // The sensor sees the sides whose outward normal points at it.
        let mut rng = seed;
        let mut next = move || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut pts = Vec::new();
        for k in 0..4 {
            let (a, b) = (world(corners[k]), world(corners[(k + 1) % 4]));
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let edge = [b[0] - a[0], b[1] - a[1]];
            let normal = [edge[1], -edge[0]]; // outward for counter-clockwise corners
            let to_sensor = [-mid[0], -mid[1]];
            if normal[0] * to_sensor[0] + normal[1] * to_sensor[1] <= 0.0 {
                continue;
            }
            let len = (edge[0] * edge[0] + edge[1] * edge[1]).sqrt();
            let steps = (len / 0.05) as usize;
            for i in 0..=steps {
                let t = i as f64 / steps as f64;
                let z = 0.3 + 1.2 * (i % 7) as f64 / 7.0;
                pts.push([
                    (a[0] + edge[0] * t + 0.01 * next()) as f32,
                    (a[1] + edge[1] * t + 0.01 * next()) as f32,
                    z as f32,
                ]);
            }
        }
        pts
    }

    #[test]
    fn l_shape_finds_the_heading_of_a_rotated_car_within_two_degrees() {
        for (i, yaw_deg) in [-80.0f64, -45.0, -12.5, 0.0, 7.0, 33.3, 60.0, 89.0]
            .iter()
            .enumerate()
        {
            let yaw = yaw_deg.to_radians();
            // Sensor positions in the car's frame, off both axes' slabs: two sides seen.
            for sensor in [[-8.0, -5.0], [7.0, -6.0], [-6.0, 9.0], [15.0, 3.0]] {
                let (s, c) = yaw.sin_cos();
                let center = [
                    -(sensor[0] * c - sensor[1] * s),
                    -(sensor[0] * s + sensor[1] * c),
                ];
                let pts = l_shape(yaw, center, i as u64 + 1);
                let b = fit_points(&pts, BoxFit::LShape);
                let err = axis_error_deg(f64::from(b.obb_yaw_rad), yaw);
                assert!(
                    err < 2.0,
                    "yaw {yaw_deg} at {center:?}: got {} ({err} deg off)",
                    f64::from(b.obb_yaw_rad).to_degrees()
                );
                // The length axis is the long side: 4.5 m (both sides seen here).
                assert!(
                    (b.obb_size[0] - 4.5).abs() < 0.1,
                    "{yaw_deg} {center:?} {:?}",
                    b.obb_size
                );
                assert!(
                    (b.obb_size[1] - 1.8).abs() < 0.1,
                    "{yaw_deg} {center:?} {:?}",
                    b.obb_size
                );
                // The box centre is the car's centre, not the centroid of its sides.
                let dc = ((f64::from(b.obb_center[0]) - center[0]).powi(2)
                    + (f64::from(b.obb_center[1]) - center[1]).powi(2))
                .sqrt();
                assert!(dc < 0.1, "center {:?} vs {center:?}", b.obb_center);
            }
        }
    }

    #[test]
    fn one_point_and_equal_points_give_a_zero_box() {
        for n in [1, 5] {
            let b = fit_points(&vec![[1.5, -2.0, 0.5]; n], BoxFit::LShape);
            assert_eq!(b.obb_size, [0.0, 0.0, 0.0]);
            assert_eq!(b.obb_center, [1.5, -2.0, 0.5]);
            assert_eq!(b.centroid, [1.5, -2.0, 0.5]);
            assert!(b.obb_yaw_rad.is_finite());
        }
    }

    #[test]
    fn pca_follows_a_diagonal_line() {
        let pts: Vec<[f32; 3]> = (0..50)
            .map(|i| [i as f32 * 0.1, i as f32 * 0.1, 0.0])
            .collect();
        let b = fit_points(&pts, BoxFit::Pca);
        assert!(axis_error_deg(f64::from(b.obb_yaw_rad), PI / 4.0) < 0.01);
        assert!((b.obb_size[0] - 4.9 * 2f32.sqrt()).abs() < 1e-3);
        assert!(b.obb_size[1].abs() < 1e-4);
    }
}
