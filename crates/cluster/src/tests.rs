#![allow(clippy::unwrap_used)]

use super::*;

fn ng(x: f32, y: f32, z: f32) -> Point {
    let mut p = Point::at(x, y, z);
    p.label = label::NOT_GROUND;
    p
}

fn euclid(tolerance_m: f32, min_points: u32, max_points: u32) -> Method {
    Method::Euclidean(EuclideanParams {
        tolerance_m,
        min_points,
        max_points,
    })
}

fn dbscan(eps_m: f32, min_points: u32) -> Method {
    Method::Dbscan(DbscanParams { eps_m, min_points })
}

fn bridging(tolerance_m: f32, min_points: u32, max_points: u32) -> Method {
    Method::RingBridging(RingBridgingParams {
        tolerance_m,
        min_points,
        max_points,
        ..RingBridgingParams::default()
    })
}

/// Runs `cluster` with room for `max_boxes` boxes; returns (result, ids, boxes).
fn run(
    method: Method,
    input: &[Point],
    max_boxes: usize,
) -> (ClusterResult, Vec<u16>, Vec<ClusterBox>) {
    let mut out = vec![Point::default(); input.len()];
    let mut boxes = vec![ClusterBox::default(); max_boxes];
    let r = cluster(
        &method,
        BoxFit::LShape,
        input,
        &mut out,
        &mut boxes,
        &mut Workspace::new(),
    )
    .unwrap();
    for (a, b) in input.iter().zip(&out) {
        let mut a = *a;
        a.cluster = b.cluster;
        // Bitwise: NaN coordinates are kept too.
        let bits = |p: &Point| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits());
        assert_eq!(bits(&a), bits(b));
        let mut b = *b;
        (a.x, a.y, a.z, b.x, b.y, b.z) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert_eq!(a, b, "every field but cluster is kept");
    }
    boxes.truncate(r.clusters);
    (r, out.iter().map(|p| p.cluster).collect(), boxes)
}

#[test]
fn empty_input_gives_nothing() {
    for m in [euclid(0.5, 1, 10), dbscan(0.5, 1), bridging(0.5, 1, 10)] {
        let (r, ids, boxes) = run(m, &[], 4);
        assert_eq!(r, ClusterResult::default());
        assert!(ids.is_empty() && boxes.is_empty());
    }
}

#[test]
fn one_point_is_one_cluster_or_noise() {
    let input = [ng(1.0, 2.0, 3.0)];
    let (r, ids, boxes) = run(euclid(0.5, 1, 10), &input, 4);
    assert_eq!((r.clusters, r.clustered_points, r.noise_points), (1, 1, 0));
    assert_eq!(ids, [1]);
    assert_eq!(boxes[0].centroid, [1.0, 2.0, 3.0]);
    assert_eq!(boxes[0].obb_size, [0.0; 3]);
    assert_eq!((boxes[0].id, boxes[0].point_count), (1, 1));
    let (r, ids, _) = run(dbscan(0.5, 2), &input, 4);
    assert_eq!((r.clusters, r.noise_points), (0, 1));
    assert_eq!(ids, [0]);
    let (r, _, _) = run(euclid(0.5, 2, 10), &input, 4);
    assert_eq!((r.clusters, r.rejected_clusters, r.noise_points), (0, 1, 1));
    let (r, ids, boxes) = run(bridging(0.5, 1, 10), &input, 4);
    assert_eq!((r.clusters, r.clustered_points, ids[0]), (1, 1, 1));
    assert_eq!(boxes[0].centroid, [1.0, 2.0, 3.0]);
    let (r, _, _) = run(bridging(0.5, 2, 10), &input, 4);
    assert_eq!((r.clusters, r.rejected_clusters, r.noise_points), (0, 1, 1));
}

#[test]
fn equal_points_are_one_cluster() {
    let input = vec![ng(4.0, -1.0, 0.5); 100];
    for m in [
        euclid(0.1, 1, 1000),
        dbscan(0.1, 100),
        bridging(0.1, 1, 1000),
    ] {
        let (r, ids, boxes) = run(m, &input, 4);
        assert_eq!((r.clusters, r.clustered_points), (1, 100), "{m:?}");
        assert!(ids.iter().all(|&c| c == 1));
        assert_eq!(boxes[0].aabb_min, boxes[0].aabb_max);
        assert_eq!(boxes[0].point_count, 100);
    }
    // 100 points, itself included: one short of 101 is noise.
    let (r, _, _) = run(dbscan(0.1, 101), &input, 4);
    assert_eq!((r.clusters, r.noise_points), (0, 100));
}

#[test]
fn spread_points_are_each_their_own_cluster() {
    let input: Vec<Point> = (0..50)
        .map(|i| ng(i as f32, (i % 3) as f32 * 7.0, 0.0))
        .collect();
    let (r, ids, boxes) = run(euclid(0.9, 1, 10), &input, 64);
    assert_eq!(r.clusters, 50);
    // Ids follow input order.
    assert_eq!(ids, (1..=50).collect::<Vec<u16>>());
    for (i, b) in boxes.iter().enumerate() {
        assert_eq!(b.id as usize, i + 1);
        assert_eq!(b.centroid, [input[i].x, input[i].y, input[i].z]);
    }
    let (r, _, _) = run(dbscan(0.9, 1), &input, 64);
    assert_eq!(r.clusters, 50);
    let (r, ids, _) = run(bridging(0.9, 1, 10), &input, 64);
    assert_eq!(r.clusters, 50);
    assert_eq!(
        ids,
        (1..=50).collect::<Vec<u16>>(),
        "ids follow input order"
    );
    let (r, _, _) = run(dbscan(0.9, 2), &input, 64);
    assert_eq!((r.clusters, r.noise_points), (0, 50));
}

#[test]
fn only_finite_non_ground_points_are_clustered() {
    let mut input = vec![ng(0.0, 0.0, 0.0), ng(0.1, 0.0, 0.0), ng(0.2, 0.0, 0.0)];
    input.push(ng(f32::NAN, 0.0, 0.0));
    input.push(ng(0.1, f32::INFINITY, 0.0));
    input.push(ng(0.1, 0.0, f32::NEG_INFINITY));
    let mut ground = Point::at(0.05, 0.0, 0.0);
    ground.label = label::GROUND;
    input.push(ground);
    input.push(Point::at(0.15, 0.0, 0.0)); // unlabelled
    for m in [euclid(0.15, 1, 10), dbscan(0.15, 2), bridging(0.15, 1, 10)] {
        let (r, ids, boxes) = run(m, &input, 4);
        assert_eq!(ids, [1, 1, 1, 0, 0, 0, 0, 0], "{m:?}");
        assert_eq!((r.candidate_points, r.invalid_points), (3, 3));
        assert_eq!(boxes[0].point_count, 3);
        assert!(boxes[0].obb_size.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn hand_made_cloud_partitions_exactly() {
    // Chain A (7 points, 0.2 apart), pair B, a lone point, chain C (4 points); input
    // order interleaved so ids must follow first appearance.
    let a: Vec<Point> = (0..7).map(|i| ng(0.2 * i as f32, 0.0, 0.0)).collect();
    let b = [ng(10.0, 0.0, 0.0), ng(10.0, 0.25, 0.0)];
    let lone = ng(-5.0, -5.0, 1.0);
    let c: Vec<Point> = (0..4).map(|i| ng(0.0, 5.0, 0.3 * i as f32)).collect();
    let input = vec![
        c[0], a[0], b[0], a[1], lone, a[2], a[3], c[1], a[4], b[1], a[5], c[2], a[6], c[3],
    ];
    let (r, ids, boxes) = run(euclid(0.35, 1, 100), &input, 8);
    assert_eq!(ids, [1, 2, 3, 2, 4, 2, 2, 1, 2, 3, 2, 1, 2, 1]);
    assert_eq!(r.clusters, 4);
    assert_eq!(
        boxes.iter().map(|b| b.point_count).collect::<Vec<_>>(),
        [4, 7, 2, 1]
    );
    // Size filter: only 2..=5 survive; renumbered in the same order.
    let (r, ids, _) = run(euclid(0.35, 2, 5), &input, 8);
    assert_eq!(ids, [1, 0, 2, 0, 0, 0, 0, 1, 0, 2, 0, 1, 0, 1]);
    assert_eq!((r.clusters, r.rejected_clusters, r.noise_points), (2, 2, 8));
    // The tolerance is strict: 0.2 apart is not closer than 0.2 (f64 decides, and
    // 0.2f32 - 0.0 is exactly 0.2f32).
    let pair = [ng(0.0, 0.0, 0.0), ng(0.2, 0.0, 0.0)];
    assert_eq!(run(euclid(0.2, 1, 10), &pair, 4).1, [1, 2]);
    assert_eq!(run(euclid(0.2000001, 1, 10), &pair, 4).1, [1, 1]);
}

#[test]
fn dbscan_border_point_joins_the_first_cluster_and_noise_stays_out() {
    // Two dense groups 1.0 apart with a bridge point at 0.5 from the last point of
    // each: not core itself (2 neighbours + itself < 4), so it borders both and must
    // join the cluster whose first core point comes first in input order.
    let left: Vec<Point> = (0..4)
        .map(|i| ng(-0.5 - 0.1 * i as f32, 0.0, 0.0))
        .collect();
    let right: Vec<Point> = (0..4).map(|i| ng(0.5 + 0.1 * i as f32, 0.0, 0.0)).collect();
    let bridge = ng(0.0, 0.0, 0.0);
    let noise = ng(0.0, 3.0, 0.0);
    let method = dbscan(0.55, 4);
    let mut input = vec![bridge, noise];
    input.extend(&right);
    input.extend(&left);
    let (r, ids, _) = run(method, &input, 4);
    assert_eq!(ids, [1, 0, 1, 1, 1, 1, 2, 2, 2, 2]);
    assert_eq!((r.clusters, r.noise_points, r.clustered_points), (2, 1, 9));
    let mut input = vec![bridge, noise];
    input.extend(&left);
    input.extend(&right);
    let (_, ids, _) = run(method, &input, 4);
    assert_eq!(ids, [1, 0, 1, 1, 1, 1, 2, 2, 2, 2]);
}

#[test]
fn more_clusters_than_boxes_keeps_the_largest() {
    // Clusters of sizes 1..=6 in input order, 5 m apart; room for 3 boxes.
    let mut input = Vec::new();
    for size in 1..=6 {
        for k in 0..size {
            input.push(ng(5.0 * size as f32, 0.1 * k as f32, 0.0));
        }
    }
    let (r, ids, boxes) = run(euclid(0.15, 1, 100), &input, 3);
    assert_eq!(
        (r.clusters, r.truncated_clusters, r.truncated_points),
        (3, 3, 6)
    );
    assert_eq!(r.clustered_points, 15);
    assert_eq!(
        boxes.iter().map(|b| b.point_count).collect::<Vec<_>>(),
        [4, 5, 6]
    );
    assert_eq!(boxes.iter().map(|b| b.id).collect::<Vec<_>>(), [1, 2, 3]);
    let expect: Vec<u16> = (1..=6u16)
        .flat_map(|size| std::iter::repeat_n(size.saturating_sub(3), size as usize))
        .collect();
    assert_eq!(ids, expect);
    // No boxes at all: everything truncated.
    let (r, ids, _) = run(euclid(0.15, 1, 100), &input, 0);
    assert_eq!(
        (r.clusters, r.truncated_clusters, r.truncated_points),
        (0, 6, 21)
    );
    assert!(ids.iter().all(|&c| c == 0));
}

#[test]
fn bad_parameters_and_short_output_are_refused() {
    assert_eq!(
        validate(&euclid(0.0, 1, 1)),
        Err(ClusterError::Radius { radius_m: 0.0 })
    );
    assert!(matches!(
        validate(&dbscan(f32::NAN, 1)),
        Err(ClusterError::Radius { .. })
    ));
    assert!(matches!(
        validate(&dbscan(f32::INFINITY, 1)),
        Err(ClusterError::Radius { .. })
    ));
    assert_eq!(validate(&dbscan(0.5, 0)), Err(ClusterError::MinPoints));
    assert_eq!(
        validate(&euclid(0.5, 5, 4)),
        Err(ClusterError::MaxPoints {
            min_points: 5,
            max_points: 4
        })
    );
    assert_eq!(
        validate(&bridging(0.5, 5, 4)),
        Err(ClusterError::MaxPoints {
            min_points: 5,
            max_points: 4
        })
    );
    assert!(matches!(
        validate(&bridging(-1.0, 1, 4)),
        Err(ClusterError::Radius { .. })
    ));
    for (spacing, gaps) in [
        (-0.1, 1.0),
        (f32::NAN, 1.0),
        (0.03, f32::INFINITY),
        (1e30, 1e30),
    ] {
        let m = Method::RingBridging(RingBridgingParams {
            ring_spacing_rad: spacing,
            ring_gaps: gaps,
            ..RingBridgingParams::default()
        });
        assert!(
            matches!(validate(&m), Err(ClusterError::RingBridging { .. })),
            "{spacing} {gaps}"
        );
    }
    assert_eq!(
        validate(&Method::RingBridging(RingBridgingParams::default())),
        Ok(())
    );
    assert_eq!(validate(&Method::default()), Ok(()));
    assert_eq!(validate(&Method::Dbscan(DbscanParams::default())), Ok(()));
    let input = [ng(0.0, 0.0, 0.0); 3];
    let mut out = [Point::default(); 2];
    assert_eq!(
        cluster(
            &Method::default(),
            BoxFit::Pca,
            &input,
            &mut out,
            &mut [],
            &mut Workspace::new()
        ),
        Err(ClusterError::OutputTooShort { needed: 3, got: 2 })
    );
}

#[test]
fn huge_and_tiny_coordinates_do_not_panic() {
    let input = [
        ng(3e38, -3e38, 1e30),
        ng(3e38, -3e38, 1e30),
        ng(-3e38, 3e38, -1e30),
        ng(1e-30, 0.0, 0.0),
        ng(0.0, 0.0, 0.0),
    ];
    for m in [
        euclid(1e-6, 1, 10),
        dbscan(1e30, 2),
        dbscan(1e-20, 2),
        bridging(1e-6, 1, 10),
        bridging(1e30, 1, 10),
    ] {
        let (r, _, boxes) = run(m, &input, 8);
        assert_eq!(r.candidate_points, 5);
        assert!(boxes.iter().all(|b| b.centroid.iter().all(|v| !v.is_nan())));
    }
    let (r, ids, _) = run(euclid(1e-6, 1, 10), &input, 8);
    assert_eq!(ids, [1, 1, 2, 3, 3]);
    assert_eq!(r.clusters, 3);
    // 3e38 m out, the vertical tolerance overflows to infinity: still no panic, and
    // the far points are joined only horizontally.
    let (r, ids, _) = run(bridging(1e-6, 1, 10), &input, 8);
    assert_eq!(ids, [1, 1, 2, 3, 3]);
    assert_eq!(r.clusters, 3);
}
