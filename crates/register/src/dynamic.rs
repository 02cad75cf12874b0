//! Change detection against a static map: a point with no map point within a
//! threshold is new (a car that drove in, a pedestrian).

use lidarflow_cloud::Point;

use crate::map::VoxelMap;
use crate::se3::Pose;

/// The [`Point::label`] value [`mark_dynamic`] writes. `lidarflow_cloud::label` has 0-2
/// (unlabelled, ground, not ground); this is meant to become `label::DYNAMIC = 3` there.
pub const LABEL_DYNAMIC: u8 = 3;

/// Sets `label` to [`LABEL_DYNAMIC`] on every point of `points` (sensor frame) that lies
/// farther than `threshold_m` from every point of `map` once moved by `map_from_sensor`,
/// and returns how many it marked. Other points keep their label; non-finite points are
/// never marked (they cannot be compared). A non-positive or non-finite threshold marks
/// nothing; one beyond [`crate::MAX_SEARCH_RING_VOXELS`] voxels is searched only that
/// far.
pub fn mark_dynamic(
    map: &VoxelMap,
    points: &mut [Point],
    map_from_sensor: &Pose,
    threshold_m: f32,
) -> usize {
    let is_new = new_point_test(map, map_from_sensor, threshold_m);
    let mut marked = 0;
    for p in points.iter_mut() {
        let xyz = [f64::from(p.x), f64::from(p.y), f64::from(p.z)];
        if xyz.iter().all(|c| c.is_finite()) && is_new(xyz) {
            p.label = LABEL_DYNAMIC;
            marked += 1;
        }
    }
    marked
}

/// [`mark_dynamic`] for the odometry: `xyz[i]` is point `points[index[i]]` after
/// deskewing (sensor frame at the frame's end); the label goes on the original point.
pub(crate) fn mark_indexed(
    map: &VoxelMap,
    points: &mut [Point],
    xyz: &[[f64; 3]],
    index: &[u32],
    map_from_sensor: &Pose,
    threshold_m: f32,
) -> usize {
    let is_new = new_point_test(map, map_from_sensor, threshold_m);
    let mut marked = 0;
    for (p, &i) in xyz.iter().zip(index) {
        if let Some(point) = points.get_mut(i as usize).filter(|_| is_new(*p)) {
            point.label = LABEL_DYNAMIC;
            marked += 1;
        }
    }
    marked
}

/// Whether a sensor-frame point has no map point within `threshold_m` once moved by
/// `map_from_sensor`; always false for a non-positive or non-finite threshold.
fn new_point_test<'m>(
    map: &'m VoxelMap,
    map_from_sensor: &Pose,
    threshold_m: f32,
) -> impl Fn([f64; 3]) -> bool + 'm {
    let iso = map_from_sensor.to_isometry();
    let valid = threshold_m.is_finite() && threshold_m > 0.0;
    move |p| {
        let q = iso * nalgebra::Point3::from(p);
        valid
            && map
                .distance_to_nearest_m([q.x, q.y, q.z], f64::from(threshold_m))
                .is_none()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use lidarflow_cloud::label;

    #[test]
    fn marks_only_what_the_map_lacks() {
        let mut map = VoxelMap::new(1.0, 20, 10_000).unwrap();
        let mut wall = Vec::new();
        for i in 0..40 {
            for j in 0..20 {
                wall.push(Point::at(10.0, -5.0 + 0.25 * i as f32, 0.25 * j as f32));
            }
        }
        map.insert_points(&wall);
        // The sensor 2 m along -y in the map: a wall point in the sensor frame is
        // at y + 2 there.
        let pose = Pose::from_translation_rotation_vector([0.0, -2.0, 0.0], [0.0; 3]);
        let mut scan = vec![
            Point::at(10.0, 3.0, 1.0),     // on the wall
            Point::at(6.0, 2.0, 1.0),      // 4 m in front of it: new
            Point::at(10.3, 2.0, 1.0),     // 0.3 m behind it: within 0.5 m
            Point::at(f32::NAN, 0.0, 0.0), // never marked
        ];
        scan[0].label = label::GROUND;
        assert_eq!(mark_dynamic(&map, &mut scan, &pose, 0.5), 1);
        assert_eq!(scan[0].label, label::GROUND);
        assert_eq!(scan[1].label, LABEL_DYNAMIC);
        assert_eq!(scan[2].label, label::UNLABELLED);
        assert_eq!(scan[3].label, label::UNLABELLED);
        // A threshold wider than a voxel still finds the wall 3 m away.
        assert_eq!(mark_dynamic(&map, &mut scan[1..2], &pose, 4.5), 0);
        assert_eq!(mark_dynamic(&map, &mut scan, &pose, f32::NAN), 0);
    }
}
