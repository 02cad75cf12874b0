//! Terrain-robust ground: a concentric zone model with one plane fit per patch, after
//! Patchwork++ (S. Lee, H. Lim, H. Myung, "Patchwork++: Fast and Robust Ground
//! Segmentation Solving Partial Under-Segmentation Using 3D Point Cloud", IEEE RA-L /
//! IROS 2022) and Patchwork (H. Lim, M. Oh, H. Myung, RA-L 2021).
//!
//! Steps, named as in the papers where they come from them:
//!
//! 1. **CZM** (Patchwork §III-B, eq. 1-3): the plane around the sensor between
//!    `min_range_m` and `max_range_m` is cut into 4 zones at `min_range_m` + (1/8, 1/4,
//!    1/2) of the span (Patchwork++'s layout); zone z has `rings_per_zone[z]` rings of
//!    equal width and `sectors_per_zone[z]` equal sectors. Each patch is small enough
//!    to be planar, so slopes, ramps and crests become many gentle planes.
//! 2. **R-VPF** (Patchwork++ §III-C), zone 0 only: while the plane fitted to a patch's
//!    low points is steeper than the uprightness limit, the points within
//!    [`VERTICAL_THICKNESS_M`] of it are a wall's foot, not ground; they are removed
//!    and the fit repeated (at most [`FIT_ITERATIONS`] times).
//! 3. **R-GPF** (Patchwork §III-C, eq. 4-5): seeds are the points below the mean height
//!    of the [`LOWEST_POINTS`] lowest points plus `seed_height_m` (in zone 0 ignoring
//!    points lower than [`SEED_MARGIN`] × sensor height, reflections from below the
//!    ground); a PCA plane is fitted to them, then [`FIT_ITERATIONS`] times to the
//!    points whose signed distance to the last plane is below `ground_thickness_m`.
//!    A fit to points on one line (one ring's arc) takes the most level plane through
//!    the line, since PCA's normal is noise there. If the plane is not upright
//!    (`normal_z <= min_uprightness`) or, in the first four rings, passes above the
//!    sensor (`mean · normal >= 0`, Patchwork++'s heading test), the fit is redone
//!    once on the lowest surface alone ([`RETRY_LOWEST_POINTS`],
//!    [`RETRY_SEED_HEIGHT_M`]): a road's scan line and a car's sill 13 cm above it
//!    span a tilted plane that would otherwise cost the patch its road.
//! 4. **GLE** (Patchwork §III-D, eq. 6-8; Patchwork++ §III-D): in the first four rings
//!    an upright patch is ground when it is not elevated (`mean_z < -sensor_height_m +
//!    max_elevation_m[ring]`) or flat (surface variation `λ₃ / Σλ <
//!    max_flatness[ring]`). Beyond them uprightness alone decides, as in both papers.
//! 5. **TGR** (Patchwork++ §III-E, eq. 9): an elevated, not flat patch of the first
//!    four rings is still ground when its flatness `λ₃` is below `μ + 1.5σ` of the
//!    flatness of the ring's accepted patches (soft threshold, eq. 9) and it is not a
//!    line (`λ₁ / λ₂ <= 8`).
//! 6. **Continuity** (this crate's addition, for the far zones and for flat roofs):
//!    rings are decided from the sensor out, and a ground patch may rise at most
//!    [`CONTINUITY_STEP_M`] + [`CONTINUITY_SLOPE`] × distance above the ground that
//!    the accepted patches of the nearest inner ring predict for it (their planes
//!    extrapolated, grade clamped to [`MAX_REFERENCE_SLOPE`], lower median over the
//!    overlapping sectors); ring 0 is predicted by level ground at `-sensor_height_m`.
//!    A VLP-16 sees little ground beyond 20 m, and a far patch holding only a facade's
//!    or a car's lowest scan line passes uprightness; a flat car roof near the sensor
//!    passes Patchwork's flatness exception. Both are far above the ground beside them.
//!    Terrain that climbs keeps passing, patch after patch.
//! 7. **Steps** (this crate's addition, for curbs and raised sidewalks): the points of
//!    a ground patch between `ground_thickness_m` and `max_step_m` above its plane
//!    form a second candidate surface. If they fit an upright plane of their own (the
//!    sidewalk beyond a curb), those within `ground_thickness_m` of it are ground too.
//!    Patchwork++ leaves them to whichever patch is mostly sidewalk; a curb inside a
//!    road patch then comes out as obstacle.
//! 8. **Obstacle feet** (this crate's addition): a plane per patch cannot tell the
//!    lowest 12 cm of a wall, a wheel or a leg from the ground beside it. So a ground
//!    point is demoted when a point the patches called not ground stands above it in
//!    the same column ([`COLUMN_RANGE_M`] × [`COLUMN_AZIMUTH_RAD`] polar cell), less
//!    than `obstacle_clearance_m` higher: it is the foot of that obstacle. Ground
//!    under a crown or a sign, higher than the clearance, stays ground. This is the
//!    height-difference test of grid elevation maps (Douillard et al., "On the
//!    Segmentation of 3D LIDAR Point Clouds", ICRA 2011, §III-A), applied after the
//!    patch fits instead of alone.
//!
//! Deviations from Patchwork++, and why: the elevation and flatness thresholds are
//! fixed (Patchwork's values) instead of adapted over past frames, so a frame's labels
//! depend on that frame only (reproducible, and a restarted node behaves like one that
//! ran for hours); flatness for GLE is the scale-free surface variation of Patchwork,
//! not Patchwork++'s raw λ₃, for the same reason; reflected-noise removal (RNR) is
//! left out, it needs an intensity scale that differs between sensors. Points nearer
//! than `min_range_m` or beyond `max_range_m` are not ground, as in both papers.
//!
//! On the simulated street ground F1 is 0.96 with every step, 0.94 without steps 7
//! and 8, and 0.90 for the reference Patchwork++ (pypatchworkpp); the ablation is in
//! `bench/segment/README.md`.

use lidarflow_cloud::sort::{radix_sort_by_key, z_key};
use lidarflow_cloud::{label, Point};

use crate::plane::{Moments, PlaneFit};
use crate::{GroundModel, SegmentError, Workspace};

/// Zones of the concentric zone model (fixed, as in both papers).
pub const ZONES: usize = 4;
/// Rings (counted across zones, from the sensor out) whose patches face the elevation
/// and flatness tests; farther patches are judged on uprightness alone.
pub const RINGS_OF_INTEREST: usize = 4;

/// Default sensor height above the ground, metres: a roof-mounted VLP-16 on a car
/// (1.73 m, KITTI's and this project's simulator's mount).
pub const DEFAULT_SENSOR_HEIGHT_M: f32 = 1.73;
/// Default inner edge of the model, metres (Patchwork++ `min_range`): the car's own
/// roof and body lie inside.
pub const DEFAULT_MIN_RANGE_M: f32 = 2.7;
/// Default outer edge, metres (Patchwork++ `max_range`): farther ground is a few
/// grazing returns too sparse to fit.
pub const DEFAULT_MAX_RANGE_M: f32 = 80.0;
/// Default rings per zone (Patchwork++ `num_rings_each_zone`).
pub const DEFAULT_RINGS_PER_ZONE: [u8; ZONES] = [2, 4, 4, 4];
/// Default sectors per zone (Patchwork++ `num_sectors_each_zone`): patches of a
/// roughly constant area, small near the sensor where points are dense.
pub const DEFAULT_SECTORS_PER_ZONE: [u16; ZONES] = [16, 32, 54, 32];
/// Default smallest z of a ground normal: cos 45° (Patchwork++ `uprightness_thr`).
pub const DEFAULT_MIN_UPRIGHTNESS: f32 = 0.707;
/// Default elevation limits of the rings of interest, metres above `-sensor_height`
/// (Patchwork's `elevation_thresholds`, tuned on SemanticKITTI).
pub const DEFAULT_MAX_ELEVATION_M: [f32; RINGS_OF_INTEREST] = [0.523, 0.746, 0.879, 1.125];
/// Default flatness (surface variation) limits of the rings of interest (Patchwork's
/// `flatness_thresholds`).
pub const DEFAULT_MAX_FLATNESS: [f32; RINGS_OF_INTEREST] = [0.0005, 0.000725, 0.001, 0.001];
/// Default seed band above the lowest points, metres (Patchwork++ `th_seeds`).
pub const DEFAULT_SEED_HEIGHT_M: f32 = 0.125;
/// Default ground thickness: points less than this above a patch plane are ground,
/// metres (Patchwork++ `th_dist`).
pub const DEFAULT_GROUND_THICKNESS_M: f32 = 0.125;
/// Default largest step of the step test, metres: curbs are 0.10-0.18 m (0.15 m in
/// the simulator's street); 0.25 m leaves room for a curb on a sloping patch without
/// taking in a car's sill or a low wall.
pub const DEFAULT_MAX_STEP_M: f32 = 0.25;

/// Default obstacle clearance, metres: the lowest tree crowns and sign plates over a
/// sidewalk clear 2 m, a pedestrian or a car body rises straight from the ground, and
/// a facade's next beam up is within 1.8 m up to ~50 m from a VLP-16 (2° apart).
pub const DEFAULT_OBSTACLE_CLEARANCE_M: f32 = 1.8;

/// Depth of the columns of the obstacle-foot test, metres. Columns are polar cells
/// around the sensor: an obstacle's upper returns lie along the same line of sight
/// as its foot, a few centimetres deeper at most (a wheel set in from the body, a
/// window recess), so a shallow cell catches them while sparing the ground in front.
pub const COLUMN_RANGE_M: f32 = 0.15;
/// Width of the columns, radians: 0.4°, two firing columns of a VLP-16 at 600 rpm, so
/// a wall's returns of one firing always share a column.
pub const COLUMN_AZIMUTH_RAD: f32 = 0.4 * std::f32::consts::PI / 180.0;

/// Continuity: a patch may rise this much above the ground predicted from the patches
/// inside it, metres: a curb and a sidewalk's cross slope (0.15 + 0.06 m in the
/// simulator) with margin. Was 0.4 with a 5 % slope term (below): at 20-30 m a VLP-16's
/// -3° and -5° rings reach no road, so a far patch holds only the lowest scan lines of
/// the cars there, 0.35-0.7 m above the road, and those passed as ground (their level
/// line fits an upright plane), leaving each far car its roof line alone. 0.3 and 1 %
/// were chosen on street layouts 201-205 (cars 0.891 -> 0.906 pooled) and checked on
/// 101-110 and 301-310, which the choice never saw (`bench/cluster/README.md`).
pub const CONTINUITY_STEP_M: f32 = 0.3;
/// Continuity: and this much more per metre from the predicting patch (a change of
/// grade of 1 %; the predicting patch's own grade is already extrapolated).
pub const CONTINUITY_SLOPE: f32 = 0.01;
/// Continuity: steepest grade a reference patch predicts with; a steeper fit is more
/// likely a tilted small patch than terrain (17°).
pub const MAX_REFERENCE_SLOPE: f32 = 0.3;

/// Retry of a patch whose plane fails the uprightness or sensor test: seeds only this
/// far above the lowest points, metres. Two scan lines (the road's, and a car's sill
/// 13 cm higher) span a tilted plane; the lowest line alone does not.
pub const RETRY_SEED_HEIGHT_M: f32 = 0.05;
/// Retry: the seeds' reference is the mean of this many lowest points, so a patch
/// with fewer ground points than [`LOWEST_POINTS`] (the rest a car roof) still seeds
/// on the ground.
pub const RETRY_LOWEST_POINTS: usize = 3;
/// Retry: ground thickness of the fit scaled by this.
pub const RETRY_THICKNESS_SCALE: f32 = 0.5;

/// Most inner patches a continuity prediction looks at (an outer sector spans at most
/// 54 / 32 + 2 inner ones with the default layout; more are ignored).
const MAX_CANDIDATES: usize = 8;

/// Lowest points whose mean height anchors the seeds (Patchwork++ `num_lpr`).
pub const LOWEST_POINTS: usize = 20;
/// Plane-fit iterations of R-VPF and R-GPF (Patchwork++ `num_iter`).
pub const FIT_ITERATIONS: usize = 3;
/// Fewest points a patch needs to be fitted at all; sparser patches are not ground
/// (Patchwork++ `num_min_pts`).
pub const MIN_PATCH_POINTS: usize = 10;
/// Seed band of R-VPF, metres (Patchwork++ `th_seeds_v`).
pub const VERTICAL_SEED_HEIGHT_M: f32 = 0.25;
/// Thickness of a vertical structure removed by R-VPF, metres (Patchwork++ `th_dist_v`).
pub const VERTICAL_THICKNESS_M: f32 = 0.1;
/// Zone-0 seeds ignore points lower than this times the sensor height (Patchwork++
/// `adaptive_seed_selection_margin`).
pub const SEED_MARGIN: f32 = -1.2;
/// TGR: flatness below `μ + TGR_SIGMAS σ` of the ring reverts a patch (Patchwork++).
pub const TGR_SIGMAS: f64 = 1.5;
/// TGR: a patch with λ₁ / λ₂ above this is a line (a wall's edge), never reverted.
pub const TGR_MAX_LINEARITY: f64 = 8.0;
/// Fewest points of the raised surface in the step test: fewer is a stray return.
pub const MIN_STEP_POINTS: usize = 5;

/// Parameters of [`crate::Method::Zones`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ZoneParams {
    /// Height of the sensor origin above the ground below it, metres; > 0.
    pub sensor_height_m: f32,
    /// Points nearer than this (horizontally) are not ground, metres; >= 0.
    pub min_range_m: f32,
    /// Points farther than this (horizontally) are not ground, metres; > `min_range_m`.
    pub max_range_m: f32,
    /// Rings of each zone, each >= 1.
    pub rings_per_zone: [u8; ZONES],
    /// Sectors of each zone, each >= 1.
    pub sectors_per_zone: [u16; ZONES],
    /// Smallest z component of a ground patch's unit normal, in [0, 1].
    pub min_uprightness: f32,
    /// Elevation limit of each ring of interest, metres above `-sensor_height_m`.
    pub max_elevation_m: [f32; RINGS_OF_INTEREST],
    /// Surface-variation limit of each ring of interest, >= 0.
    pub max_flatness: [f32; RINGS_OF_INTEREST],
    /// Seed band above the lowest points of a patch, metres; > 0.
    pub seed_height_m: f32,
    /// Points less than this above their patch plane are ground, metres; > 0.
    pub ground_thickness_m: f32,
    /// Largest curb or step whose top surface is still ground, metres; 0 turns the
    /// step test off.
    pub max_step_m: f32,
    /// A ground point with a not-ground point less than this above it in its column
    /// is an obstacle's foot, metres; 0 turns the obstacle-foot test off.
    pub obstacle_clearance_m: f32,
}

impl Default for ZoneParams {
    fn default() -> Self {
        Self {
            sensor_height_m: DEFAULT_SENSOR_HEIGHT_M,
            min_range_m: DEFAULT_MIN_RANGE_M,
            max_range_m: DEFAULT_MAX_RANGE_M,
            rings_per_zone: DEFAULT_RINGS_PER_ZONE,
            sectors_per_zone: DEFAULT_SECTORS_PER_ZONE,
            min_uprightness: DEFAULT_MIN_UPRIGHTNESS,
            max_elevation_m: DEFAULT_MAX_ELEVATION_M,
            max_flatness: DEFAULT_MAX_FLATNESS,
            seed_height_m: DEFAULT_SEED_HEIGHT_M,
            ground_thickness_m: DEFAULT_GROUND_THICKNESS_M,
            max_step_m: DEFAULT_MAX_STEP_M,
            obstacle_clearance_m: DEFAULT_OBSTACLE_CLEARANCE_M,
        }
    }
}

impl ZoneParams {
    pub(crate) fn validate(&self) -> Result<(), SegmentError> {
        let positive = |name: &'static str, value: f32| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(SegmentError::Parameter {
                    name,
                    value: f64::from(value),
                    expected: "a finite value > 0",
                })
            }
        };
        positive("sensor_height_m", self.sensor_height_m)?;
        positive("seed_height_m", self.seed_height_m)?;
        positive("ground_thickness_m", self.ground_thickness_m)?;
        if !(self.min_range_m.is_finite() && self.min_range_m >= 0.0) {
            return Err(SegmentError::Parameter {
                name: "min_range_m",
                value: f64::from(self.min_range_m),
                expected: "a finite distance >= 0",
            });
        }
        if !(self.max_range_m.is_finite() && self.max_range_m > self.min_range_m) {
            return Err(SegmentError::Parameter {
                name: "max_range_m",
                value: f64::from(self.max_range_m),
                expected: "a finite distance > min_range_m",
            });
        }
        if let Some(&rings) = self.rings_per_zone.iter().find(|&&r| r == 0) {
            return Err(SegmentError::Parameter {
                name: "rings_per_zone",
                value: f64::from(rings),
                expected: "at least 1 ring in every zone",
            });
        }
        if let Some(&sectors) = self.sectors_per_zone.iter().find(|&&s| s == 0) {
            return Err(SegmentError::Parameter {
                name: "sectors_per_zone",
                value: f64::from(sectors),
                expected: "at least 1 sector in every zone",
            });
        }
        if !(0.0..=1.0).contains(&self.min_uprightness) {
            return Err(SegmentError::Parameter {
                name: "min_uprightness",
                value: f64::from(self.min_uprightness),
                expected: "a normal z component in [0, 1]",
            });
        }
        if let Some(&e) = self.max_elevation_m.iter().find(|e| !e.is_finite()) {
            return Err(SegmentError::Parameter {
                name: "max_elevation_m",
                value: f64::from(e),
                expected: "finite heights",
            });
        }
        if let Some(&f) = self
            .max_flatness
            .iter()
            .find(|f| !(f.is_finite() && **f >= 0.0))
        {
            return Err(SegmentError::Parameter {
                name: "max_flatness",
                value: f64::from(f),
                expected: "finite values >= 0",
            });
        }
        if !(self.max_step_m.is_finite() && self.max_step_m >= 0.0) {
            return Err(SegmentError::Parameter {
                name: "max_step_m",
                value: f64::from(self.max_step_m),
                expected: "a finite height >= 0",
            });
        }
        if !(self.obstacle_clearance_m.is_finite() && self.obstacle_clearance_m >= 0.0) {
            return Err(SegmentError::Parameter {
                name: "obstacle_clearance_m",
                value: f64::from(self.obstacle_clearance_m),
                expected: "a finite height >= 0",
            });
        }
        Ok(())
    }
}

/// What the ground likelihood estimation decided for a patch.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PatchStatus {
    /// Fewer than [`MIN_PATCH_POINTS`] points: not ground.
    TooFewPoints,
    /// The points span no plane (all on a line or a point): not ground.
    Degenerate,
    /// The plane is steeper than `min_uprightness` allows: not ground.
    NotUpright,
    /// The plane passes above the sensor (`mean · normal >= 0`): not ground.
    AboveSensor,
    /// Elevated and neither flat nor reverted by TGR: not ground.
    Elevated,
    /// Higher above the ground of the patches inside it than a slope explains: not
    /// ground (a facade's or a car's lowest points in a patch that sees no ground).
    Discontinuous,
    /// Ground: upright, and low or flat (or beyond the rings of interest).
    Ground,
    /// Ground by temporal ground revert (TGR) after failing elevation and flatness.
    Reverted,
}

impl PatchStatus {
    /// Whether the patch's plane points are ground.
    pub fn is_ground(self) -> bool {
        matches!(self, PatchStatus::Ground | PatchStatus::Reverted)
    }
}

/// One patch of the concentric zone model, as the last [`crate::segment`] call left it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Patch {
    /// Zone, 0 = nearest.
    pub zone: u8,
    /// Ring within the zone, 0 = nearest.
    pub ring: u8,
    /// Sector within the zone, counter-clockwise from the x axis.
    pub sector: u16,
    /// Points in the patch.
    pub points: u32,
    /// Points labelled ground (0 unless the status is ground).
    pub ground_points: u32,
    /// Fitted ground plane `[a, b, c, d]` (`a x + b y + c z + d = 0`, unit normal with
    /// c >= 0); zeros when none was fitted.
    pub plane: [f32; 4],
    /// Mean of the points the plane was fitted to, metres.
    pub mean_m: [f32; 3],
    /// Surface variation λ₃ / Σλ of the fit (0 = perfectly flat).
    pub surface_variation: f32,
    /// The decision.
    pub status: PatchStatus,
    /// Index of the patch in the zone model.
    id: u32,
    /// Range of the patch in the workspace's sorted points.
    start: u32,
    end: u32,
    /// The plane the final ground points were selected with.
    select: [f32; 4],
    /// λ₃ of the fit, m² (TGR's flatness).
    flatness_m2: f32,
    /// λ₁ / λ₂ of the fit.
    linearity: f32,
    /// Ground points of the fit.
    fit_points: u32,
    /// Points less than this above `select` are ground, metres.
    thickness_m: f32,
}

/// A point of a patch: coordinates and its index in the input.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct PatchPoint {
    x: f32,
    y: f32,
    z: f32,
    index: u32,
}

/// The zones' reusable buffers.
#[derive(Debug, Default)]
pub(crate) struct ZoneBuffers {
    /// Patch of each input point, or `u32::MAX`.
    bins: Vec<u32>,
    /// Column key ([`Columns::key`]) of each input point, from the range and azimuth
    /// the binning computed (the obstacle-foot test would compute them again); 0 for a
    /// non-finite point, which never reaches the column table; empty when that test
    /// is off (`obstacle_clearance_m` 0).
    column_key: Vec<u64>,
    /// Start of each patch in `sorted`, plus the end.
    starts: Vec<u32>,
    /// Write cursors of the scatter.
    cursors: Vec<u32>,
    /// Points grouped by patch, each patch sorted by z.
    sorted: Vec<PatchPoint>,
    /// The binned points' input indices, sorted by z, and their z keys; scratch of the
    /// radix sort.
    order: Vec<u32>,
    z_key: Vec<u32>,
    order_tmp: Vec<u32>,
    key_tmp: Vec<u32>,
    /// Whether `sorted[i]` was removed by R-VPF.
    vertical: Vec<bool>,
    /// The non-empty patches.
    pub(crate) patches: Vec<Patch>,
    /// Flatness of the accepted patches of the ring being decided (TGR).
    ring_flatness: Vec<f64>,
    /// Lowest not-ground point per column (obstacle-foot test).
    columns: Columns,
    /// The column slot of each ground point, in `sorted` order.
    column_of: Vec<u32>,
    /// The ground of each decided patch, by patch id (continuity test).
    references: Vec<Option<Reference>>,
}

/// What an accepted patch tells the patches outside it about the ground.
#[derive(Debug, Clone, Copy)]
struct Reference {
    mean_m: [f32; 3],
    /// dz/dx, dz/dy of its plane, clamped to [`MAX_REFERENCE_SLOPE`].
    gradient: [f32; 2],
}

/// An open-addressing hash table from a column (cell indices) of ground points to the
/// lowest not-ground point in it. Entries of older calls are recognised by their generation and never
/// cleared, so a call costs only the points it inserts.
#[derive(Debug, Default)]
struct Columns {
    slots: Vec<Column>,
    generation: u32,
    mask: usize,
}

#[derive(Debug, Clone, Copy, Default)]
struct Column {
    key: u64,
    generation: u32,
    lowest_z: f32,
}

impl Columns {
    /// Empties the table, sized for `points` insertions (load <= 1/2).
    fn reset(&mut self, points: usize) {
        let wanted = (2 * points).max(64).next_power_of_two();
        if self.slots.len() < wanted {
            self.slots.clear();
            self.slots.resize(wanted, Column::default());
            self.generation = 0;
        }
        self.mask = self.slots.len() - 1;
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            // Wrapped after 4 billion calls: stale entries could look current.
            self.slots.fill(Column::default());
            self.generation = 1;
        }
    }

    /// The column of a point at horizontal range `r` and azimuth `theta`: a cell of
    /// [`COLUMN_RANGE_M`] in range by [`COLUMN_AZIMUTH_RAD`] in azimuth.
    fn key(r: f32, theta: f32) -> u64 {
        let range = (r / COLUMN_RANGE_M) as u32;
        let sector = (theta / COLUMN_AZIMUTH_RAD) as u32;
        (u64::from(range) << 32) | u64::from(sector)
    }

    fn slot(&self, key: u64) -> usize {
        // Fibonacci hashing (Knuth, TAOCP vol. 3, §6.4).
        (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32) as usize & self.mask
    }

    /// Adds the column `key`, with no point in it yet (lowest z +infinity), and
    /// returns its slot.
    fn insert(&mut self, key: u64) -> u32 {
        let mut at = self.slot(key);
        loop {
            let slot = &mut self.slots[at];
            if slot.generation != self.generation {
                *slot = Column {
                    key,
                    generation: self.generation,
                    lowest_z: f32::INFINITY,
                };
                return at as u32;
            }
            if slot.key == key {
                return at as u32;
            }
            at = (at + 1) & self.mask;
        }
    }

    /// Lowers the floor of the column `key` to z, if the column is in the table.
    fn lower(&mut self, key: u64, z: f32) {
        let mut at = self.slot(key);
        loop {
            let slot = &mut self.slots[at];
            if slot.generation != self.generation {
                return;
            }
            if slot.key == key {
                slot.lowest_z = slot.lowest_z.min(z);
                return;
            }
            at = (at + 1) & self.mask;
        }
    }

    /// The lowest not-ground z of the column in `slot` (from [`Columns::insert`]), if
    /// any point lowered it.
    fn lowest(&self, slot: u32) -> Option<f32> {
        let z = self.slots[slot as usize].lowest_z;
        (z < f32::INFINITY).then_some(z)
    }
}

/// The zone layout of a parameter set.
struct Layout {
    min_range: [f32; ZONES],
    sector_width: [f32; ZONES],
    /// Inverse ring and sector widths (binning multiplies).
    inv_ring_width: [f32; ZONES],
    inv_sector_width: [f32; ZONES],
    first_patch: [usize; ZONES + 1],
    first_ring: [usize; ZONES],
}

impl Layout {
    fn new(p: &ZoneParams) -> Self {
        let (lo, hi) = (p.min_range_m, p.max_range_m);
        // Patchwork++: zones start at min, (7 min + max) / 8, (3 min + max) / 4,
        // (min + max) / 2.
        let min_range = [
            lo,
            (7.0 * lo + hi) / 8.0,
            (3.0 * lo + hi) / 4.0,
            (lo + hi) / 2.0,
        ];
        let mut ring_width = [0.0; ZONES];
        let mut sector_width = [0.0; ZONES];
        let mut first_patch = [0usize; ZONES + 1];
        let mut first_ring = [0usize; ZONES];
        for z in 0..ZONES {
            let end = if z + 1 < ZONES { min_range[z + 1] } else { hi };
            ring_width[z] = (end - min_range[z]) / f32::from(p.rings_per_zone[z]);
            sector_width[z] = std::f32::consts::TAU / f32::from(p.sectors_per_zone[z]);
            first_patch[z + 1] = first_patch[z]
                + usize::from(p.rings_per_zone[z]) * usize::from(p.sectors_per_zone[z]);
            if z + 1 < ZONES {
                first_ring[z + 1] = first_ring[z] + usize::from(p.rings_per_zone[z]);
            }
        }
        Self {
            min_range,
            sector_width,
            inv_ring_width: ring_width.map(|w| 1.0 / w),
            inv_sector_width: sector_width.map(|w| 1.0 / w),
            first_patch,
            first_ring,
        }
    }

    /// The patch of a point at horizontal range `r` (in (min, max]) and azimuth
    /// `theta` in [0, 2π).
    fn patch_of(&self, p: &ZoneParams, r: f32, theta: f32) -> usize {
        let z = if r < self.min_range[1] {
            0
        } else if r < self.min_range[2] {
            1
        } else if r < self.min_range[3] {
            2
        } else {
            3
        };
        let rings = usize::from(p.rings_per_zone[z]);
        let sectors = usize::from(p.sectors_per_zone[z]);
        let ring = (((r - self.min_range[z]) * self.inv_ring_width[z]) as usize).min(rings - 1);
        let sector = ((theta * self.inv_sector_width[z]) as usize).min(sectors - 1);
        self.first_patch[z] + ring * sectors + sector
    }
}

/// atan2 to within 1e-5 rad (the degree-9 polynomial of Abramowitz & Stegun 4.4.49,
/// after Hastings 1955), in [0, 2π): a patch boundary off by 1e-5 rad moves
/// no point that matters (1 mm at 100 m), and it is several times faster than `f32::atan2`.
#[inline]
fn azimuth(y: f32, x: f32) -> f32 {
    use std::f32::consts::TAU;
    let r = lidarflow_cloud::angle::atan2_by(y, x, |a| {
        let s = a * a;
        a * (0.999_866 + s * (-0.330_299_5 + s * (0.180_141 + s * (-0.085_133 + s * 0.020_835_1))))
    });
    // TAU + r is TAU - |r| exactly; a tiny negative bearing rounds up to TAU, i.e. 0.
    let r = if y < 0.0 { TAU + r } else { r };
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// Segments `input` into `out` by the zone method (see the module docs).
pub(crate) fn segment(
    p: &ZoneParams,
    input: &[Point],
    out: &mut [Point],
    ws: &mut Workspace,
) -> GroundModel {
    let layout = Layout::new(p);
    let total = layout.first_patch[ZONES];
    let b = &mut ws.zones;
    b.bins.clear();
    b.column_key.clear();
    b.starts.clear();
    b.starts.resize(total + 1, 0);
    let (min_sq, max_sq) = (p.min_range_m * p.min_range_m, p.max_range_m * p.max_range_m);
    let mut unlabelled = 0;
    // Column keys only for the obstacle-foot test (off at clearance 0).
    let feet = p.obstacle_clearance_m > 0.0;
    // CZM: bin every point, count per patch.
    for (pt, o) in input.iter().zip(out.iter_mut()) {
        *o = *pt;
        let mut bin = u32::MAX;
        let mut column = 0;
        if pt.x.is_finite() && pt.y.is_finite() && pt.z.is_finite() {
            o.label = label::NOT_GROUND;
            let r_sq = pt.x * pt.x + pt.y * pt.y;
            let (r, theta) = (r_sq.sqrt(), azimuth(pt.y, pt.x));
            if feet {
                column = Columns::key(r, theta);
            }
            if r_sq > min_sq && r_sq <= max_sq {
                let patch = layout.patch_of(p, r, theta);
                b.starts[patch + 1] += 1;
                bin = patch as u32;
            }
        } else {
            o.label = label::UNLABELLED;
            unlabelled += 1;
        }
        b.bins.push(bin);
        if feet {
            b.column_key.push(column);
        }
    }
    for i in 0..total {
        b.starts[i + 1] += b.starts[i];
    }
    let binned = b.starts[total] as usize;
    b.cursors.clear();
    b.cursors.extend_from_slice(&b.starts[..total]);
    // The binned points sorted by z (an LSD radix sort of their z keys, stable), then
    // scattered by patch: each patch's points come out sorted by z, ties in input order.
    b.order.clear();
    b.z_key.clear();
    for (i, (&bin, pt)) in b.bins.iter().zip(input).enumerate() {
        if bin != u32::MAX {
            b.order.push(i as u32);
            b.z_key.push(z_key(pt.z));
        }
    }
    radix_sort_by_key(
        &mut b.order,
        &mut b.z_key,
        &mut b.order_tmp,
        &mut b.key_tmp,
        u32::BITS,
    );
    b.sorted.clear();
    b.sorted.resize(binned, PatchPoint::default());
    for &i in &b.order {
        let (bin, pt) = (b.bins[i as usize], &input[i as usize]);
        let slot = &mut b.cursors[bin as usize];
        b.sorted[*slot as usize] = PatchPoint {
            x: pt.x,
            y: pt.y,
            z: pt.z,
            index: i,
        };
        *slot += 1;
    }
    b.vertical.clear();
    b.vertical.resize(binned, false);
    b.patches.clear();
    b.references.clear();
    b.references.resize(total, None);

    // R-VPF and R-GPF per patch.
    for zone in 0..ZONES {
        let rings = usize::from(p.rings_per_zone[zone]);
        let sectors = usize::from(p.sectors_per_zone[zone]);
        for ring in 0..rings {
            for sector in 0..sectors {
                let id = layout.first_patch[zone] + ring * sectors + sector;
                let (start, end) = (b.starts[id] as usize, b.starts[id + 1] as usize);
                if start == end {
                    continue;
                }
                let points = &b.sorted[start..end];
                let slot = Slot {
                    zone,
                    ring,
                    sector,
                    id,
                    start,
                    check_heading: layout.first_ring[zone] + ring < RINGS_OF_INTEREST,
                };
                let patch = fit_patch(p, slot, points, &mut b.vertical[start..end]);
                b.patches.push(patch);
            }
        }
    }

    // GLE and TGR, ring by ring (patches are in ring order).
    let mut at = 0;
    while at < b.patches.len() {
        let (zone, ring) = (b.patches[at].zone, b.patches[at].ring);
        let mut next = at;
        while next < b.patches.len() && b.patches[next].zone == zone && b.patches[next].ring == ring
        {
            next += 1;
        }
        let concentric = layout.first_ring[usize::from(zone)] + usize::from(ring);
        decide_ring(
            p,
            concentric,
            &mut b.patches[at..next],
            &mut b.ring_flatness,
        );
        for patch in &mut b.patches[at..next] {
            if patch.status.is_ground() {
                let continuous = predict_ground_z(p, &layout, patch, concentric, &b.references)
                    .is_none_or(|(z, distance_m)| {
                        patch.mean_m[2] - z <= CONTINUITY_STEP_M + CONTINUITY_SLOPE * distance_m
                    });
                if !continuous {
                    patch.status = PatchStatus::Discontinuous;
                }
            }
        }
        for patch in &b.patches[at..next] {
            if patch.status.is_ground() {
                let [a, bb, c, _] = patch.plane;
                let clamp = |g: f32| g.clamp(-MAX_REFERENCE_SLOPE, MAX_REFERENCE_SLOPE);
                b.references[patch.id as usize] = Some(Reference {
                    mean_m: patch.mean_m,
                    gradient: [clamp(-a / c), clamp(-bb / c)],
                });
            }
        }
        at = next;
    }

    // Labels and the step test.
    for patch in b.patches.iter().filter(|q| q.status.is_ground()) {
        let thickness = patch.thickness_m;
        let range = patch.start as usize..patch.end as usize;
        let points = &b.sorted[range.clone()];
        let vertical = &b.vertical[range];
        for (pt, _) in points.iter().zip(vertical).filter(|(_, &v)| !v) {
            if distance(patch.select, pt) < thickness {
                out[pt.index as usize].label = label::GROUND;
            }
        }
        if p.max_step_m > 0.0 {
            raised_step(p, patch, points, vertical, out);
        }
    }

    // Obstacle feet. Only columns holding ground matter: they go into the table first
    // (a few thousand, so it stays in cache), then each not-ground point lowers its
    // column's floor if the column is there. Points at least the clearance above the
    // highest ground point cannot be within it of any ground point; skipping them
    // leaves every decision as it was (a column's lowest point still decides).
    if feet {
        let ground = b
            .sorted
            .iter()
            .filter(|pt| out[pt.index as usize].label == label::GROUND);
        b.columns.reset(ground.clone().count());
        let mut top_z = f32::NEG_INFINITY;
        b.column_of.clear();
        for pt in ground {
            b.column_of
                .push(b.columns.insert(b.column_key[pt.index as usize]));
            top_z = top_z.max(pt.z);
        }
        for (o, &key) in out.iter().zip(&b.column_key) {
            if o.label == label::NOT_GROUND && o.z - top_z < p.obstacle_clearance_m {
                b.columns.lower(key, o.z);
            }
        }
        // The same ground points in the same order as they were inserted.
        let mut column = b.column_of.iter();
        for pt in b.sorted.iter() {
            let o = &mut out[pt.index as usize];
            if o.label == label::GROUND {
                let Some(&slot) = column.next() else {
                    break;
                };
                if let Some(lowest) = b.columns.lowest(slot) {
                    let gap = lowest - pt.z;
                    if gap > 0.0 && gap < p.obstacle_clearance_m {
                        o.label = label::NOT_GROUND;
                    }
                }
            }
        }
    }

    // Counts, and the model plane from zone 0's ground.
    let mut near = Moments::default();
    let mut all = Moments::default();
    let mut ground_points = 0;
    let mut ground_patches = 0;
    for patch in b.patches.iter_mut() {
        let mut moments = Moments::default();
        let mut count = 0u32;
        for pt in &b.sorted[patch.start as usize..patch.end as usize] {
            if out[pt.index as usize].label == label::GROUND {
                moments.add(pt.x, pt.y, pt.z);
                count += 1;
            }
        }
        patch.ground_points = count;
        if count == 0 {
            continue;
        }
        ground_patches += 1;
        ground_points += count as usize;
        if patch.zone == 0 {
            near.merge(&moments);
        }
        all.merge(&moments);
    }
    let plane = near
        .fit()
        .or_else(|| all.fit())
        .map_or(GroundModel::NONE.plane, |fit| fit.coefficients());
    GroundModel {
        plane,
        patches: ground_patches,
        ground_points,
        unlabelled_points: unlabelled,
    }
}

/// Signed distance of a patch point to a unit-normal plane, metres.
#[inline]
fn distance(plane: [f32; 4], pt: &PatchPoint) -> f32 {
    plane[0] * pt.x + plane[1] * pt.y + plane[2] * pt.z + plane[3]
}

/// Moments of the seeds of `points` (sorted by z, R-VPF removals skipped): the points
/// below the mean of the lowest [`LOWEST_POINTS`] plus `band` (Patchwork eq. 4).
fn seed_moments(
    points: &[PatchPoint],
    removed: &[bool],
    floor_z: f32,
    lowest_points: usize,
    band: f32,
) -> Moments {
    let kept = || {
        points
            .iter()
            .zip(removed)
            .filter(|(_, &r)| !r)
            .map(|(pt, _)| pt)
    };
    let (mut sum, mut count) = (0.0f64, 0usize);
    for pt in kept().filter(|pt| pt.z >= floor_z).take(lowest_points) {
        sum += f64::from(pt.z);
        count += 1;
    }
    let lowest = if count > 0 { sum / count as f64 } else { 0.0 };
    let limit = lowest as f32 + band;
    let mut m = Moments::default();
    for pt in kept().take_while(|pt| pt.z < limit) {
        m.add(pt.x, pt.y, pt.z);
    }
    m
}

/// Moments of the kept points less than `thickness` above `plane`.
fn below_moments(
    points: &[PatchPoint],
    removed: &[bool],
    plane: [f32; 4],
    thickness: f32,
) -> Moments {
    let mut m = Moments::default();
    for (pt, _) in points.iter().zip(removed).filter(|(_, &r)| !r) {
        if distance(plane, pt) < thickness {
            m.add(pt.x, pt.y, pt.z);
        }
    }
    m
}

/// Where a patch sits in the zone model and in the sorted points.
#[derive(Debug, Clone, Copy)]
struct Slot {
    zone: usize,
    ring: usize,
    sector: usize,
    id: usize,
    start: usize,
    /// Whether the plane must pass below the sensor (the rings of interest).
    check_heading: bool,
}

/// R-VPF and R-GPF on one patch (`points` sorted by z).
fn fit_patch(p: &ZoneParams, slot: Slot, points: &[PatchPoint], vertical: &mut [bool]) -> Patch {
    let Slot {
        zone,
        id,
        start,
        check_heading,
        ..
    } = slot;
    let mut patch = Patch {
        zone: zone as u8,
        ring: slot.ring as u8,
        sector: slot.sector as u16,
        points: points.len() as u32,
        ground_points: 0,
        plane: [0.0; 4],
        mean_m: [0.0; 3],
        surface_variation: 0.0,
        status: PatchStatus::TooFewPoints,
        id: id as u32,
        start: start as u32,
        end: (start + points.len()) as u32,
        select: [0.0; 4],
        flatness_m2: 0.0,
        linearity: 0.0,
        fit_points: 0,
        thickness_m: 0.0,
    };
    if points.len() < MIN_PATCH_POINTS {
        return patch;
    }
    let floor_z = if zone == 0 {
        SEED_MARGIN * p.sensor_height_m
    } else {
        f32::NEG_INFINITY
    };
    // R-VPF (Patchwork++ §III-C): peel vertical structure off the bottom of the patch.
    if zone == 0 {
        for _ in 0..FIT_ITERATIONS {
            let Some(fit) = seed_moments(
                points,
                vertical,
                floor_z,
                LOWEST_POINTS,
                VERTICAL_SEED_HEIGHT_M,
            )
            .fit() else {
                break;
            };
            if fit.normal[2] >= f64::from(p.min_uprightness) {
                break;
            }
            let plane = fit.coefficients();
            for (pt, v) in points.iter().zip(vertical.iter_mut()) {
                if !*v && distance(plane, pt).abs() < VERTICAL_THICKNESS_M {
                    *v = true;
                }
            }
        }
    }
    // R-GPF (Patchwork eq. 4-5), and once more on the lowest surface alone if the
    // plane fails the local tests.
    let mut status = PatchStatus::Degenerate;
    for (lowest, band, thickness) in [
        (LOWEST_POINTS, p.seed_height_m, p.ground_thickness_m),
        (
            RETRY_LOWEST_POINTS,
            p.seed_height_m.min(RETRY_SEED_HEIGHT_M),
            p.ground_thickness_m * RETRY_THICKNESS_SCALE,
        ),
    ] {
        let Some((fit, select, fit_points)) =
            ground_plane(points, vertical, floor_z, lowest, band, thickness)
        else {
            continue;
        };
        set_fit(&mut patch, &fit, select, fit_points);
        let [a, b, c] = fit.normal;
        let [mx, my, mz] = fit.mean;
        status = if c <= f64::from(p.min_uprightness) {
            PatchStatus::NotUpright
        } else if check_heading && a * mx + b * my + c * mz >= 0.0 {
            PatchStatus::AboveSensor
        } else {
            // Label with the full thickness: the retry only had to find the plane.
            patch.thickness_m = p.ground_thickness_m;
            return patch;
        };
    }
    patch.status = status;
    patch
}

/// R-GPF's seed plane and [`FIT_ITERATIONS`] refits to the points less than
/// `thickness` above the last plane: the final fit, the plane that selected its
/// points, and their number.
fn ground_plane(
    points: &[PatchPoint],
    vertical: &[bool],
    floor_z: f32,
    lowest_points: usize,
    band: f32,
    thickness: f32,
) -> Option<(PlaneFit, [f32; 4], usize)> {
    let mut fit = seed_moments(points, vertical, floor_z, lowest_points, band).fit()?;
    let mut select = fit.coefficients();
    let mut fit_points = 0;
    for _ in 0..FIT_ITERATIONS {
        select = fit.coefficients();
        let m = below_moments(points, vertical, select, thickness);
        fit_points = m.count();
        fit = m.fit()?;
    }
    Some((fit, select, fit_points))
}

fn set_fit(patch: &mut Patch, fit: &PlaneFit, select: [f32; 4], fit_points: usize) {
    patch.plane = fit.coefficients();
    patch.mean_m = [fit.mean[0] as f32, fit.mean[1] as f32, fit.mean[2] as f32];
    patch.surface_variation = fit.surface_variation() as f32;
    patch.flatness_m2 = fit.flatness_m2() as f32;
    patch.linearity = fit.linearity().min(f64::from(f32::MAX)) as f32;
    patch.select = select;
    patch.fit_points = fit_points as u32;
    patch.status = PatchStatus::Ground;
}

/// The ground height at `patch`'s mean predicted by the accepted patches of the nearest
/// inner ring that has any overlapping it (±1 sector), and the distance predicted
/// over: the lower median of their predictions, so neither a wrongly accepted car roof
/// (too high) nor a neighbour tilted by a wall's foot (too low) decides alone.
fn predict_ground_z(
    p: &ZoneParams,
    layout: &Layout,
    patch: &Patch,
    concentric: usize,
    references: &[Option<Reference>],
) -> Option<(f32, f32)> {
    let zone = usize::from(patch.zone);
    let width = layout.sector_width[zone];
    let (from, to) = (
        f32::from(patch.sector) * width,
        (f32::from(patch.sector) + 1.0) * width,
    );
    let [mx, my, _] = patch.mean_m;
    if concentric == 0 {
        // The sensor stands on the ground: level ground at -sensor_height below it.
        return Some((-p.sensor_height_m, mx.hypot(my)));
    }
    for inner in (0..concentric).rev() {
        let z = (0..ZONES)
            .rev()
            .find(|&z| layout.first_ring[z] <= inner)
            .unwrap_or(0);
        let ring = inner - layout.first_ring[z];
        let sectors = usize::from(p.sectors_per_zone[z]);
        let w = layout.sector_width[z];
        let first = (from / w).floor() as isize - 1;
        let last = ((to / w).ceil() as isize).max(first + 2);
        let mut found = [(0.0f32, 0.0f32); MAX_CANDIDATES];
        let mut count = 0;
        for s in first..=last {
            let s = s.rem_euclid(sectors as isize) as usize;
            let id = layout.first_patch[z] + ring * sectors + s;
            if let (Some(Some(r)), true) = (references.get(id), count < MAX_CANDIDATES) {
                let (dx, dy) = (mx - r.mean_m[0], my - r.mean_m[1]);
                let z_m = r.mean_m[2] + r.gradient[0] * dx + r.gradient[1] * dy;
                found[count] = (z_m, dx.hypot(dy));
                count += 1;
            }
        }
        if count > 0 {
            let found = &mut found[..count];
            found.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
            // The lower median: robust to one bad neighbour either way.
            return Some(found[(count - 1) / 2]);
        }
    }
    None
}

/// GLE (Patchwork eq. 6-8, Patchwork++ §III-D) and TGR (Patchwork++ eq. 9) for the
/// fitted patches of one ring.
fn decide_ring(p: &ZoneParams, concentric: usize, patches: &mut [Patch], flatness: &mut Vec<f64>) {
    flatness.clear();
    let interest = concentric < RINGS_OF_INTEREST;
    for patch in patches.iter_mut() {
        if patch.status != PatchStatus::Ground {
            continue;
        }
        let mz = patch.mean_m[2];
        patch.status = if !interest {
            PatchStatus::Ground
        } else {
            let elevation_m = mz + p.sensor_height_m;
            let low = elevation_m < p.max_elevation_m[concentric];
            let flat = patch.surface_variation < p.max_flatness[concentric];
            if low {
                flatness.push(f64::from(patch.flatness_m2));
            }
            if low || flat {
                PatchStatus::Ground
            } else {
                PatchStatus::Elevated
            }
        };
    }
    if !interest || !patches.iter().any(|q| q.status == PatchStatus::Elevated) {
        return;
    }
    // TGR: the ring's flatness statistics (Patchwork++ calc_mean_stdev: sample σ, and
    // zero for fewer than two values).
    let (mean, sigma) = if flatness.len() > 1 {
        let n = flatness.len() as f64;
        let mean = flatness.iter().sum::<f64>() / n;
        let var = flatness
            .iter()
            .map(|f| (f - mean) * (f - mean))
            .sum::<f64>()
            / (n - 1.0);
        (mean, var.sqrt())
    } else {
        (0.0, 0.0)
    };
    let mu = mean + TGR_SIGMAS * sigma;
    let thickness_sq = f64::from(p.ground_thickness_m) * f64::from(p.ground_thickness_m);
    for patch in patches
        .iter_mut()
        .filter(|q| q.status == PatchStatus::Elevated)
    {
        let f = f64::from(patch.flatness_m2);
        // Eq. 9's soft threshold, with a degenerate μ (no accepted patch) rejecting.
        let mut probability = if mu > 0.0 {
            1.0 / (1.0 + ((f - mu) / (mu / 10.0)).exp())
        } else {
            0.0
        };
        if patch.fit_points > 1500 && f < thickness_sq {
            probability = 1.0;
        }
        if f64::from(patch.linearity) > TGR_MAX_LINEARITY {
            probability = 0.0;
        }
        if probability > 0.5 {
            patch.status = PatchStatus::Reverted;
        }
    }
}

/// The step test on a ground patch: labels as ground the points of a raised surface
/// (curb top, sidewalk) at most `max_step_m` above the patch plane that fit an upright
/// plane of their own.
fn raised_step(
    p: &ZoneParams,
    patch: &Patch,
    points: &[PatchPoint],
    vertical: &[bool],
    out: &mut [Point],
) {
    let plane = patch.select;
    let (lo, hi) = (patch.thickness_m, p.max_step_m);
    if hi <= lo {
        return;
    }
    let in_band = |pt: &PatchPoint| {
        let h = distance(plane, pt);
        h >= lo && h < hi
    };
    let mut band = Moments::default();
    for (pt, _) in points.iter().zip(vertical).filter(|(_, &v)| !v) {
        if in_band(pt) {
            band.add(pt.x, pt.y, pt.z);
        }
    }
    if band.count() < MIN_STEP_POINTS {
        return;
    }
    let Some(fit) = band.fit() else {
        return;
    };
    if fit.normal[2] <= f64::from(p.min_uprightness) {
        return;
    }
    let step = fit.coefficients();
    for (pt, _) in points.iter().zip(vertical).filter(|(_, &v)| !v) {
        if in_band(pt) && distance(step, pt).abs() < lo {
            out[pt.index as usize].label = label::GROUND;
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn azimuth_matches_atan2_everywhere() {
        for i in 0..3600 {
            let t = i as f32 * 0.1f32.to_radians() + 0.0003;
            let (y, x) = (5.0 * t.sin(), 5.0 * t.cos());
            let want = y.atan2(x).rem_euclid(std::f32::consts::TAU);
            let got = azimuth(y, x);
            let diff = (got - want).abs();
            assert!(
                diff < 1.5e-5 || (std::f32::consts::TAU - diff) < 1.5e-5,
                "{t}: {got} vs {want}"
            );
            assert!((0.0..std::f32::consts::TAU).contains(&got));
        }
    }

    #[test]
    fn layout_covers_the_range_with_the_papers_zone_edges() {
        let p = ZoneParams::default();
        let l = Layout::new(&p);
        assert!((l.min_range[1] - 12.3625).abs() < 1e-4);
        assert!((l.min_range[2] - 22.025).abs() < 1e-4);
        assert!((l.min_range[3] - 41.35).abs() < 1e-4);
        assert_eq!(l.first_patch[ZONES], 2 * 16 + 4 * 32 + 4 * 54 + 4 * 32);
        assert_eq!(l.patch_of(&p, 2.71, 0.0), 0);
        let last = std::f32::consts::TAU - 1e-3;
        assert_eq!(l.patch_of(&p, 80.0, last), l.first_patch[ZONES] - 1);
    }
}
