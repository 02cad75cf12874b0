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

/// Ring bridging at `tolerance_m` with the default object merge (or none).
fn merging(tolerance_m: f32, merge: bool) -> Method {
    Method::RingBridging(RingBridgingParams {
        tolerance_m,
        object_merge: merge.then(ObjectMergeParams::default),
        ..RingBridgingParams::default()
    })
}

/// A horizontal scan-ring slice across the line of sight (the sensor's x axis): points
/// every 5 cm at distance `x_m`, from `-half_width_m` to `+half_width_m` in y, height z.
fn slice(x_m: f32, half_width_m: f32, z_m: f32) -> Vec<Point> {
    let n = (2.0 * half_width_m / 0.05).round() as i32;
    (0..=n)
        .map(|k| ng(x_m, -half_width_m + 0.05 * k as f32, z_m))
        .collect()
}

/// An end-on car 20 m ahead as a VLP-16 sees it (sensor 1.73 m up): the body's front
/// face in two rings (0.4 and 0.7 m above the road) and, 1.5 m further back behind the
/// bonnet, the cabin's front in the ring above (1.3 m up).
fn end_on_car(front_x_m: f32) -> Vec<Point> {
    let mut car = slice(front_x_m, 0.9, -1.33);
    car.extend(slice(front_x_m, 0.9, -1.03));
    car.extend(slice(front_x_m + 1.5, 0.8, -0.43));
    car
}

/// A pedestrian (0.4 m wide, 1.7 m tall) at distance `x_m`, seen in three rings.
fn pedestrian(x_m: f32) -> Vec<Point> {
    let mut ped = Vec::new();
    for z in [-1.43, -0.73, -0.13] {
        ped.extend(slice(x_m, 0.2, z));
    }
    ped
}

fn distinct(ids: &[u16]) -> Vec<u16> {
    let mut d = ids.to_vec();
    d.sort_unstable();
    d.dedup();
    d
}

#[test]
fn object_merge_joins_an_end_on_cars_body_and_cabin() {
    let car = end_on_car(20.0);
    let (r, ids, _) = run(merging(0.34, false), &car, 8);
    assert_eq!(r.clusters, 2, "without the merge the cabin is apart");
    let cabin_start = ids.len() - slice(21.5, 0.8, 0.0).len();
    assert_ne!(ids[0], ids[cabin_start]);
    let (r, ids, boxes) = run(merging(0.34, true), &car, 8);
    assert_eq!(r.clusters, 1);
    assert!(ids.iter().all(|&c| c == 1));
    assert_eq!(boxes[0].point_count as usize, car.len());
    // The merged centroid lies between the face and the cabin.
    assert!(boxes[0].centroid[0] > 20.2 && boxes[0].centroid[0] < 21.3);
}

#[test]
fn object_merge_keeps_a_pedestrian_in_front_of_a_car_apart() {
    // 0.8 m in front of the car's face: the pedestrian is narrow and taller than it.
    let mut input = pedestrian(19.2);
    let ped_points = input.len();
    input.extend(end_on_car(20.0));
    let (r, ids, _) = run(merging(0.34, true), &input, 8);
    assert_eq!(r.clusters, 2);
    assert_eq!(distinct(&ids[..ped_points]), [1]);
    assert_eq!(distinct(&ids[ped_points..]), [2], "the car is still one");
}

#[test]
fn object_merge_keeps_a_pedestrian_in_front_of_a_wall_apart() {
    let mut input = pedestrian(19.2);
    let ped_points = input.len();
    for z in [-1.43, -0.73, -0.03, 0.67, 1.37] {
        input.extend(slice(20.0, 6.0, z));
    }
    let (r, ids, _) = run(merging(0.34, true), &input, 8);
    assert_eq!(r.clusters, 2);
    assert_eq!(distinct(&ids[..ped_points]), [1]);
    assert_eq!(distinct(&ids[ped_points..]), [2]);
    // A wall-wide slice in front of a car-sized one is not a car either.
    let mut input = slice(20.0, 4.0, -1.03);
    input.extend(slice(21.5, 0.8, -0.43));
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 2);
}

#[test]
fn object_merge_needs_the_nearer_part_lower_and_in_line() {
    // The cabin-like slice is nearer than the body: not a car's order.
    let mut input = slice(20.0, 0.8, -0.43);
    input.extend(slice(21.5, 0.9, -1.03));
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 2);
    // Side by side (no common bearings).
    let mut input = slice(20.0, 0.9, -1.03);
    input.extend(
        slice(21.5, 0.8, -0.43)
            .into_iter()
            .map(|p| ng(p.x, p.y + 2.5, p.z)),
    );
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 2);
    // Too far apart in range.
    let mut input = slice(20.0, 0.9, -1.03);
    input.extend(slice(22.5, 0.8, -0.43));
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 2);
    // Within min_range_m of the sensor.
    let near = end_on_car(3.0);
    assert_eq!(run(merging(0.34, true), &near, 8).0.clusters, 2);
}

#[test]
fn object_merge_does_not_chain_two_cars_in_a_row() {
    // Two end-on cars, the second 1 m behind the first one's cabin: each car joins
    // its own cabin, but the union of both is longer than a car.
    let mut input = end_on_car(20.0);
    let first = input.len();
    input.extend(end_on_car(23.0));
    let (r, ids, _) = run(merging(0.34, true), &input, 8);
    assert_eq!(r.clusters, 2);
    assert_eq!(distinct(&ids[..first]), [1]);
    assert_eq!(distinct(&ids[first..]), [2]);
}

#[test]
fn object_merge_behind_the_sensor_and_across_the_bearing_seam() {
    // The same car straight behind (bearing ±180°: the slices straddle the seam).
    let behind: Vec<Point> = end_on_car(20.0)
        .into_iter()
        .map(|p| ng(-p.x, p.y, p.z))
        .collect();
    let (r, ids, _) = run(merging(0.34, true), &behind, 8);
    assert_eq!(r.clusters, 1);
    assert!(ids.iter().all(|&c| c == 1));
}

#[test]
fn object_merge_parameters_are_checked() {
    let good = ObjectMergeParams::default();
    for bad in [
        ObjectMergeParams {
            max_gap_m: -1.0,
            ..good
        },
        ObjectMergeParams {
            min_overlap: 1.5,
            ..good
        },
        ObjectMergeParams {
            max_length_m: 0.0,
            ..good
        },
        ObjectMergeParams {
            max_height_m: f32::NAN,
            ..good
        },
        ObjectMergeParams {
            min_range_m: f32::INFINITY,
            ..good
        },
    ] {
        let m = Method::RingBridging(RingBridgingParams {
            object_merge: Some(bad),
            ..RingBridgingParams::default()
        });
        assert!(
            matches!(validate(&m), Err(ClusterError::ObjectMerge { .. })),
            "{bad:?}"
        );
    }
    assert_eq!(validate(&merging(0.3, true)), Ok(()));
}

#[test]
fn object_merge_survives_degenerate_input() {
    let input = [
        ng(3e38, -3e38, 1e30),
        ng(3e38, -3e38, 1e30),
        ng(-3e38, 3e38, -1e30),
        ng(0.0, 0.0, 0.0),
        ng(0.0, 0.0, 0.0),
        ng(f32::NAN, 0.0, 0.0),
        ng(1e-30, 0.0, 0.0),
    ];
    for tol in [1e-6, 0.34, 1e30] {
        let (r, _, boxes) = run(merging(tol, true), &input, 8);
        assert_eq!(r.invalid_points, 1);
        assert!(boxes.iter().all(|b| b.centroid.iter().all(|v| !v.is_nan())));
    }
    assert_eq!(run(merging(0.34, true), &[], 8).0.clusters, 0);
}

#[test]
fn object_merge_keeps_a_pedestrian_in_front_of_a_van_apart() {
    // A van's roof (2.1 m) is above the pedestrian's head, so only the pedestrian's
    // width (0.4 m, below min_part_width_m) tells them apart.
    let mut input = pedestrian(19.2);
    let ped_points = input.len();
    let mut van = slice(20.0, 0.9, -1.33);
    van.extend(slice(20.0, 0.9, -1.03));
    van.extend(slice(20.9, 0.8, -0.43));
    van.extend(slice(20.9, 0.8, 0.27));
    input.extend(van);
    let (r, ids, _) = run(merging(0.34, true), &input, 8);
    assert_eq!(r.clusters, 2);
    assert_eq!(distinct(&ids[..ped_points]), [1]);
    assert_eq!(distinct(&ids[ped_points..]), [2]);
}

#[test]
fn object_merge_needs_enough_common_bearings() {
    // The cabin-like slice shifted sideways so that only 0.3 m of its 1.6 m lies on
    // the body's bearings: less than min_overlap (half the narrower).
    let mut input = slice(20.0, 0.9, -1.03);
    input.extend(
        slice(21.5, 0.8, -0.43)
            .into_iter()
            .map(|p| ng(p.x, p.y + 1.5, p.z)),
    );
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 2);
    // Shifted by 0.5 m, most of it is in line: one car.
    let mut input = slice(20.0, 0.9, -1.03);
    input.extend(
        slice(21.5, 0.8, -0.43)
            .into_iter()
            .map(|p| ng(p.x, p.y + 0.5, p.z)),
    );
    assert_eq!(run(merging(0.34, true), &input, 8).0.clusters, 1);
}
