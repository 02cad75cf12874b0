//! On a simulated VLP-16 street frame: the voxel grid equals a straightforward
//! implementation of Open3D's, and the outlier filters equal brute force on a part of
//! the frame.
#![allow(clippy::unwrap_used)]

mod common;

use std::collections::HashMap;

use common::reference::{kept_mask, radius_kept, statistical_kept};
use lidarflow_cloud::Point;
use lidarflow_filter::{apply, Step, Workspace};

/// Three street layouts: the first is the one the other tests use.
const SEEDS: [u64; 3] = [common::frames::STREET_SEED, 8, 11];

/// The first whole revolution of the street drive in the street of `seed`.
fn street_frame(seed: u64) -> Vec<Point> {
    common::frames::street_frames_of(seed, 1).remove(0)
}

fn run(steps: &[Step], input: &[Point]) -> Vec<Point> {
    let mut out = vec![Point::default(); input.len()];
    let n = apply(steps, input, &mut out, &mut Workspace::new()).unwrap();
    out.truncate(n);
    out
}

#[test]
fn voxel_grid_equals_open3ds_definition() {
    for seed in SEEDS {
        voxel_grid_equals_open3ds_definition_on(&street_frame(seed));
    }
}

fn voxel_grid_equals_open3ds_definition_on(frame: &[Point]) {
    for leaf_m in [0.05f32, 0.1, 0.3] {
        // Open3D's VoxelDownSample written plainly: f64, floor((p - (min - leaf/2)) / leaf).
        let leaf = f64::from(leaf_m);
        let min: Vec<f64> = (0..3)
            .map(|a| {
                frame
                    .iter()
                    .map(|p| f64::from([p.x, p.y, p.z][a]))
                    .fold(f64::INFINITY, f64::min)
                    - leaf * 0.5
            })
            .collect();
        let mut voxels: HashMap<[i64; 3], (usize, [f64; 3], u64, usize)> = HashMap::new();
        for (i, p) in frame.iter().enumerate() {
            let c = [p.x, p.y, p.z];
            let key = [0, 1, 2].map(|a| ((f64::from(c[a]) - min[a]) / leaf).floor() as i64);
            let v = voxels.entry(key).or_insert((i, [0.0; 3], 0, 0));
            for (sum, &value) in v.1.iter_mut().zip(&c) {
                *sum += f64::from(value);
            }
            v.2 += u64::from(p.intensity);
            v.3 += 1;
        }
        let mut expected: Vec<_> = voxels.into_values().collect();
        expected.sort_by_key(|v| v.0);
        let got = run(&[Step::Voxel { leaf_m }], frame);
        assert_eq!(got.len(), expected.len(), "leaf {leaf_m}");
        for (g, (first, sum, intensity, count)) in got.iter().zip(&expected) {
            let n = *count as f64;
            assert_eq!(
                (g.x, g.y, g.z),
                (
                    (sum[0] / n) as f32,
                    (sum[1] / n) as f32,
                    (sum[2] / n) as f32
                )
            );
            assert_eq!(
                u64::from(g.intensity),
                (intensity + *count as u64 / 2) / *count as u64
            );
            let f = frame[*first];
            assert_eq!(
                (g.ring, g.time_offset_ns, g.return_index, g.label),
                (f.ring, f.time_offset_ns, f.return_index, f.label)
            );
        }
        assert!(got.len() < frame.len() && got.len() > frame.len() / 10);
    }
}

#[test]
fn outlier_filters_equal_brute_force_on_part_of_a_street_frame() {
    for seed in SEEDS {
        outlier_filters_equal_brute_force_on(&street_frame(seed));
    }
}

fn outlier_filters_equal_brute_force_on(frame: &[Point]) {
    // Every 7th point of the frame's nearer half: about 2 k points of road, curb, cars
    // and facades, with the density falloff of a real scan.
    let part = run(
        &[
            Step::CropRange {
                min_m: 0.0,
                max_m: 25.0,
            },
            Step::EveryK { k: 7 },
        ],
        frame,
    );
    assert!(part.len() > 1_500, "{}", part.len());
    for (radius_m, min_neighbors) in [(0.5f32, 3usize), (0.3, 1), (1.0, 10)] {
        let out = run(
            &[Step::Radius {
                radius_m,
                min_neighbors,
            }],
            &part,
        );
        assert_eq!(
            kept_mask(&part, &out),
            radius_kept(&part, radius_m, min_neighbors)
        );
    }
    for (k, std_ratio) in [(20usize, 2.0f32), (8, 1.0), (50, 0.5)] {
        let out = run(&[Step::Statistical { k, std_ratio }], &part);
        let got = kept_mask(&part, &out);
        let expected = statistical_kept(&part, k, std_ratio);
        let removed = got.iter().filter(|&&g| !g).count();
        assert!(
            removed > 0 && removed < part.len() / 4,
            "k {k}: removed {removed}"
        );
        for (i, (&g, &(e, margin))) in got.iter().zip(&expected).enumerate() {
            if margin > 1e-5 {
                assert_eq!(g, e, "k {k}, point {i}, margin {margin}");
            }
        }
    }
}
