//! Point cloud filters: crops, voxel grid, downsampling and outlier removal (pure).
//!
//! A filter chain is a list of [`Step`]s applied in order by [`apply`]: slices in, the
//! result written into a buffer the caller gives (the shared-memory frame), no files,
//! clocks or threads, and no allocation per frame once a [`Workspace`] has seen the
//! largest frame. [`validate`] checks the parameters with messages a graph file's
//! author can act on.
//!
//! ```
//! use lidarflow_cloud::Point;
//! use lidarflow_filter::{apply, Step, Workspace};
//!
//! let input = [Point::at(1.0, 0.0, 0.0), Point::at(f32::NAN, 0.0, 0.0), Point::at(50.0, 0.0, 0.0)];
//! let steps = [Step::RemoveInvalid, Step::CropRange { min_m: 0.5, max_m: 40.0 }];
//! let mut out = [Point::default(); 3];
//! let mut ws = Workspace::new();
//! let n = apply(&steps, &input, &mut out, &mut ws)?;
//! assert_eq!(&out[..n], &[Point::at(1.0, 0.0, 0.0)]);
//! assert_eq!(ws.stats()[0].output, 2);
//! # Ok::<(), lidarflow_filter::FilterError>(())
//! ```
//!
//! # What each step keeps
//!
//! Every step except [`Step::Voxel`] outputs a subset of its input **in input order**,
//! each point unchanged (all fields: ring, time, return index, label, cluster ...).
//! Steps that look at coordinates (the crops, the voxel grid and both outlier filters)
//! drop points with a NaN or infinite coordinate; [`Step::EveryK`] and
//! [`Step::Random`] pick by index and keep whatever they pick.
//!
//! - [`Step::RemoveInvalid`]: drops points with a NaN or infinite coordinate, and
//!   points at exactly (0, 0, 0) (sensors report "no return" as range 0).
//! - [`Step::CropRange`]: keeps `min_m <= range <= max_m`, range as
//!   [`Point::range_m`] computes it.
//! - [`Step::CropBox`]: a point is inside when `min_m[a] <= p[a] <= max_m[a]` on all
//!   three axes; keeps the inside (`keep_inside`, a region of interest) or the outside
//!   (the robot's own body).
//! - [`Step::CropHeight`]: keeps `min_z_m <= z <= max_z_m`.
//! - [`Step::Voxel`]: Open3D's `voxel_down_sample` (`PointCloud::VoxelDownSample` in
//!   Open3D's `geometry/PointCloud.cpp`): the grid starts half a leaf below the
//!   cloud's minimum corner, `index = floor((p - (min - leaf / 2)) / leaf)` in f64, and
//!   each occupied voxel becomes one point at the mean of its points' coordinates
//!   (summed in f64 in input order, as Open3D does) with their mean intensity, rounded
//!   half up. Every other field (ring, time offset, return index, cluster, label) is
//!   that of the voxel's **first point in input order**. Voxels are output in the
//!   order of their first point (Open3D's order is its hash map's; compare as sets).
//! - [`Step::EveryK`]: Open3D's `uniform_down_sample`: points 0, k, 2k, ...
//! - [`Step::Random`]: exactly `floor(keep_fraction * n)` points (Open3D's
//!   `random_down_sample` count), a uniformly random subset drawn by Floyd's algorithm
//!   from a generator seeded by `seed` alone. It is therefore **frame-independent**:
//!   two frames of the same size keep the same indices, a frame re-filtered alone
//!   gives the same result, and a restarted node repeats itself exactly.
//! - [`Step::Statistical`]: Open3D's `remove_statistical_outlier`
//!   (`PointCloud::RemoveStatisticalOutliers`; the filter of Rusu et al., "Towards 3D
//!   Point Cloud Based Object Maps for Household Environments", RAS 2008, §4). For
//!   each point, the mean Euclidean distance to its `k` nearest points **counting the
//!   point itself** (Open3D queries k neighbours of the point, which include it at
//!   distance 0; so `k = 20` averages over 19 others and a 0). Over all n points:
//!   `mean = sum(d_i > 0) / n`, `std = sqrt(sum over d_i > 0 of (d_i - mean)^2 / (n -
//!   1))` (sample standard deviation, Bessel's correction, as Open3D). Kept: `0 <
//!   d_i < mean + std_ratio * std`, strictly; so a point whose k nearest all coincide
//!   with it (d_i = 0) is dropped, as in Open3D, and a cloud of one point keeps
//!   nothing. Exact k nearest: a kd-tree with leaf-batched searches (Friedman,
//!   Bentley and Finkel, "An Algorithm for Finding Best Matches in Logarithmic
//!   Expected Time", ACM TOMS 1977). Distances are f32 (Open3D: f64), so a point
//!   within about 1e-6 (relative) of the threshold may be decided differently: a tie.
//! - [`Step::Radius`]: Open3D's `remove_radius_outlier`
//!   (`PointCloud::RemoveRadiusOutliers`): kept when at least `min_neighbors`
//!   **other** points lie strictly within `radius_m` (Open3D counts the point itself
//!   and keeps `count > nb_points`; its search is `distance^2 < radius^2`). Exact: a
//!   hash grid with cells of the radius, so a point's neighbours are in its cell and
//!   the 26 around it; f64 distances.

mod crop;
mod radius;
mod sample;
mod statistical;
mod table;
mod voxel;

pub use lidarflow_cloud::Point;

/// Voxel leaf when a graph gives none, metres: 10 cm keeps curbs and poles while
/// cutting a VLP-16 street frame to about half its points.
pub const DEFAULT_VOXEL_LEAF_M: f32 = 0.1;

/// Neighbours (the point itself included) of the statistical filter when none are
/// given: Open3D's tutorial and PCL's documentation both use 20.
pub const DEFAULT_STATISTICAL_K: usize = 20;

/// Standard deviations above the mean distance a point may lie when none are given:
/// Open3D's tutorial value; it drops about 2-4 % of a street scan.
pub const DEFAULT_STD_RATIO: f32 = 2.0;

/// Radius of the radius filter when none is given, metres: a VLP-16's rings are
/// 2 degrees apart, i.e. 0.35 m at 10 m, so half a metre sees the neighbouring ring.
pub const DEFAULT_RADIUS_M: f32 = 0.5;

/// Other points needed within the radius when none is given: isolated returns (rain,
/// dust, multipath) have none or one.
pub const DEFAULT_MIN_NEIGHBORS: usize = 3;

/// Most points a frame may have: indices are stored as `u32`.
pub const MAX_POINTS: usize = u32::MAX as usize;

/// One filter, with its parameters. See the crate documentation for exact semantics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Step {
    /// Drop NaN / infinite coordinates and points at exactly the origin (range 0).
    RemoveInvalid,
    /// Keep points whose range from the sensor is in `[min_m, max_m]`.
    CropRange {
        /// Nearest range kept, metres, >= 0.
        min_m: f32,
        /// Farthest range kept, metres (may be infinite).
        max_m: f32,
    },
    /// Keep the points inside an axis-aligned box, or those outside it.
    CropBox {
        /// Minimum corner (x, y, z), metres, sensor frame.
        min_m: [f32; 3],
        /// Maximum corner (x, y, z), metres, sensor frame.
        max_m: [f32; 3],
        /// Keep the inside (region of interest) or the outside (the robot's body).
        keep_inside: bool,
    },
    /// Keep points with `min_z_m <= z <= max_z_m`.
    CropHeight {
        /// Lowest z kept, metres (may be -infinity).
        min_z_m: f32,
        /// Highest z kept, metres (may be +infinity).
        max_z_m: f32,
    },
    /// Replace the points of each voxel by their centroid.
    Voxel {
        /// Edge of a voxel, metres, > 0.
        leaf_m: f32,
    },
    /// Keep every k-th point, starting with the first.
    EveryK {
        /// Stride, >= 1.
        k: usize,
    },
    /// Keep a seeded random subset of `floor(keep_fraction * n)` points.
    Random {
        /// Fraction kept, in [0, 1].
        keep_fraction: f32,
        /// Generator seed.
        seed: u64,
    },
    /// Statistical outlier removal (Open3D semantics).
    Statistical {
        /// Nearest neighbours averaged, the point itself included, >= 2.
        k: usize,
        /// Standard deviations above the mean distance allowed, > 0.
        std_ratio: f32,
    },
    /// Radius outlier removal (Open3D semantics).
    Radius {
        /// Search radius, metres, > 0.
        radius_m: f32,
        /// Other points needed strictly within the radius, >= 1.
        min_neighbors: usize,
    },
}

impl Step {
    /// The step's name, as graph files spell it.
    pub const fn name(&self) -> &'static str {
        match self {
            Self::RemoveInvalid => "remove_invalid",
            Self::CropRange { .. } => "crop_range",
            Self::CropBox { .. } => "crop_box",
            Self::CropHeight { .. } => "crop_height",
            Self::Voxel { .. } => "voxel",
            Self::EveryK { .. } => "every_k",
            Self::Random { .. } => "random",
            Self::Statistical { .. } => "statistical",
            Self::Radius { .. } => "radius",
        }
    }
}

/// Why [`validate`] or [`apply`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FilterError {
    /// A step's parameter is out of its range.
    #[error("filter step {index} ({step}): {parameter} = {value} {requirement}")]
    InvalidParameter {
        /// Position of the step in the list, from 0.
        index: usize,
        /// The step's name ([`Step::name`]).
        step: &'static str,
        /// The parameter's name.
        parameter: &'static str,
        /// Its value (as f64, for the message).
        value: f64,
        /// What it must be, e.g. "must be > 0 and finite".
        requirement: &'static str,
    },
    /// The output buffer cannot hold what the last step may write.
    #[error("output buffer holds {capacity} points but the last filter step may write {needed}")]
    OutputTooSmall {
        /// Points the last step receives, so may write.
        needed: usize,
        /// `out.len()`.
        capacity: usize,
    },
    /// The frame has more points than a `u32` index can count.
    #[error("frame has {points} points, more than the {MAX_POINTS} a filter handles")]
    TooManyPoints {
        /// `input.len()`.
        points: usize,
    },
}

/// Points in and out of one step of the last [`apply`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepStats {
    /// Points the step received.
    pub input: usize,
    /// Points it wrote.
    pub output: usize,
}

/// Scratch memory for [`apply`], reused across frames: after the first frames of the
/// largest size, `apply` allocates nothing.
#[derive(Debug, Default)]
pub struct Workspace {
    ping: Vec<Point>,
    pong: Vec<Point>,
    stats: Vec<StepStats>,
    scratch: Scratch,
}

/// Per-algorithm scratch.
#[derive(Debug, Default)]
struct Scratch {
    voxel: voxel::VoxelScratch,
    radius: radius::RadiusScratch,
    statistical: statistical::StatisticalScratch,
    random: sample::RandomScratch,
}

impl Workspace {
    /// An empty workspace; it grows to the frames it sees.
    pub fn new() -> Self {
        Self::default()
    }

    /// Per-step point counts of the last successful [`apply`], in step order.
    pub fn stats(&self) -> &[StepStats] {
        &self.stats
    }
}

/// Checks every step's parameters; the first problem found is returned.
pub fn validate(steps: &[Step]) -> Result<(), FilterError> {
    for (index, step) in steps.iter().enumerate() {
        validate_step(index, step)?;
    }
    Ok(())
}

fn validate_step(index: usize, step: &Step) -> Result<(), FilterError> {
    let fail = |parameter: &'static str, value: f64, requirement: &'static str| {
        Err(FilterError::InvalidParameter {
            index,
            step: step.name(),
            parameter,
            value,
            requirement,
        })
    };
    const AXES_MIN: [&str; 3] = ["min_m.x", "min_m.y", "min_m.z"];
    const AXES_MAX: [&str; 3] = ["max_m.x", "max_m.y", "max_m.z"];
    match *step {
        Step::RemoveInvalid => {}
        Step::CropRange { min_m, max_m } => {
            if !(min_m.is_finite() && min_m >= 0.0) {
                return fail("min_m", min_m.into(), "must be >= 0 and finite");
            }
            if max_m.partial_cmp(&min_m) != Some(std::cmp::Ordering::Greater) {
                return fail("max_m", max_m.into(), "must be greater than min_m");
            }
        }
        Step::CropBox { min_m, max_m, .. } => {
            for axis in 0..3 {
                if min_m[axis].is_nan() {
                    return fail(AXES_MIN[axis], min_m[axis].into(), "must be a number");
                }
                if max_m[axis].partial_cmp(&min_m[axis]) != Some(std::cmp::Ordering::Greater) {
                    return fail(
                        AXES_MAX[axis],
                        max_m[axis].into(),
                        "must be greater than the same axis of min_m",
                    );
                }
            }
        }
        Step::CropHeight { min_z_m, max_z_m } => {
            if min_z_m.is_nan() {
                return fail("min_z_m", min_z_m.into(), "must be a number");
            }
            if max_z_m.partial_cmp(&min_z_m) != Some(std::cmp::Ordering::Greater) {
                return fail("max_z_m", max_z_m.into(), "must be greater than min_z_m");
            }
        }
        Step::Voxel { leaf_m } => {
            if !(leaf_m.is_finite() && leaf_m > 0.0) {
                return fail("leaf_m", leaf_m.into(), "must be > 0 and finite");
            }
        }
        Step::EveryK { k } => {
            if k == 0 {
                return fail("k", 0.0, "must be >= 1");
            }
        }
        Step::Random { keep_fraction, .. } => {
            if !(0.0..=1.0).contains(&keep_fraction) {
                return fail("keep_fraction", keep_fraction.into(), "must be in [0, 1]");
            }
        }
        Step::Statistical { k, std_ratio } => {
            if k < 2 {
                return fail(
                    "k",
                    k as f64,
                    "must be >= 2 (k counts the point itself, as in Open3D, so k = 1 drops every point)",
                );
            }
            if !(std_ratio.is_finite() && std_ratio > 0.0) {
                return fail("std_ratio", std_ratio.into(), "must be > 0 and finite");
            }
        }
        Step::Radius {
            radius_m,
            min_neighbors,
        } => {
            if !(radius_m.is_finite() && radius_m > 0.0) {
                return fail("radius_m", radius_m.into(), "must be > 0 and finite");
            }
            if min_neighbors == 0 {
                return fail("min_neighbors", 0.0, "must be >= 1");
            }
        }
    }
    Ok(())
}

/// Where the current step reads from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Source {
    Input,
    Ping,
    Pong,
}

/// Runs `steps` in order on `input` and writes the result into `out[..n]`, returning n.
///
/// Intermediate results alternate between two workspace buffers; the last step writes
/// straight into `out`, each output point once. `out` must hold as many points as the
/// last step receives (`input.len()` always suffices: no step adds points). No steps:
/// `input` is copied. Per-step counts are in [`Workspace::stats`] afterwards.
pub fn apply(
    steps: &[Step],
    input: &[Point],
    out: &mut [Point],
    ws: &mut Workspace,
) -> Result<usize, FilterError> {
    validate(steps)?;
    if input.len() > MAX_POINTS {
        return Err(FilterError::TooManyPoints {
            points: input.len(),
        });
    }
    ws.stats.clear();
    if steps.is_empty() {
        let Some(dst) = out.get_mut(..input.len()) else {
            return Err(FilterError::OutputTooSmall {
                needed: input.len(),
                capacity: out.len(),
            });
        };
        dst.copy_from_slice(input);
        return Ok(input.len());
    }
    let Workspace {
        ping,
        pong,
        stats,
        scratch,
    } = ws;
    let intermediate = steps.len() - 1;
    if intermediate >= 1 && ping.len() < input.len() {
        ping.resize(input.len(), Point::default());
    }
    if intermediate >= 2 && pong.len() < input.len() {
        pong.resize(input.len(), Point::default());
    }
    let mut len = input.len();
    let mut source = Source::Input;
    let mut index = 0;
    while index < steps.len() {
        // Consecutive point tests (the crops, `RemoveInvalid`) run as one pass.
        let mut tests = [crop::Test::Valid; crop::MAX_CHAIN];
        let mut run_len = 0;
        while run_len < crop::MAX_CHAIN {
            match steps.get(index + run_len).and_then(point_test) {
                Some(test) => tests[run_len] = test,
                None => break,
            }
            run_len += 1;
        }
        let end = index + run_len.max(1);
        let last = end == steps.len();
        let (src, dst, next): (&[Point], &mut [Point], Source) = match (source, last) {
            (Source::Input, true) => (input, &mut *out, Source::Input),
            (Source::Input, false) => (input, &mut ping[..], Source::Ping),
            (Source::Ping, true) => (&ping[..len], &mut *out, Source::Input),
            (Source::Ping, false) => (&ping[..len], &mut pong[..], Source::Pong),
            (Source::Pong, true) => (&pong[..len], &mut *out, Source::Input),
            (Source::Pong, false) => (&pong[..len], &mut ping[..], Source::Ping),
        };
        if dst.len() < src.len() {
            return Err(FilterError::OutputTooSmall {
                needed: src.len(),
                capacity: dst.len(),
            });
        }
        let dst = &mut dst[..src.len()];
        let written = if run_len > 0 {
            let mut passed = [0; crop::MAX_CHAIN];
            let written = crop::retain_chain(src, dst, &tests[..run_len], &mut passed);
            let mut received = src.len();
            for &output in &passed[..run_len] {
                stats.push(StepStats {
                    input: received,
                    output,
                });
                received = output;
            }
            written
        } else {
            let written = run_step(&steps[index], src, dst, scratch);
            stats.push(StepStats {
                input: src.len(),
                output: written,
            });
            written
        };
        len = written;
        source = next;
        index = end;
    }
    Ok(len)
}

/// The step as a point test, if it is one (a crop or `RemoveInvalid`).
fn point_test(step: &Step) -> Option<crop::Test> {
    match *step {
        Step::RemoveInvalid => Some(crop::Test::Valid),
        Step::CropRange { min_m, max_m } => Some(crop::Test::Range { min_m, max_m }),
        Step::CropBox {
            min_m,
            max_m,
            keep_inside,
        } => Some(crop::Test::Box {
            min_m,
            max_m,
            keep_inside,
            bounded: min_m.iter().chain(&max_m).all(|b| b.is_finite()),
        }),
        Step::CropHeight { min_z_m, max_z_m } => Some(crop::Test::Height { min_z_m, max_z_m }),
        _ => None,
    }
}

/// One validated step that is not a point test; `dst.len() == src.len()`.
fn run_step(step: &Step, src: &[Point], dst: &mut [Point], scratch: &mut Scratch) -> usize {
    match *step {
        // Point tests run through `crop::retain_chain` (see `apply`).
        Step::RemoveInvalid
        | Step::CropRange { .. }
        | Step::CropBox { .. }
        | Step::CropHeight { .. } => match point_test(step) {
            Some(test) => crop::retain_chain(src, dst, &[test], &mut [0; crop::MAX_CHAIN]),
            None => 0,
        },
        Step::Voxel { leaf_m } => voxel::voxel(src, dst, leaf_m, &mut scratch.voxel),
        Step::EveryK { k } => sample::every_k(src, dst, k),
        Step::Random {
            keep_fraction,
            seed,
        } => sample::random(src, dst, keep_fraction, seed, &mut scratch.random),
        Step::Statistical { k, std_ratio } => {
            statistical::statistical(src, dst, k, std_ratio, &mut scratch.statistical)
        }
        Step::Radius {
            radius_m,
            min_neighbors,
        } => radius::radius(src, dst, radius_m, min_neighbors, &mut scratch.radius),
    }
}

/// All three coordinates are finite.
#[inline]
pub(crate) fn is_finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Minimum and maximum corner of the finite points, or `None` when there are none.
pub(crate) fn finite_bounds(points: &[Point]) -> Option<([f32; 3], [f32; 3])> {
    let mut min = [f32::INFINITY; 3];
    let mut max = [f32::NEG_INFINITY; 3];
    let mut any = false;
    for p in points {
        if is_finite(p) {
            any = true;
            min = [min[0].min(p.x), min[1].min(p.y), min[2].min(p.z)];
            max = [max[0].max(p.x), max[1].max(p.y), max[2].max(p.z)];
        }
    }
    any.then_some((min, max))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn run(steps: &[Step], input: &[Point]) -> Vec<Point> {
        let mut out = vec![Point::default(); input.len()];
        let n = apply(steps, input, &mut out, &mut Workspace::new()).unwrap();
        out.truncate(n);
        out
    }

    fn tagged(points: &[[f32; 3]]) -> Vec<Point> {
        points
            .iter()
            .enumerate()
            .map(|(i, &[x, y, z])| Point {
                x,
                y,
                z,
                intensity: 10 * i as u16,
                ring: i as u8,
                return_index: 1,
                time_offset_ns: 1000 * i as u32,
                cluster: 7,
                label: 2,
                sensor: 0,
            })
            .collect()
    }

    #[test]
    fn no_steps_copies_the_input() {
        let input = tagged(&[[1.0, 2.0, 3.0], [f32::NAN, 0.0, 0.0]]);
        let out = run(&[], &input);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0], input[0]);
        assert!(out[1].x.is_nan());
    }

    #[test]
    fn remove_invalid_drops_nan_infinite_and_zero_range() {
        let input = tagged(&[
            [1.0, 0.0, 0.0],
            [f32::NAN, 0.0, 0.0],
            [0.0, f32::INFINITY, 0.0],
            [0.0, 0.0, f32::NEG_INFINITY],
            [0.0, 0.0, 0.0],
            [0.0, 0.0, -0.0],
            [0.0, 1e-30, 0.0],
        ]);
        let out = run(&[Step::RemoveInvalid], &input);
        assert_eq!(out, vec![input[0], input[6]]);
    }

    #[test]
    fn crop_range_is_inclusive_and_keeps_fields() {
        let input = tagged(&[
            [0.5, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 3.0, 4.0],
            [6.0, 0.0, 0.0],
        ]);
        let out = run(
            &[Step::CropRange {
                min_m: 1.0,
                max_m: 5.0,
            }],
            &input,
        );
        assert_eq!(out, vec![input[1], input[2]]);
        let unbounded = run(
            &[Step::CropRange {
                min_m: 0.0,
                max_m: f32::INFINITY,
            }],
            &input,
        );
        assert_eq!(unbounded, input);
    }

    #[test]
    fn crop_box_keeps_the_inside_or_the_outside() {
        let input = tagged(&[
            [0.0, 0.0, 0.0],
            [1.0, 1.0, 1.0],
            [1.5, 0.0, 0.0],
            [0.0, -1.0001, 0.0],
            [f32::NAN, 0.0, 0.0],
            [f32::INFINITY, 0.0, 0.0],
        ]);
        let body = |keep_inside| Step::CropBox {
            min_m: [-1.0, -1.0, -1.0],
            max_m: [1.0, 1.0, 1.0],
            keep_inside,
        };
        assert_eq!(run(&[body(true)], &input), vec![input[0], input[1]]);
        assert_eq!(run(&[body(false)], &input), vec![input[2], input[3]]);
        // An unbounded side admits no infinite point either.
        let half_space = Step::CropBox {
            min_m: [0.5, f32::NEG_INFINITY, f32::NEG_INFINITY],
            max_m: [f32::INFINITY; 3],
            keep_inside: true,
        };
        assert_eq!(run(&[half_space], &input), vec![input[1], input[2]]);
    }

    #[test]
    fn crop_height_is_inclusive() {
        let input = tagged(&[
            [0.0, 0.0, -2.0],
            [0.0, 0.0, -1.5],
            [f32::NAN, 0.0, 0.0],
            [0.0, 0.0, 2.0],
            [0.0, 0.0, 2.5],
        ]);
        let out = run(
            &[Step::CropHeight {
                min_z_m: -1.5,
                max_z_m: 2.0,
            }],
            &input,
        );
        assert_eq!(out, vec![input[1], input[3]]);
    }

    #[test]
    fn every_step_survives_empty_one_equal_and_nan_inputs() {
        let all_steps = [
            Step::RemoveInvalid,
            Step::CropRange {
                min_m: 0.0,
                max_m: 100.0,
            },
            Step::CropBox {
                min_m: [-1.0; 3],
                max_m: [1.0; 3],
                keep_inside: false,
            },
            Step::CropHeight {
                min_z_m: -5.0,
                max_z_m: 5.0,
            },
            Step::Voxel { leaf_m: 0.1 },
            Step::EveryK { k: 3 },
            Step::Random {
                keep_fraction: 0.5,
                seed: 9,
            },
            Step::Statistical {
                k: 4,
                std_ratio: 1.0,
            },
            Step::Radius {
                radius_m: 0.5,
                min_neighbors: 2,
            },
        ];
        let nan = Point::at(f32::NAN, f32::NAN, f32::NAN);
        let clouds = [
            vec![],
            vec![Point::at(2.0, 0.0, 0.0)],
            vec![Point::at(2.0, 2.0, 2.0); 50],
            vec![nan; 20],
            (0..40)
                .map(|i| {
                    if i % 3 == 0 {
                        nan
                    } else {
                        Point::at(2.0 + i as f32 * 0.01, 0.0, 0.0)
                    }
                })
                .collect(),
            vec![
                Point::at(f32::MAX, f32::MIN, 1e30),
                Point::at(-f32::MAX, 0.0, 0.0),
                Point::at(1.0, 1.0, 1.0),
            ],
        ];
        for cloud in &clouds {
            for step in &all_steps {
                let out = run(&[*step], cloud);
                assert!(out.len() <= cloud.len(), "{step:?}");
                if !matches!(step, Step::EveryK { .. } | Step::Random { .. }) {
                    assert!(
                        out.iter().all(is_finite),
                        "{step:?} kept a non-finite point"
                    );
                }
            }
            // All of them chained, through both ping-pong buffers.
            let out = run(&all_steps, cloud);
            assert!(out.iter().all(is_finite));
        }
    }

    #[test]
    fn chained_steps_equal_steps_applied_one_by_one() {
        let input: Vec<Point> = (0..500)
            .map(|i| {
                let t = i as f32 * 0.37;
                Point {
                    intensity: i as u16,
                    ..Point::at(t.sin() * 5.0, t.cos() * 5.0, (t * 0.1).sin())
                }
            })
            .collect();
        let steps = [
            Step::CropBox {
                min_m: [-1.0; 3],
                max_m: [1.0; 3],
                keep_inside: false,
            },
            Step::Voxel { leaf_m: 0.2 },
            Step::EveryK { k: 2 },
            Step::Statistical {
                k: 5,
                std_ratio: 1.5,
            },
            Step::Radius {
                radius_m: 0.8,
                min_neighbors: 1,
            },
        ];
        let mut expected = input.clone();
        for step in &steps {
            expected = run(&[*step], &expected);
        }
        let mut ws = Workspace::new();
        let mut out = vec![Point::default(); input.len()];
        let n = apply(&steps, &input, &mut out, &mut ws).unwrap();
        assert_eq!(&out[..n], &expected[..]);
        let stats = ws.stats();
        assert_eq!(stats.len(), steps.len());
        assert_eq!(stats[0].input, input.len());
        assert_eq!(stats.last().unwrap().output, n);
        for pair in stats.windows(2) {
            assert_eq!(pair[0].output, pair[1].input);
        }
    }

    #[test]
    fn consecutive_crops_in_one_pass_equal_the_steps_one_by_one() {
        // Points over several blocks of 64, with NaN, infinite and zero-range points.
        let input: Vec<Point> = (0..1000)
            .map(|i| {
                let t = i as f32 * 0.37;
                let mut p = Point {
                    intensity: i as u16,
                    ..Point::at(t.sin() * 8.0, t.cos() * 3.0, (t * 0.1).sin() * 2.0)
                };
                match i % 97 {
                    0 => p.x = f32::NAN,
                    1 => p.z = f32::INFINITY,
                    2 => (p.x, p.y, p.z) = (0.0, 0.0, 0.0),
                    _ => {}
                }
                p
            })
            .collect();
        let crops = [
            Step::RemoveInvalid,
            Step::CropBox {
                min_m: [-1.0, -0.6, -2.0],
                max_m: [1.0, 0.6, 0.5],
                keep_inside: false,
            },
            Step::CropRange {
                min_m: 0.5,
                max_m: 7.0,
            },
            Step::CropHeight {
                min_z_m: -1.5,
                max_z_m: 1.5,
            },
            Step::CropBox {
                min_m: [-6.0, f32::NEG_INFINITY, -3.0],
                max_m: [6.0, 2.5, 3.0],
                keep_inside: true,
            },
        ];
        // Runs of 1..=5 crops, alone, before and after another step, and longer
        // than one pass holds.
        let every_2 = Step::EveryK { k: 2 };
        let mut chains: Vec<Vec<Step>> = Vec::new();
        for len in 1..=crops.len() {
            chains.push(crops[..len].to_vec());
            chains.push([&crops[..len], &[every_2][..], &crops[..len]].concat());
        }
        chains.push(
            crops
                .iter()
                .cycle()
                .take(2 * crop::MAX_CHAIN + 3)
                .copied()
                .collect(),
        );
        for steps in &chains {
            let mut expected = input.clone();
            let mut expected_stats = Vec::new();
            for step in steps {
                let next = run(&[*step], &expected);
                expected_stats.push(StepStats {
                    input: expected.len(),
                    output: next.len(),
                });
                expected = next;
            }
            let mut ws = Workspace::new();
            let mut out = vec![Point::default(); input.len()];
            let n = apply(steps, &input, &mut out, &mut ws).unwrap();
            assert!(n < input.len(), "{steps:?} kept everything");
            assert_eq!(&out[..n], &expected[..], "{steps:?}");
            assert_eq!(ws.stats(), &expected_stats[..], "{steps:?}");
        }
    }

    #[test]
    fn output_must_hold_what_the_last_step_receives() {
        let input = vec![Point::at(1.0, 0.0, 0.0); 10];
        let mut ws = Workspace::new();
        let mut small = vec![Point::default(); 4];
        let error = apply(&[Step::EveryK { k: 5 }], &input, &mut small, &mut ws).unwrap_err();
        assert_eq!(
            error,
            FilterError::OutputTooSmall {
                needed: 10,
                capacity: 4
            }
        );
        // Enough once an earlier step has shrunk the frame.
        let steps = [Step::EveryK { k: 5 }, Step::RemoveInvalid];
        assert_eq!(apply(&steps, &input, &mut small, &mut ws), Ok(2));
    }

    #[test]
    fn validate_names_the_step_and_the_parameter() {
        let cases = [
            (
                Step::CropRange {
                    min_m: -1.0,
                    max_m: 5.0,
                },
                "min_m",
            ),
            (
                Step::CropRange {
                    min_m: 2.0,
                    max_m: 1.0,
                },
                "max_m",
            ),
            (
                Step::CropRange {
                    min_m: 0.0,
                    max_m: f32::NAN,
                },
                "max_m",
            ),
            (
                Step::CropBox {
                    min_m: [0.0; 3],
                    max_m: [1.0, 0.0, 1.0],
                    keep_inside: true,
                },
                "max_m.y",
            ),
            (
                Step::CropBox {
                    min_m: [0.0, 0.0, f32::NAN],
                    max_m: [1.0; 3],
                    keep_inside: true,
                },
                "min_m.z",
            ),
            (
                Step::CropHeight {
                    min_z_m: 1.0,
                    max_z_m: 1.0,
                },
                "max_z_m",
            ),
            (Step::Voxel { leaf_m: 0.0 }, "leaf_m"),
            (
                Step::Voxel {
                    leaf_m: f32::INFINITY,
                },
                "leaf_m",
            ),
            (Step::Voxel { leaf_m: f32::NAN }, "leaf_m"),
            (Step::EveryK { k: 0 }, "k"),
            (
                Step::Random {
                    keep_fraction: 1.5,
                    seed: 0,
                },
                "keep_fraction",
            ),
            (
                Step::Random {
                    keep_fraction: f32::NAN,
                    seed: 0,
                },
                "keep_fraction",
            ),
            (
                Step::Statistical {
                    k: 1,
                    std_ratio: 2.0,
                },
                "k",
            ),
            (
                Step::Statistical {
                    k: 20,
                    std_ratio: 0.0,
                },
                "std_ratio",
            ),
            (
                Step::Radius {
                    radius_m: -0.5,
                    min_neighbors: 3,
                },
                "radius_m",
            ),
            (
                Step::Radius {
                    radius_m: 0.5,
                    min_neighbors: 0,
                },
                "min_neighbors",
            ),
        ];
        for (step, parameter) in cases {
            let steps = [Step::RemoveInvalid, step];
            match validate(&steps) {
                Err(FilterError::InvalidParameter {
                    index,
                    step: name,
                    parameter: p,
                    ..
                }) => {
                    assert_eq!((index, name, p), (1, step.name(), parameter), "{step:?}");
                }
                other => panic!("{step:?}: {other:?}"),
            }
            let message = validate(&steps).unwrap_err().to_string();
            assert!(
                message.starts_with(&format!("filter step 1 ({}): {parameter} = ", step.name())),
                "{message}"
            );
            let mut out = [Point::default(); 1];
            assert!(apply(
                &steps,
                &[Point::at(1.0, 1.0, 1.0)],
                &mut out,
                &mut Workspace::new()
            )
            .is_err());
        }
        let good = [
            Step::RemoveInvalid,
            Step::CropRange {
                min_m: 0.0,
                max_m: f32::INFINITY,
            },
            Step::CropHeight {
                min_z_m: f32::NEG_INFINITY,
                max_z_m: 3.0,
            },
            Step::Voxel {
                leaf_m: DEFAULT_VOXEL_LEAF_M,
            },
            Step::EveryK { k: 1 },
            Step::Random {
                keep_fraction: 0.0,
                seed: 0,
            },
            Step::Random {
                keep_fraction: 1.0,
                seed: 0,
            },
            Step::Statistical {
                k: DEFAULT_STATISTICAL_K,
                std_ratio: DEFAULT_STD_RATIO,
            },
            Step::Radius {
                radius_m: DEFAULT_RADIUS_M,
                min_neighbors: DEFAULT_MIN_NEIGHBORS,
            },
        ];
        assert_eq!(validate(&good), Ok(()));
    }
}
