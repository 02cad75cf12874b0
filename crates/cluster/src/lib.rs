//! Obstacle clustering: Euclidean clusters, DBSCAN, and a box per cluster (pure).
//!
//! [`cluster`] partitions the non-ground points of a frame (`label ==
//! label::NOT_GROUND`) and writes every input point to the output with its
//! `cluster` id (1-based, 0 = none), plus one [`ClusterBox`] per cluster. Two methods:
//!
//! - [`Method::Euclidean`]: connected components of "closer than `tolerance_m`", kept
//!   when their size is within `[min_points, max_points]` (PCL's
//!   `EuclideanClusterExtraction`).
//! - [`Method::Dbscan`]: DBSCAN with Open3D's `cluster_dbscan` semantics, down to which
//!   cluster a border point joins and how clusters are numbered: on the same points,
//!   our `cluster - 1` equals Open3D's label (noise −1 is our 0). Identical on every
//!   frame of `bench/cluster`; only a pair whose distance is within one f64 rounding
//!   of eps could be decided differently (e.g. by a build of Open3D that fuses
//!   multiply-adds).
//!
//! - [`Method::RingBridging`]: Euclidean clustering whose vertical tolerance grows
//!   with range to bridge the gap between adjacent scan rings
//!   ([`RingBridgingParams`]), filtered by size like Euclidean clustering. On the
//!   simulated VLP-16 street at 0.4 m it splits far cars less (car precision 0.34 ->
//!   0.54, recall 0.867 -> 0.889; pedestrian precision 0.71 -> 1.0, recall 0.884 ->
//!   0.853; `bench/cluster/README.md`). With [`RingBridgingParams::object_merge`]
//!   ([`ObjectMergeParams`]) it then joins clusters that look like one car split
//!   along the line of sight (an end-on car's body face and, behind the bonnet, its
//!   cabin), never a pedestrian-sized one: at 0.34 m, through the full chain, car
//!   recall 0.883 -> 0.902 and pedestrians 0.919 within 30 m on the benchmark's
//!   street (on two other street layouts cars 0.896 and 0.882; 0.915, 0.910 and 0.906
//!   since the zone ground stopped taking far cars' lowest rings for ground). With
//!   [`RingBridgingParams::ring_neighbours`] ([`RingNeighbourParams`], the `ring`
//!   module) consecutive returns of a ring on one grazing surface join too, however
//!   far apart: the side of a far car parked along the street stays with its car
//!   (cars 0.933 / 0.930 / 0.939 on those three streets, pedestrians 0.916 / 0.926 /
//!   0.923; worst of thirty layouts it was not tuned on: cars 0.914, from 0.888).
//!   With [`RingBridgingParams::wall_split`] ([`WallSplitParams`], the `split`
//!   module) a pedestrian within the tolerance of a facade or a tree splits off it:
//!   pedestrians 0.937 / 0.943 / 0.938 on the three streets, pooled over thirty
//!   untuned layouts 0.906-0.930 -> 0.923-0.942 per ten, cars unchanged, 0.4 % more
//!   clusters of other things.
//!
//! Neighbours are found with a grid of cells whose diagonal is just below the radius,
//! built by one radix sort of the points by cell (exact, and a cell's points are all
//! neighbours of each other, so most work is per cell; see the `cells` module for the
//! grid-DBSCAN papers it follows). Ring bridging uses vertical columns of the same
//! grid, each sorted by z.
//! "Closer than r" is `d < r` with d computed in f64, as Open3D (nanoflann) decides it.
//! All buffers live in a [`Workspace`]: after the first frames no call allocates.
//!
//! The ground normal is taken to be +z: the input is in the sensor frame of a
//! (roughly) level sensor after ground segmentation, so oriented boxes turn about z
//! and their height is the z extent. A tilted sensor should rotate its points into a
//! levelled frame first.
//!
//! [`estimate_normals`] (PCA normals facing the sensor, for point-to-plane ICP) uses
//! the same grid at a few cell sizes for an exact k-nearest-within-radius search.
//!
//! ```
//! use lidarflow_cloud::{label, ClusterBox, Point};
//! use lidarflow_cluster::{cluster, BoxFit, DbscanParams, Method, Workspace};
//!
//! let mut input: Vec<Point> = (0..20).map(|i| Point::at(5.0 + 0.1 * i as f32, 0.0, 0.5)).collect();
//! input.push(Point::at(20.0, 0.0, 0.5)); // alone: noise
//! for p in &mut input { p.label = label::NOT_GROUND; }
//! let mut out = vec![Point::default(); input.len()];
//! let mut boxes = [ClusterBox::default(); 8];
//! let method = Method::Dbscan(DbscanParams { eps_m: 0.3, min_points: 3 });
//! let r = cluster(&method, BoxFit::LShape, &input, &mut out, &mut boxes, &mut Workspace::new())?;
//! assert_eq!((r.clusters, r.clustered_points, r.noise_points), (1, 20, 1));
//! assert_eq!((out[0].cluster, out[20].cluster), (1, 0));
//! assert!((boxes[0].obb_size[0] - 1.9).abs() < 1e-3);
//! # Ok::<(), lidarflow_cluster::ClusterError>(())
//! ```

// Loops over the three axes index several arrays at once; an iterator is no clearer.
#![allow(clippy::needless_range_loop)]

mod boxes;
mod cells;
mod merge;
mod normals;
mod partition;
mod ring;
mod split;

use lidarflow_cloud::sort::{radix_sort_by_key, z_key};
use lidarflow_cloud::{label, ClusterBox, Point};

pub use boxes::{BoxFit, LSHAPE_MAX_FIT_POINTS, LSHAPE_MIN_POINTS, LSHAPE_STEPS_DEG};
pub use normals::{
    estimate_normals, NormalError, NormalResult, NormalWorkspace, MIN_NORMAL_NEIGHBOURS,
    NORMAL_GRID_LEVELS,
};

use cells::CellGrid;
use merge::MergeBuffers;
use partition::{PartitionBuffers, Radius};
use ring::RingNeighbours;
use split::SplitBuffers;

/// Default Euclidean tolerance, metres. On the simulated VLP-16 street
/// (`bench/cluster`), 0.4 m balances the two failure modes of an isotropic radius:
/// smaller splits cars into their scan rings (0.7 m apart at 20 m), larger merges
/// pedestrians into parked cars, poles and each other.
pub const DEFAULT_TOLERANCE_M: f32 = 0.4;
/// Default smallest Euclidean cluster, points: a pedestrian at 30 m shows a handful of
/// points; fewer than 3 is a stray return.
pub const DEFAULT_MIN_CLUSTER_POINTS: u32 = 3;
/// Default largest Euclidean cluster, points: a facade seen whole by a VLP-16 can hold
/// ~10 000 points; bigger components are terrain or a merge, not one obstacle.
pub const DEFAULT_MAX_CLUSTER_POINTS: u32 = 20_000;
/// Default DBSCAN radius, metres (the same reasoning as [`DEFAULT_TOLERANCE_M`]).
pub const DEFAULT_EPS_M: f32 = 0.4;
/// Default angle between adjacent scan rings of [`RingBridgingParams`], radians: the
/// VLP-16's 2°, the sparsest of the common spinning sensors (HDL-32E 1.33°, OS1-64
/// 0.35-0.7°): a denser sensor bridges less than it could, but never merges more
/// than the sensor's own ring gaps explain.
pub const DEFAULT_RING_SPACING_RAD: f32 = 2.0 * std::f32::consts::PI / 180.0;
/// Default vertical gaps bridged by [`RingBridgingParams`], in ring spacings at the
/// points' range: adjacent rings on a vertical surface are one spacing apart, on a
/// sloped hood or windscreen up to about 1.5 (`bench/cluster`).
pub const DEFAULT_RING_GAPS: f32 = 1.5;
/// Default DBSCAN density, points within eps including the point itself: 3 keeps
/// distant pedestrians and cars (5 lost 4-6 % of the cars in the street benchmark)
/// while isolated returns stay noise.
pub const DEFAULT_DBSCAN_MIN_POINTS: u32 = 3;

/// Default [`RingNeighbourParams::max_step_rad`]: 1.5 azimuth steps of a VLP-16 at
/// 600 rpm (0.2°), so two returns with one missing between them are not neighbours.
pub const DEFAULT_RING_MAX_STEP_RAD: f32 = 0.3 * std::f32::consts::PI / 180.0;
/// Default [`RingNeighbourParams::min_incidence_rad`]: 8°. Chosen on the street layouts
/// of seeds 201-210 (`bench/cluster/README.md`): 5° joined pedestrians to the wall
/// 0.4-0.5 m behind them, 10° left more car sides in pieces.
pub const DEFAULT_RING_MIN_INCIDENCE_RAD: f32 = 8.0 * std::f32::consts::PI / 180.0;
/// Default [`RingNeighbourParams::max_gap_m`], metres: a car side 8° off the beams at
/// 30 m has its returns 0.75 m apart.
pub const DEFAULT_RING_MAX_GAP_M: f32 = 1.0;

/// Ring neighbours ([`RingBridgingParams::ring_neighbours`]): two returns that follow
/// each other in one scan ring (same `ring`, `return_index` and `sensor`, nothing of
/// that ring between them in input order) are also joined when they lie on one
/// surface seen at a grazing angle, however far apart its returns are spaced:
/// at most `max_step_rad` apart in azimuth (no return missing between them), at most
/// `max_gap_m` apart horizontally, the segment between them at least
/// `min_incidence_rad` off the nearer one's line of sight (Bogoslavskyi and
/// Stachniss's β; a pedestrian's edge and the wall behind it are nearly along it), and
/// within the bridging's vertical tolerance.
///
/// It reads the input order, so it needs points in firing order, as lidarflow's drivers
/// emit them (Velodyne and Ouster: column by column), in their sensor's frame (the
/// line of sight starts at the origin). On the simulated street it keeps the grazing
/// sides of far cars in their car's cluster: car recall within 30 m pooled over
/// thirty layouts the values were not chosen on 0.906-0.912 -> 0.934-0.935 per ten,
/// pedestrians 0.906-0.930, 0-0.3 points less (`bench/cluster/README.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingNeighbourParams {
    /// Largest azimuth step between the two returns, radians: 1.5 × the sensor's
    /// horizontal resolution (VLP-16 at 600 rpm 0.3°, at 1200 rpm 0.6°; Ouster at
    /// 1024 columns 0.53°, at 2048 0.26°); in (0, π/2).
    pub max_step_rad: f32,
    /// Least angle between the segment and the nearer return's line of sight,
    /// radians; in [0, π/2).
    pub min_incidence_rad: f32,
    /// Largest horizontal distance between the two returns, metres; > 0.
    pub max_gap_m: f32,
}

impl Default for RingNeighbourParams {
    fn default() -> Self {
        Self {
            max_step_rad: DEFAULT_RING_MAX_STEP_RAD,
            min_incidence_rad: DEFAULT_RING_MIN_INCIDENCE_RAD,
            max_gap_m: DEFAULT_RING_MAX_GAP_M,
        }
    }
}

/// People in front of walls ([`RingBridgingParams::wall_split`], the `split` module):
/// a pedestrian within the tolerance of a facade or a tree is one component with it.
/// In a cluster at least `min_wall_height_m` tall, per bearing bin of
/// `bearing_bin_rad`, the wall's range is the nearest of the cluster's points more
/// than `person_height_m` above its lowest one; its points below that height and at
/// least `min_depth_m` nearer than the wall stand in front of it. Grouped by ring
/// bridging's relation among themselves, a group of at least `min_part_points` that
/// is at most `max_part_width_m` wide (x and y extent) becomes a cluster of its own
/// when the wall shows beside it: the cluster has low points in the two bins on
/// either side of it, and all of them are at least `min_depth_m` farther than it. Needs points in their sensor's frame (bearings and ranges from the
/// origin) and a level sensor, like the boxes. On the simulated street: pedestrian
/// recall within 30 m pooled over thirty layouts the values were not chosen on
/// 0.906-0.930 -> 0.923-0.942 per ten, cars unchanged, 0.4 % more clusters of other
/// things (`bench/cluster/README.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallSplitParams {
    /// Clusters at least this tall are walls, metres; > 0.
    pub min_wall_height_m: f32,
    /// Height above a wall cluster's lowest point that separates a person's points
    /// (below) from the wall seen above their head, metres; > 0.
    pub person_height_m: f32,
    /// Least distance, in range, in front of the wall, metres; >= 0.
    pub min_depth_m: f32,
    /// Bearing bins of the wall's range, radians; in [1e-4, π) (at most 62 832 bins).
    pub bearing_bin_rad: f32,
    /// Widest part (its larger x or y extent) that splits off, metres; > 0.
    pub max_part_width_m: f32,
    /// Fewest points of a part that splits off; >= 1 (the graph's cluster node sets
    /// its `min_cluster_points`: a smaller part would be dropped as noise).
    pub min_part_points: u32,
}

impl Default for WallSplitParams {
    fn default() -> Self {
        Self {
            min_wall_height_m: 2.5,
            person_height_m: 2.0,
            min_depth_m: 0.15,
            bearing_bin_rad: 0.4f32.to_radians(),
            max_part_width_m: 1.2,
            min_part_points: DEFAULT_MIN_CLUSTER_POINTS,
        }
    }
}

/// Parameters of Euclidean clustering.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EuclideanParams {
    /// Two points closer than this are in the same cluster, metres.
    pub tolerance_m: f32,
    /// Clusters with fewer points are dropped (their points get cluster 0).
    pub min_points: u32,
    /// Clusters with more points are dropped (their points get cluster 0).
    pub max_points: u32,
}

impl Default for EuclideanParams {
    fn default() -> Self {
        Self {
            tolerance_m: DEFAULT_TOLERANCE_M,
            min_points: DEFAULT_MIN_CLUSTER_POINTS,
            max_points: DEFAULT_MAX_CLUSTER_POINTS,
        }
    }
}

/// Parameters of Euclidean clustering with a range-adaptive vertical tolerance.
///
/// Two points are neighbours when their horizontal distance is below `tolerance_m` and
/// their height difference is below `max(tolerance_m, ring_gaps × ring_spacing_rad ×
/// r)`, r the smaller of their horizontal ranges from the sensor: the gap between
/// adjacent scan rings on a vertical surface at range r is about `ring_spacing_rad ×
/// r` (0.7 m at 20 m on a VLP-16), so an object's rings stay one cluster however far
/// it is, while the horizontal tolerance, which separates a pedestrian from the car
/// beside them, stays fixed. (An anisotropic, range-scaled neighbourhood as in
/// scan-line clustering, e.g. Zermas, Izzat and Papanikolopoulos, "Fast Segmentation
/// of 3D Point Clouds", ICRA 2017, which links points across adjacent scan lines.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RingBridgingParams {
    /// Horizontal tolerance, and the least vertical one, metres.
    pub tolerance_m: f32,
    /// Angle between adjacent scan rings, radians; >= 0.
    pub ring_spacing_rad: f32,
    /// Vertical gaps of up to this many ring spacings (at the points' range) are
    /// bridged; >= 0 (0: a vertical cylinder of `tolerance_m`).
    pub ring_gaps: f32,
    /// Clusters with fewer points are dropped (their points get cluster 0).
    pub min_points: u32,
    /// Clusters with more points are dropped (their points get cluster 0).
    pub max_points: u32,
    /// Also join consecutive returns of a ring on one grazing surface; `None`: no such
    /// pairs.
    pub ring_neighbours: Option<RingNeighbourParams>,
    /// Afterwards (before the object merge), split people off the walls they stand in
    /// front of; `None`: no such pass.
    pub wall_split: Option<WallSplitParams>,
    /// Afterwards (before the size filter), join clusters that look like one car split
    /// along the line of sight; `None`: no such pass.
    pub object_merge: Option<ObjectMergeParams>,
}

impl Default for RingBridgingParams {
    fn default() -> Self {
        Self {
            tolerance_m: DEFAULT_TOLERANCE_M,
            ring_spacing_rad: DEFAULT_RING_SPACING_RAD,
            ring_gaps: DEFAULT_RING_GAPS,
            min_points: DEFAULT_MIN_CLUSTER_POINTS,
            max_points: DEFAULT_MAX_CLUSTER_POINTS,
            ring_neighbours: None,
            wall_split: None,
            object_merge: None,
        }
    }
}

/// Default [`ObjectMergeParams::max_gap_m`], metres: a car's cabin front stands 0.8 m
/// (van) to 1.7 m (saloon) behind its body's front face.
pub const DEFAULT_MERGE_MAX_GAP_M: f32 = 1.8;
/// Default [`ObjectMergeParams::min_part_width_m`], metres: wider than a pedestrian
/// (0.5 m) with margin, narrower than a car's face (1.7-1.9 m) partly hidden.
pub const DEFAULT_MERGE_MIN_PART_WIDTH_M: f32 = 0.8;
/// Default [`ObjectMergeParams::min_overlap`]: the two slices of an end-on car cover
/// nearly the same bearings; half of the narrower one allows for a partly hidden face.
pub const DEFAULT_MERGE_MIN_OVERLAP: f32 = 0.5;
/// Default [`ObjectMergeParams::min_range_m`], metres: within 5 m adjacent VLP-16 rings
/// are at most 0.17 m apart, so nothing there is split by its rings, and bearing
/// intervals of objects that near are too wide for polar extents to describe
/// (merging there lost cars beside the sensor in `bench/cluster`).
pub const DEFAULT_MERGE_MIN_RANGE_M: f32 = 5.0;
/// Default [`ObjectMergeParams::max_length_m`], metres: the longest car or van (4.9 m)
/// plus the spread of its points.
pub const DEFAULT_MERGE_MAX_LENGTH_M: f32 = 5.5;
/// Default [`ObjectMergeParams::max_width_m`], metres: a car's width (1.9 m) plus the
/// spread of its points.
pub const DEFAULT_MERGE_MAX_WIDTH_M: f32 = 2.5;
/// Default [`ObjectMergeParams::max_height_m`], metres: a van's roof (2.1 m) plus the
/// spread of its points.
pub const DEFAULT_MERGE_MAX_HEIGHT_M: f32 = 2.5;

/// A shape-aware join of clusters after the partition ([`RingBridgingParams::object_merge`]).
///
/// A car seen end-on by a sparse sensor shows its body's front face in one scan ring
/// and its cabin, behind the bonnet, in the next ring up: two clusters apart *along
/// the line of sight*. A tolerance large enough to join them also joins a pedestrian
/// to whatever stands a metre behind them (`bench/cluster/README.md`). Instead, two
/// clusters are joined when, seen from the sensor (polar extents: bearing, horizontal
/// range, height):
///
/// 1. they cover the same bearings: the overlap of their bearing intervals is at least
///    `min_overlap` of the narrower one's;
/// 2. the farther one begins at most `max_gap_m` beyond the nearer one's end, in range;
/// 3. the nearer one's top is lower than the farther one's (a bonnet, then a cabin;
///    a pedestrian in front of a car stands taller than it);
/// 4. both are at least `min_part_width_m` wide across the line of sight (a
///    pedestrian is never a part);
/// 5. together they fit a car: footprint (range extent and width across, the longer
///    of the two) within `max_length_m` × `max_width_m`, height within `max_height_m`
///    (a wall or a row of cars behind is too big);
/// 6. the nearer one begins at least `min_range_m` from the sensor.
///
/// Joined groups are tested again as one against the rest. Bearings are measured
/// about the sensor's z axis, so the rule assumes a level sensor (as the boxes do).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectMergeParams {
    /// Largest gap in range between the nearer cluster's far end and the farther
    /// one's near end, metres; >= 0.
    pub max_gap_m: f32,
    /// Least width across the line of sight of each joined cluster, metres; >= 0.
    pub min_part_width_m: f32,
    /// Least overlap of the bearing intervals, as a fraction of the narrower; in [0, 1].
    pub min_overlap: f32,
    /// Longest side of the joined footprint, metres; > 0.
    pub max_length_m: f32,
    /// Shortest side of the joined footprint, metres; > 0.
    pub max_width_m: f32,
    /// Height of the joined cluster, metres; > 0.
    pub max_height_m: f32,
    /// Clusters nearer than this (horizontal range of their nearest point) are not
    /// joined, metres; >= 0.
    pub min_range_m: f32,
}

impl Default for ObjectMergeParams {
    fn default() -> Self {
        Self {
            max_gap_m: DEFAULT_MERGE_MAX_GAP_M,
            min_part_width_m: DEFAULT_MERGE_MIN_PART_WIDTH_M,
            min_overlap: DEFAULT_MERGE_MIN_OVERLAP,
            max_length_m: DEFAULT_MERGE_MAX_LENGTH_M,
            max_width_m: DEFAULT_MERGE_MAX_WIDTH_M,
            max_height_m: DEFAULT_MERGE_MAX_HEIGHT_M,
            min_range_m: DEFAULT_MERGE_MIN_RANGE_M,
        }
    }
}

/// Parameters of DBSCAN (Open3D's `cluster_dbscan(eps, min_points)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DbscanParams {
    /// Neighbourhood radius, metres (neighbours are strictly closer).
    pub eps_m: f32,
    /// A point is core when at least this many points, itself included, are within
    /// `eps_m`.
    pub min_points: u32,
}

impl Default for DbscanParams {
    fn default() -> Self {
        Self {
            eps_m: DEFAULT_EPS_M,
            min_points: DEFAULT_DBSCAN_MIN_POINTS,
        }
    }
}

/// Which partition [`cluster`] computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Connected components of the tolerance graph, filtered by size.
    Euclidean(EuclideanParams),
    /// Density-based clusters; points in no cluster are noise.
    Dbscan(DbscanParams),
    /// Connected components with a vertical tolerance that grows with range, filtered
    /// by size: a far car's scan rings stay one cluster.
    RingBridging(RingBridgingParams),
}

impl Default for Method {
    fn default() -> Self {
        Method::Euclidean(EuclideanParams::default())
    }
}

impl Method {
    /// The fewest points a cluster of this method has (Euclidean and ring bridging:
    /// the size floor; DBSCAN: `min_points`, a core point's neighbourhood).
    pub fn min_points(&self) -> u32 {
        match self {
            Method::Euclidean(p) => p.min_points,
            Method::Dbscan(p) => p.min_points,
            Method::RingBridging(p) => p.min_points,
        }
    }
}

/// Why [`cluster`] or [`validate`] refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ClusterError {
    /// The Euclidean tolerance or DBSCAN eps is not a finite positive length.
    #[error("radius {radius_m} m must be finite and > 0")]
    Radius {
        /// Value given, metres.
        radius_m: f32,
    },
    /// `min_points` is 0.
    #[error("min_points must be at least 1")]
    MinPoints,
    /// Euclidean `max_points` is below `min_points`.
    #[error("max_points {max_points} is below min_points {min_points}")]
    MaxPoints {
        /// Value given.
        min_points: u32,
        /// Value given.
        max_points: u32,
    },
    /// `out` is shorter than `input`.
    #[error("the output holds {got} points but the input has {needed}")]
    OutputTooShort {
        /// Input points.
        needed: usize,
        /// Output length.
        got: usize,
    },
    /// A ring-bridging angle or gap count is negative or not finite (or the vertical
    /// tolerance they give is not finite).
    #[error("ring bridging: {name} = {value} must be finite and >= 0")]
    RingBridging {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f32,
    },
    /// A ring-neighbour parameter is out of its range (see [`RingNeighbourParams`]).
    #[error("ring neighbours: {name} = {value} is out of range")]
    RingNeighbours {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f32,
    },
    /// A wall-split parameter is out of its range (see [`WallSplitParams`]).
    #[error("wall split: {name} = {value} is out of range")]
    WallSplit {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f32,
    },
    /// An object-merge parameter is out of its range (see [`ObjectMergeParams`]).
    #[error("object merge: {name} = {value} is out of range")]
    ObjectMerge {
        /// Parameter name.
        name: &'static str,
        /// Value given.
        value: f32,
    },
    /// More points than a u32 index addresses.
    #[error("{len} points exceed the {} a frame may hold", u32::MAX - 1)]
    TooManyPoints {
        /// Input points.
        len: usize,
    },
}

/// Checks a method's parameters (what [`cluster`] checks first).
pub fn validate(method: &Method) -> Result<(), ClusterError> {
    let (radius_m, min_points) = match *method {
        Method::Euclidean(p) => {
            if p.max_points < p.min_points {
                return Err(ClusterError::MaxPoints {
                    min_points: p.min_points,
                    max_points: p.max_points,
                });
            }
            (p.tolerance_m, p.min_points)
        }
        Method::Dbscan(p) => (p.eps_m, p.min_points),
        Method::RingBridging(p) => {
            if p.max_points < p.min_points {
                return Err(ClusterError::MaxPoints {
                    min_points: p.min_points,
                    max_points: p.max_points,
                });
            }
            for (name, value) in [
                ("ring_spacing_rad", p.ring_spacing_rad),
                ("ring_gaps", p.ring_gaps),
                (
                    "ring_gaps * ring_spacing_rad",
                    p.ring_gaps * p.ring_spacing_rad,
                ),
            ] {
                if !(value.is_finite() && value >= 0.0) {
                    return Err(ClusterError::RingBridging { name, value });
                }
            }
            if let Some(n) = p.ring_neighbours {
                validate_ring_neighbours(&n)?;
            }
            if let Some(w) = p.wall_split {
                validate_wall_split(&w)?;
            }
            if let Some(m) = p.object_merge {
                validate_merge(&m)?;
            }
            (p.tolerance_m, p.min_points)
        }
    };
    if !(radius_m.is_finite() && radius_m > 0.0) {
        return Err(ClusterError::Radius { radius_m });
    }
    if min_points == 0 {
        return Err(ClusterError::MinPoints);
    }
    Ok(())
}

/// Checks an object merge's parameters.
fn validate_merge(m: &ObjectMergeParams) -> Result<(), ClusterError> {
    let checks: [(&'static str, f32, bool); 7] = [
        ("max_gap_m", m.max_gap_m, m.max_gap_m >= 0.0),
        (
            "min_part_width_m",
            m.min_part_width_m,
            m.min_part_width_m >= 0.0,
        ),
        (
            "min_overlap",
            m.min_overlap,
            (0.0..=1.0).contains(&m.min_overlap),
        ),
        ("max_length_m", m.max_length_m, m.max_length_m > 0.0),
        ("max_width_m", m.max_width_m, m.max_width_m > 0.0),
        ("max_height_m", m.max_height_m, m.max_height_m > 0.0),
        ("min_range_m", m.min_range_m, m.min_range_m >= 0.0),
    ];
    for (name, value, ok) in checks {
        if !(ok && value.is_finite()) {
            return Err(ClusterError::ObjectMerge { name, value });
        }
    }
    Ok(())
}

/// Checks a wall split's parameters.
fn validate_wall_split(w: &WallSplitParams) -> Result<(), ClusterError> {
    let checks: [(&'static str, f32, bool); 6] = [
        (
            "min_wall_height_m",
            w.min_wall_height_m,
            w.min_wall_height_m > 0.0,
        ),
        (
            "person_height_m",
            w.person_height_m,
            w.person_height_m > 0.0,
        ),
        ("min_depth_m", w.min_depth_m, w.min_depth_m >= 0.0),
        (
            "bearing_bin_rad",
            w.bearing_bin_rad,
            w.bearing_bin_rad >= 1e-4 && w.bearing_bin_rad < std::f32::consts::PI,
        ),
        (
            "max_part_width_m",
            w.max_part_width_m,
            w.max_part_width_m > 0.0,
        ),
        (
            "min_part_points",
            w.min_part_points as f32,
            w.min_part_points >= 1,
        ),
    ];
    for (name, value, ok) in checks {
        if !(ok && value.is_finite()) {
            return Err(ClusterError::WallSplit { name, value });
        }
    }
    Ok(())
}

/// Checks ring neighbours' parameters.
fn validate_ring_neighbours(n: &RingNeighbourParams) -> Result<(), ClusterError> {
    let right = std::f32::consts::FRAC_PI_2;
    let checks: [(&'static str, f32, bool); 3] = [
        (
            "max_step_rad",
            n.max_step_rad,
            n.max_step_rad > 0.0 && n.max_step_rad < right,
        ),
        (
            "min_incidence_rad",
            n.min_incidence_rad,
            n.min_incidence_rad >= 0.0 && n.min_incidence_rad < right,
        ),
        ("max_gap_m", n.max_gap_m, n.max_gap_m > 0.0),
    ];
    for (name, value, ok) in checks {
        if !(ok && value.is_finite()) {
            return Err(ClusterError::RingNeighbours { name, value });
        }
    }
    Ok(())
}

/// What [`cluster`] found in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClusterResult {
    /// Clusters written: boxes `[..clusters]`, ids `1..=clusters`.
    pub clusters: usize,
    /// Points with a non-zero cluster id.
    pub clustered_points: usize,
    /// Candidate points in no cluster of the method: DBSCAN noise, or Euclidean (and
    /// ring-bridging) points of components outside `[min_points, max_points]`.
    pub noise_points: usize,
    /// Clusters the method found but that did not fit in `boxes` (or beyond the
    /// 65 535 ids of `Point::cluster`): the smallest are dropped, their points get 0.
    pub truncated_clusters: usize,
    /// Points of the truncated clusters.
    pub truncated_points: usize,
    /// Euclidean (and ring-bridging) components dropped for their size (0 for DBSCAN).
    pub rejected_clusters: usize,
    /// Non-ground points taken into the clustering (finite coordinates).
    pub candidate_points: usize,
    /// Non-ground points with a NaN or infinite coordinate: ignored, cluster 0.
    pub invalid_points: usize,
}

/// Reusable buffers of [`cluster`]: no allocation once they have seen a frame at
/// least as large (with as many candidates and clusters).
#[derive(Debug, Default, Clone)]
pub struct Workspace {
    /// Candidate coordinates and their input indices (ring bridging: sorted by z).
    xyz: Vec<[f32; 3]>,
    input_index: Vec<u32>,
    /// Ring bridging: the candidates' z keys, their z order, the stored points in
    /// input order, and sort scratch.
    z_key: Vec<u32>,
    z_order: Vec<u32>,
    by_input: Vec<u32>,
    sort_scratch: (Vec<u32>, Vec<u32>),
    moved_xyz: Vec<[f32; 3]>,
    moved_index: Vec<u32>,
    /// Ring bridging's ring neighbours: each ring's latest candidate, the pairs.
    ring: RingNeighbours,
    split: SplitBuffers,
    grid: CellGrid,
    parts: PartitionBuffers,
    merge: MergeBuffers,
    /// Per method label: the final id (0 = dropped).
    final_id: Vec<u32>,
    /// (size, label) of each cluster, for truncation.
    ranked: Vec<(u32, u32)>,
    /// Stored points grouped by final id, and where each id's group starts.
    members: Vec<u32>,
    member_start: Vec<u32>,
    fit: boxes::BoxBuffers,
}

impl Workspace {
    /// Empty buffers; they grow on first use.
    pub fn new() -> Self {
        Self::default()
    }
}

/// Clusters the non-ground points of `input` by `method` and boxes each cluster.
///
/// Writes every input point once into `out[..input.len()]`, in input order with all
/// fields kept, setting `cluster` to the 1-based id of its cluster for clustered
/// non-ground points and 0 for all others (ground, unlabelled, noise, dropped
/// clusters, non-finite coordinates). Ids follow the clusters' first points in input
/// order (for DBSCAN, first core points: Open3D's numbering). `boxes[i]` gets the box
/// of cluster `i + 1` (oriented by `fit`). When there are more clusters than
/// `boxes.len()` (or 65 535), the largest are kept (ties: the lower id), renumbered in
/// the same order, and the rest counted in [`ClusterResult::truncated_clusters`].
pub fn cluster(
    method: &Method,
    fit: BoxFit,
    input: &[Point],
    out: &mut [Point],
    boxes: &mut [ClusterBox],
    ws: &mut Workspace,
) -> Result<ClusterResult, ClusterError> {
    validate(method)?;
    if out.len() < input.len() {
        return Err(ClusterError::OutputTooShort {
            needed: input.len(),
            got: out.len(),
        });
    }
    if input.len() >= u32::MAX as usize {
        return Err(ClusterError::TooManyPoints { len: input.len() });
    }
    let mut result = ClusterResult::default();

    // Candidates: non-ground points with finite coordinates.
    ws.xyz.clear();
    ws.input_index.clear();
    // (No pairs of an earlier frame or method may stay.)
    ws.ring.pairs.clear();
    let ring_neighbours = match *method {
        Method::RingBridging(RingBridgingParams {
            ring_neighbours: Some(n),
            tolerance_m,
            ring_gaps,
            ring_spacing_rad,
            ..
        }) => {
            ws.ring
                .reset(&n, (tolerance_m, ring_gaps * ring_spacing_rad));
            true
        }
        _ => false,
    };
    for (i, (p, o)) in input.iter().zip(out.iter_mut()).enumerate() {
        *o = *p;
        o.cluster = 0;
        let candidate = p.label == label::NOT_GROUND;
        if candidate && p.x.is_finite() && p.y.is_finite() && p.z.is_finite() {
            let k = ws.xyz.len() as u32;
            ws.xyz.push([p.x, p.y, p.z]);
            ws.input_index.push(i as u32);
            if ring_neighbours {
                ws.ring.visit(p, k, &ws.xyz);
            }
            continue;
        }
        if candidate {
            result.invalid_points += 1;
        }
        if ring_neighbours {
            ws.ring.interrupt(p);
        }
    }
    result.candidate_points = ws.xyz.len();

    let found = match *method {
        Method::Euclidean(p) => {
            // Each pair is visited once, as the rows are swept: no adjacency needed.
            ws.grid.build(&ws.xyz, p.tolerance_m, false);
            ws.parts.euclidean(&ws.grid, Radius::new(p.tolerance_m))
        }
        Method::Dbscan(p) => {
            // DBSCAN visits a cell's neighbours several times (counts, borders).
            ws.grid.build(&ws.xyz, p.eps_m, true);
            ws.parts
                .dbscan(&ws.grid, Radius::new(p.eps_m), p.min_points)
        }
        Method::RingBridging(p) => {
            let mut found = ring_bridging_partition(&p, ws);
            if let Some(w) = p.wall_split {
                found = ws.split.split(
                    &ws.grid,
                    (&mut ws.parts.label, &mut ws.parts.sizes),
                    found,
                    &ws.by_input,
                    &w,
                    (p.tolerance_m, p.ring_gaps * p.ring_spacing_rad),
                );
            }
            match p.object_merge {
                Some(m) => ws.merge.merge(
                    &ws.grid,
                    &mut ws.parts.label,
                    &mut ws.parts.sizes,
                    found,
                    &m,
                ),
                None => found,
            }
        }
    } as usize;

    // Size filter (Euclidean), then truncation to the boxes there are.
    let sizes = &ws.parts.sizes;
    ws.final_id.clear();
    ws.final_id.resize(found + 1, 0);
    ws.ranked.clear();
    for lab in 1..=found {
        let size = sizes[lab];
        let kept = match *method {
            Method::Euclidean(p) => (p.min_points..=p.max_points).contains(&size),
            Method::RingBridging(p) => (p.min_points..=p.max_points).contains(&size),
            Method::Dbscan(_) => true,
        };
        if kept {
            ws.ranked.push((size, lab as u32));
        } else {
            result.rejected_clusters += 1;
            result.noise_points += size as usize;
        }
    }
    let capacity = boxes.len().min(usize::from(u16::MAX));
    if ws.ranked.len() > capacity {
        // Keep the `capacity` largest; ties go to the lower label.
        let by_size = |a: &(u32, u32), b: &(u32, u32)| b.0.cmp(&a.0).then(a.1.cmp(&b.1));
        if capacity > 0 {
            ws.ranked.select_nth_unstable_by(capacity - 1, by_size);
        }
        for &(size, _) in &ws.ranked[capacity..] {
            result.truncated_clusters += 1;
            result.truncated_points += size as usize;
        }
        ws.ranked.truncate(capacity);
        ws.ranked.sort_unstable_by_key(|&(_, lab)| lab);
    }
    for (k, &(_, lab)) in ws.ranked.iter().enumerate() {
        ws.final_id[lab as usize] = k as u32 + 1;
    }
    let clusters = ws.ranked.len();
    result.clusters = clusters;

    // Ids into the points; group stored points by id for the boxes.
    ws.member_start.clear();
    ws.member_start.resize(clusters + 2, 0);
    let grid = &ws.grid;
    // In candidate order, so that the writes into `out` run forward.
    for (&stored, &input_i) in grid.stored_of.iter().zip(&ws.input_index) {
        let lab = ws.parts.label[stored as usize];
        if lab == 0 {
            continue;
        }
        let id = ws.final_id[lab as usize];
        if id == 0 {
            continue;
        }
        out[input_i as usize].cluster = id as u16;
        ws.member_start[id as usize + 1] += 1;
    }
    result.noise_points += result.candidate_points
        - ws.parts
            .sizes
            .iter()
            .skip(1)
            .map(|&s| s as usize)
            .sum::<usize>();
    for id in 1..ws.member_start.len() {
        ws.member_start[id] += ws.member_start[id - 1];
    }
    result.clustered_points = ws.member_start[clusters + 1] as usize;
    ws.members.clear();
    ws.members.resize(result.clustered_points, 0);
    // member_start[id] is the running write position of id (its group ends at the
    // next id's start), so after the scatter member_start[id] = start of id + 1.
    for (s, &lab) in ws.parts.label.iter().enumerate() {
        let id = if lab == 0 {
            0
        } else {
            ws.final_id[lab as usize]
        };
        if id == 0 {
            continue;
        }
        let at = &mut ws.member_start[id as usize];
        ws.members[*at as usize] = s as u32;
        *at += 1;
    }
    let mut start = 0usize;
    for id in 1..=clusters {
        let end = ws.member_start[id] as usize;
        ws.fit.x.clear();
        ws.fit.y.clear();
        ws.fit.z.clear();
        for &s in &ws.members[start..end] {
            let s = s as usize;
            ws.fit.x.push(grid.xs[s]);
            ws.fit.y.push(grid.ys[s]);
            ws.fit.z.push(grid.zs[s]);
        }
        boxes[id - 1] = ws.fit.fit(id as u32, fit);
        start = end;
    }
    Ok(result)
}

/// Sorts the candidates by z (stably), builds the columns and partitions them by
/// [`PartitionBuffers::ring_bridged`]; `ws.xyz` and `ws.input_index` end up in z order.
fn ring_bridging_partition(p: &RingBridgingParams, ws: &mut Workspace) -> u32 {
    let n = ws.xyz.len();
    ws.z_order.clear();
    ws.z_order.extend(0..n as u32);
    ws.z_key.clear();
    ws.z_key.extend(ws.xyz.iter().map(|q| z_key(q[2])));
    radix_sort_by_key(
        &mut ws.z_order,
        &mut ws.z_key,
        &mut ws.sort_scratch.0,
        &mut ws.sort_scratch.1,
        u32::BITS,
    );
    ws.moved_xyz.clear();
    ws.moved_index.clear();
    for &k in &ws.z_order {
        ws.moved_xyz.push(ws.xyz[k as usize]);
        ws.moved_index.push(ws.input_index[k as usize]);
    }
    std::mem::swap(&mut ws.xyz, &mut ws.moved_xyz);
    std::mem::swap(&mut ws.input_index, &mut ws.moved_index);
    // Columns of side t / √2: two points in one column are horizontally closer than t.
    ws.grid
        .build_columns(&ws.xyz, p.tolerance_m / std::f32::consts::SQRT_2);
    // Stored index of each candidate, in input order: z_order[pos] = candidate k.
    ws.by_input.clear();
    ws.by_input.resize(n, 0);
    for (pos, &k) in ws.z_order.iter().enumerate() {
        ws.by_input[k as usize] = ws.grid.stored_of[pos];
    }
    ws.parts.ring_bridged(
        &ws.grid,
        p.tolerance_m,
        p.ring_gaps * p.ring_spacing_rad,
        &ws.by_input,
        &ws.ring.pairs,
    )
}

#[cfg(test)]
mod tests;
