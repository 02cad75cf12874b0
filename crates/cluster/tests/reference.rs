//! DBSCAN, Euclidean and ring-bridging clustering against brute-force references on
//! random clouds: the same labels exactly (numbering included), the same noise set.
#![allow(clippy::unwrap_used)]
#![allow(clippy::needless_range_loop)]

use lidarflow_cloud::{label, ClusterBox, Point};
use lidarflow_cluster::{
    cluster, BoxFit, DbscanParams, EuclideanParams, Method, RingBridgingParams,
    RingNeighbourParams, Workspace,
};

/// SplitMix64, uniform in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

/// Blobs of varied density plus uniform clutter in a 40 x 40 x 4 m box; a tenth of
/// the points are ground (must be ignored), and quantised coordinates make exact
/// ties and duplicates common.
fn random_cloud(seed: u64, n: usize) -> Vec<Point> {
    let mut rng = Rng(seed);
    let blobs: Vec<([f64; 3], f64)> = (0..12)
        .map(|_| {
            (
                [
                    rng.range(-20.0, 20.0),
                    rng.range(-20.0, 20.0),
                    rng.range(0.0, 3.0),
                ],
                rng.range(0.1, 1.0),
            )
        })
        .collect();
    (0..n)
        .map(|i| {
            let p = if rng.next() < 0.7 {
                let (c, s) = blobs[i % blobs.len()];
                [
                    c[0] + s * rng.range(-1.0, 1.0),
                    c[1] + s * rng.range(-1.0, 1.0),
                    c[2] + s * rng.range(-1.0, 1.0),
                ]
            } else {
                [
                    rng.range(-20.0, 20.0),
                    rng.range(-20.0, 20.0),
                    rng.range(0.0, 4.0),
                ]
            };
            let q = |v: f64| ((v * 50.0).round() / 50.0) as f32; // 2 cm lattice
            let mut point = Point::at(q(p[0]), q(p[1]), q(p[2]));
            point.label = if rng.next() < 0.1 {
                label::GROUND
            } else {
                label::NOT_GROUND
            };
            point
        })
        .collect()
}

fn neighbours(points: &[[f32; 3]], eps: f32) -> Vec<Vec<usize>> {
    let eps_sq = f64::from(eps) * f64::from(eps);
    points
        .iter()
        .map(|a| {
            (0..points.len())
                .filter(|&j| {
                    let b = points[j];
                    let d = |k: usize| f64::from(a[k]) - f64::from(b[k]);
                    d(0) * d(0) + d(1) * d(1) + d(2) * d(2) < eps_sq
                })
                .collect()
        })
        .collect()
}

/// Open3D's `PointCloud::ClusterDBSCAN` transcribed (labels: -1 noise, 0.. clusters).
fn open3d_dbscan(points: &[[f32; 3]], eps: f32, min_points: usize) -> Vec<i32> {
    let nbs = neighbours(points, eps);
    let mut labels = vec![-2i32; points.len()];
    let mut cluster_label = 0;
    for idx in 0..points.len() {
        if labels[idx] != -2 {
            continue;
        }
        if nbs[idx].len() < min_points {
            labels[idx] = -1;
            continue;
        }
        labels[idx] = cluster_label;
        let mut next: Vec<usize> = nbs[idx].clone();
        while let Some(nb) = next.pop() {
            if nb == idx || labels[nb] >= 0 {
                continue;
            }
            labels[nb] = cluster_label;
            if nbs[nb].len() >= min_points {
                next.extend(nbs[nb].iter().copied().filter(|&q| labels[q] < 0));
            }
        }
        cluster_label += 1;
    }
    labels
}

/// Connected components by BFS, numbered by first point, size-filtered (0 = none).
fn components(points: &[[f32; 3]], tol: f32, min: usize, max: usize) -> Vec<u32> {
    components_of(&neighbours(points, tol), min, max)
}

/// The ring-bridging relation, pair by pair, as its docs state it (f32).
fn bridging_neighbours(points: &[[f32; 3]], p: &RingBridgingParams) -> Vec<Vec<usize>> {
    let slope = p.ring_gaps * p.ring_spacing_rad;
    let range = |q: &[f32; 3]| (q[0] * q[0] + q[1] * q[1]).sqrt();
    points
        .iter()
        .map(|a| {
            (0..points.len())
                .filter(|&j| {
                    let b = points[j];
                    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
                    let h = p.tolerance_m.max(slope * range(a).min(range(&b)));
                    dx * dx + dy * dy < p.tolerance_m * p.tolerance_m && (b[2] - a[2]).abs() < h
                })
                .collect()
        })
        .collect()
}

/// Connected components of a neighbour graph by BFS, numbered by first point,
/// size-filtered (0 = none).
fn components_of(nbs: &[Vec<usize>], min: usize, max: usize) -> Vec<u32> {
    let mut comp = vec![usize::MAX; nbs.len()];
    let mut members: Vec<Vec<usize>> = Vec::new();
    for s in 0..nbs.len() {
        if comp[s] != usize::MAX {
            continue;
        }
        let id = members.len();
        let mut group = vec![s];
        comp[s] = id;
        let mut k = 0;
        while k < group.len() {
            for &j in &nbs[group[k]] {
                if comp[j] == usize::MAX {
                    comp[j] = id;
                    group.push(j);
                }
            }
            k += 1;
        }
        members.push(group);
    }
    let mut final_id = vec![0u32; members.len()];
    let mut next = 0;
    for (id, group) in members.iter().enumerate() {
        if (min..=max).contains(&group.len()) {
            next += 1;
            final_id[id] = next;
        }
    }
    comp.iter().map(|&c| final_id[c]).collect()
}

/// Our ids on the non-ground points, and those points.
fn ours(method: Method, input: &[Point], ws: &mut Workspace) -> (Vec<u16>, Vec<[f32; 3]>) {
    let mut out = vec![Point::default(); input.len()];
    let mut boxes = vec![ClusterBox::default(); input.len()];
    let r = cluster(&method, BoxFit::LShape, input, &mut out, &mut boxes, ws).unwrap();
    assert_eq!(r.truncated_clusters, 0);
    let mut ids = Vec::new();
    let mut xyz = Vec::new();
    for (p, o) in input.iter().zip(&out) {
        if p.label == label::NOT_GROUND {
            ids.push(o.cluster);
            xyz.push([p.x, p.y, p.z]);
        } else {
            assert_eq!(o.cluster, 0);
        }
    }
    // Boxes agree with the ids.
    for (k, b) in boxes[..r.clusters].iter().enumerate() {
        assert_eq!(b.id as usize, k + 1);
        assert_eq!(
            b.point_count as usize,
            ids.iter().filter(|&&c| c as usize == k + 1).count()
        );
    }
    (ids, xyz)
}

#[test]
fn dbscan_matches_open3d_exactly_on_random_clouds() {
    let mut ws = Workspace::new();
    let mut border_cases = 0;
    for seed in 0..8u64 {
        let input = random_cloud(seed, 800 + 150 * seed as usize);
        for (eps, min_points) in [(0.3f32, 4u32), (0.5, 10), (0.15, 2), (1.0, 30), (0.37, 1)] {
            let method = Method::Dbscan(DbscanParams {
                eps_m: eps,
                min_points,
            });
            let (ids, xyz) = ours(method, &input, &mut ws);
            let reference = open3d_dbscan(&xyz, eps, min_points as usize);
            for (i, (&id, &want)) in ids.iter().zip(&reference).enumerate() {
                assert_eq!(
                    i32::from(id) - 1,
                    want,
                    "seed {seed} eps {eps} min {min_points} point {i}"
                );
            }
            // Count border points (non-core, in a cluster) to show the rule was tested.
            let nbs = neighbours(&xyz, eps);
            border_cases += reference
                .iter()
                .zip(&nbs)
                .filter(|(l, n)| **l >= 0 && n.len() < min_points as usize)
                .count();
        }
    }
    assert!(
        border_cases > 100,
        "only {border_cases} border points exercised"
    );
}

#[test]
fn euclidean_matches_connected_components_on_random_clouds() {
    let mut ws = Workspace::new();
    for seed in 20..26u64 {
        let input = random_cloud(seed, 1200);
        for (tol, min, max) in [
            (0.3f32, 1u32, u32::MAX),
            (0.5, 5, 200),
            (0.2, 3, 50),
            (0.04, 2, 3),
        ] {
            let method = Method::Euclidean(EuclideanParams {
                tolerance_m: tol,
                min_points: min,
                max_points: max,
            });
            let (ids, xyz) = ours(method, &input, &mut ws);
            let reference = components(&xyz, tol, min as usize, max as usize);
            let ids: Vec<u32> = ids.iter().map(|&c| u32::from(c)).collect();
            assert_eq!(ids, reference, "seed {seed} tol {tol} [{min}, {max}]");
        }
    }
}

/// Tall thin objects (poles, people, car sides as stacked rings) at ranges from 1 to
/// 60 m, rings 2° apart, plus clutter: vertical gaps around the range-scaled
/// tolerance, so the bridging decides many pairs.
fn ringed_cloud(seed: u64, n: usize) -> Vec<Point> {
    let mut rng = Rng(seed);
    let mut points = Vec::with_capacity(n);
    while points.len() < n {
        let (r, az) = (rng.range(1.0, 60.0), rng.range(-3.2, 3.2));
        let (cx, cy) = (r * az.cos(), r * az.sin());
        let rings = 2 + (rng.next() * 6.0) as usize;
        for ring in 0..rings {
            let z = -1.0 + r * (ring as f64 * 2f64.to_radians()) * rng.range(0.8, 1.6);
            for _ in 0..(1 + (rng.next() * 5.0) as usize) {
                let q = |v: f64| ((v * 100.0).round() / 100.0) as f32; // 1 cm lattice
                let mut point = Point::at(
                    q(cx + rng.range(-0.3, 0.3)),
                    q(cy + rng.range(-0.3, 0.3)),
                    q(z),
                );
                point.label = if rng.next() < 0.05 {
                    label::GROUND
                } else {
                    label::NOT_GROUND
                };
                points.push(point);
            }
        }
    }
    points.truncate(n);
    points
}

#[test]
fn ring_bridging_matches_its_relation_on_random_clouds() {
    let mut ws = Workspace::new();
    let mut bridged = 0;
    for seed in 40..46u64 {
        for (i, input) in [random_cloud(seed, 1200), ringed_cloud(seed, 1500)]
            .iter()
            .enumerate()
        {
            for (tol, gaps, min, max) in [
                (0.4f32, 1.5f32, 1u32, u32::MAX),
                (0.5, 1.5, 5, 300),
                (0.3, 3.0, 2, 40),
                (0.2, 0.0, 1, u32::MAX),
            ] {
                let p = RingBridgingParams {
                    tolerance_m: tol,
                    ring_spacing_rad: 2f32.to_radians(),
                    ring_gaps: gaps,
                    min_points: min,
                    max_points: max,
                    ring_neighbours: None,
                    wall_split: None,
                    object_merge: None,
                };
                let (ids, xyz) = ours(Method::RingBridging(p), input, &mut ws);
                let reference =
                    components_of(&bridging_neighbours(&xyz, &p), min as usize, max as usize);
                let ids: Vec<u32> = ids.iter().map(|&c| u32::from(c)).collect();
                assert_eq!(ids, reference, "seed {seed} cloud {i} {p:?}");
                // How many joined pairs a plain cylinder of the tolerance would not join.
                let cylinder = bridging_neighbours(
                    &xyz,
                    &RingBridgingParams {
                        ring_gaps: 0.0,
                        ..p
                    },
                );
                bridged += bridging_neighbours(&xyz, &p)
                    .iter()
                    .zip(&cylinder)
                    .map(|(a, b)| a.len() - b.len())
                    .sum::<usize>();
            }
        }
    }
    assert!(bridged > 1000, "only {bridged} pairs bridged");
}

/// A scan in firing order, as a driver emits it: columns 0.2° apart over 120°, 16
/// rings 2° apart, each return on the nearest of a few random walls (many at grazing
/// angles), a tenth of them ground, some missing, first and second returns and two
/// sensors' rings interleaved.
fn scanned_cloud(seed: u64) -> Vec<Point> {
    let mut rng = Rng(seed);
    let walls: Vec<([f64; 2], [f64; 2])> = (0..14)
        .map(|_| {
            let (r, az) = (rng.range(4.0, 35.0), rng.range(-1.0, 1.0));
            let (len, dir) = (rng.range(2.0, 12.0), rng.range(0.0, std::f64::consts::PI));
            let c = [r * az.cos(), r * az.sin()];
            let d = [0.5 * len * dir.cos(), 0.5 * len * dir.sin()];
            ([c[0] - d[0], c[1] - d[1]], [c[0] + d[0], c[1] + d[1]])
        })
        .collect();
    let mut points = Vec::new();
    for column in 0..600 {
        let az = (-60.0 + 0.2 * column as f64).to_radians();
        let ray = [az.cos(), az.sin()];
        // Nearest wall along the ray (segment intersection).
        let hit = walls
            .iter()
            .filter_map(|(a, b)| {
                let e = [b[0] - a[0], b[1] - a[1]];
                let den = ray[0] * e[1] - ray[1] * e[0];
                if den.abs() < 1e-9 {
                    return None;
                }
                let t = (a[0] * e[1] - a[1] * e[0]) / den;
                let u = (a[0] * ray[1] - a[1] * ray[0]) / den;
                (t > 0.5 && (0.0..=1.0).contains(&u)).then_some(t)
            })
            .min_by(f64::total_cmp);
        let Some(r) = hit else { continue };
        for ring in 0..16u8 {
            if rng.next() < 0.05 {
                continue; // no return
            }
            let elevation = (-15.0 + 2.0 * f64::from(ring)).to_radians();
            let q = |v: f64| ((v * 1000.0).round() / 1000.0) as f32; // 1 mm lattice
            let mut p = Point::at(
                q(r * ray[0] + rng.range(-0.01, 0.01)),
                q(r * ray[1] + rng.range(-0.01, 0.01)),
                q(r * elevation.tan()),
            );
            p.ring = ring;
            p.sensor = u8::from(column % 7 == 3);
            p.label = if rng.next() < 0.1 {
                label::GROUND
            } else {
                label::NOT_GROUND
            };
            points.push(p);
            if rng.next() < 0.1 {
                let mut second = p;
                second.return_index = 1;
                second.x = q(f64::from(p.x) * 1.3);
                second.y = q(f64::from(p.y) * 1.3);
                points.push(second);
            }
        }
    }
    points
}

/// The ring-neighbour pairs of `input` (indices of its candidates, in input order),
/// found the slow way: for each candidate, the nearest earlier return of the same
/// ring, return and sensor, if it is a candidate, tested as the crate's docs state the
/// relation (in the same f32 arithmetic, as `bridging_neighbours` does).
fn ring_pairs_reference(
    input: &[Point],
    p: &RingBridgingParams,
    n: &RingNeighbourParams,
) -> Vec<(usize, usize)> {
    let candidate: Vec<Option<usize>> = input
        .iter()
        .scan(0usize, |k, q| {
            Some((q.label == label::NOT_GROUND).then(|| {
                *k += 1;
                *k - 1
            }))
        })
        .collect();
    let same_ring = |a: &Point, b: &Point| {
        (a.ring, a.return_index.min(1), a.sensor) == (b.ring, b.return_index.min(1), b.sensor)
    };
    let mut pairs = Vec::new();
    for (i, a) in input.iter().enumerate() {
        let Some(ka) = candidate[i] else { continue };
        let Some(j) = (0..i).rev().find(|&j| same_ring(&input[j], a)) else {
            continue;
        };
        let Some(kb) = candidate[j] else { continue };
        let b = &input[j];
        let (rb_sq, ra_sq) = (b.x * b.x + b.y * b.y, a.x * a.x + a.y * a.y);
        let cross = (a.x * b.y - a.y * b.x).abs();
        let dot = a.x * b.x + a.y * b.y;
        let gap_sq = (a.x - b.x) * (a.x - b.x) + (a.y - b.y) * (a.y - b.y);
        let vertical = p
            .tolerance_m
            .max(p.ring_gaps * p.ring_spacing_rad * ra_sq.min(rb_sq).sqrt());
        if cross <= n.max_step_rad.sin() * (ra_sq * rb_sq).sqrt()
            && dot > 0.0
            && cross >= n.min_incidence_rad.tan() * (ra_sq.max(rb_sq) - dot)
            && (a.z - b.z).abs() < vertical
            && gap_sq < n.max_gap_m * n.max_gap_m
        {
            pairs.push((kb, ka));
        }
    }
    pairs
}

#[test]
fn ring_neighbours_join_exactly_their_pairs_besides_the_bridging_relation() {
    let mut ws = Workspace::new();
    let mut joined = 0;
    for seed in 60..66u64 {
        let input = scanned_cloud(seed);
        for (tol, step_deg, incidence_deg, gap) in [
            (0.34f32, 0.3f32, 8.0f32, 1.0f32),
            (0.2, 0.5, 3.0, 2.0),
            (0.4, 0.25, 20.0, 0.6),
        ] {
            let n = RingNeighbourParams {
                max_step_rad: step_deg.to_radians(),
                min_incidence_rad: incidence_deg.to_radians(),
                max_gap_m: gap,
            };
            let p = RingBridgingParams {
                tolerance_m: tol,
                min_points: 2,
                max_points: u32::MAX,
                ring_neighbours: Some(n),
                ..RingBridgingParams::default()
            };
            let (ids, xyz) = ours(Method::RingBridging(p), &input, &mut ws);
            let mut graph = bridging_neighbours(&xyz, &p);
            let pairs = ring_pairs_reference(&input, &p, &n);
            for &(a, b) in &pairs {
                graph[a].push(b);
                graph[b].push(a);
            }
            let reference = components_of(&graph, 2, usize::MAX);
            let ids: Vec<u32> = ids.iter().map(|&c| u32::from(c)).collect();
            let first_difference = ids.iter().zip(&reference).position(|(a, b)| a != b);
            assert_eq!(first_difference, None, "seed {seed} {n:?}");
            assert_eq!(ids.len(), reference.len());
            // Pairs the distance relation alone leaves in different components.
            let plain = components_of(&bridging_neighbours(&xyz, &p), 1, usize::MAX);
            joined += pairs.iter().filter(|&&(a, b)| plain[a] != plain[b]).count();
        }
    }
    assert!(
        joined > 100,
        "only {joined} ring pairs joined what bridging did not"
    );
}

#[test]
fn ring_bridging_joins_a_far_objects_rings_that_euclidean_splits() {
    // A car side at 25 m: three rings 2° (0.87 m) apart, 40 points each along 4 m.
    let mut input = Vec::new();
    for ring in 0..3 {
        for i in 0..40 {
            let mut p = Point::at(25.0, -2.0 + 0.1 * i as f32, -1.2 + 0.87 * ring as f32);
            p.label = label::NOT_GROUND;
            input.push(p);
        }
    }
    // A pedestrian 1 m beside it: horizontally apart, stays apart.
    for i in 0..8 {
        let mut p = Point::at(25.0, 3.0, -1.5 + 0.2 * i as f32);
        p.label = label::NOT_GROUND;
        input.push(p);
    }
    let mut ws = Workspace::new();
    let euclid = Method::Euclidean(EuclideanParams {
        tolerance_m: 0.5,
        min_points: 3,
        max_points: 1000,
    });
    let bridging = Method::RingBridging(RingBridgingParams {
        tolerance_m: 0.5,
        min_points: 3,
        max_points: 1000,
        ..RingBridgingParams::default()
    });
    let count = |ids: &[u16]| {
        let mut v: Vec<u16> = ids.to_vec();
        v.sort_unstable();
        v.dedup();
        v.len()
    };
    let (e, _) = ours(euclid, &input, &mut ws);
    let (b, _) = ours(bridging, &input, &mut ws);
    assert_eq!(
        count(&e),
        4,
        "euclidean: three ring slices and the pedestrian"
    );
    assert_eq!(count(&b), 2, "bridging: the car and the pedestrian");
    assert!(b[..120].iter().all(|&c| c == b[0]) && b[120..].iter().all(|&c| c != b[0]));
}

#[test]
fn min_points_one_dbscan_is_euclidean_clustering() {
    let input = random_cloud(99, 2000);
    let mut ws = Workspace::new();
    let (a, _) = ours(
        Method::Dbscan(DbscanParams {
            eps_m: 0.4,
            min_points: 1,
        }),
        &input,
        &mut ws,
    );
    let e = Method::Euclidean(EuclideanParams {
        tolerance_m: 0.4,
        min_points: 1,
        max_points: u32::MAX,
    });
    let (b, _) = ours(e, &input, &mut ws);
    assert_eq!(a, b);
}

/// Smallest-eigenvalue eigenvector of a symmetric 3x3 matrix by cyclic Jacobi
/// rotations (independent of the library's closed form).
fn jacobi_smallest(mut a: [[f64; 3]; 3]) -> [f64; 3] {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..50 {
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q].abs() < 1e-300 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let (c, s) = (1.0 / (t * t + 1.0).sqrt(), t / (t * t + 1.0).sqrt());
            for k in 0..3 {
                let (akp, akq) = (a[k][p], a[k][q]);
                a[k][p] = c * akp - s * akq;
                a[k][q] = s * akp + c * akq;
            }
            for k in 0..3 {
                let (apk, aqk) = (a[p][k], a[q][k]);
                a[p][k] = c * apk - s * aqk;
                a[q][k] = s * apk + c * aqk;
            }
            for row in &mut v {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let i = (0..3).min_by(|&x, &y| a[x][x].total_cmp(&a[y][y])).unwrap();
    [v[0][i], v[1][i], v[2][i]]
}

#[test]
fn normals_match_a_brute_force_neighbourhood_search() {
    use lidarflow_cluster::{estimate_normals, NormalWorkspace};
    // Wavy surfaces of very different densities (so every grid level is used), plus
    // a few isolated points; continuous coordinates, so no distance ties.
    let mut rng = Rng(5);
    let mut pts = Vec::new();
    for (count, half_m, z0) in [
        (3000, 1.0, 0.0),
        (1500, 4.0, 3.0),
        (400, 8.0, -3.0),
        (30, 20.0, 6.0),
    ] {
        for _ in 0..count {
            let (x, y) = (rng.range(-half_m, half_m), rng.range(-half_m, half_m));
            let z = z0 + 0.3 * (x * 0.8).sin() * (y * 0.6).cos() + 0.002 * rng.range(-1.0, 1.0);
            pts.push(Point::at((x + 12.0) as f32, y as f32, z as f32));
        }
    }
    let (k, radius) = (12usize, 0.9f32);
    let mut normals = vec![[0.0f32; 3]; pts.len()];
    let result =
        estimate_normals(&pts, k, radius, &mut normals, &mut NormalWorkspace::new()).unwrap();
    let mut checked = 0;
    for (i, p) in pts.iter().enumerate() {
        let mut near: Vec<(f32, usize)> = pts
            .iter()
            .enumerate()
            .map(|(j, q)| {
                let (dx, dy, dz) = (q.x - p.x, q.y - p.y, q.z - p.z);
                (dx * dx + dy * dy + dz * dz, j)
            })
            .filter(|&(d2, _)| d2 < radius * radius)
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        near.truncate(k);
        if near.len() < 3 {
            assert_eq!(
                normals[i],
                [0.0; 3],
                "point {i} has {} neighbours",
                near.len()
            );
            continue;
        }
        let mean = near.iter().fold([0.0f64; 3], |m, &(_, j)| {
            [
                m[0] + f64::from(pts[j].x),
                m[1] + f64::from(pts[j].y),
                m[2] + f64::from(pts[j].z),
            ]
        });
        let mean = mean.map(|v| v / near.len() as f64);
        let mut cov = [[0.0f64; 3]; 3];
        for &(_, j) in &near {
            let d = [
                f64::from(pts[j].x) - mean[0],
                f64::from(pts[j].y) - mean[1],
                f64::from(pts[j].z) - mean[2],
            ];
            for r in 0..3 {
                for c in 0..3 {
                    cov[r][c] += d[r] * d[c];
                }
            }
        }
        let mut want = jacobi_smallest(cov);
        if want[0] * f64::from(p.x) + want[1] * f64::from(p.y) + want[2] * f64::from(p.z) > 0.0 {
            want = want.map(|v| -v);
        }
        let got = normals[i].map(f64::from);
        let dot = got[0] * want[0] + got[1] * want[1] + got[2] * want[2];
        assert!(
            dot > 0.999,
            "point {i}: {got:?} vs {want:?} ({} neighbours)",
            near.len()
        );
        checked += 1;
    }
    assert_eq!(result.estimated, checked);
    assert!(checked > 2000);
}
