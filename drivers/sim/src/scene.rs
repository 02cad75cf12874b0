//! The world the simulated sensor sees: a street or a room, as analytic surfaces a ray
//! is intersected with exactly.
//!
//! World frame: x along the street, y to its left, z up, metres. The street is
//! infinitely long: its layout ([`STREET_TILE_LENGTH_M`] of buildings, poles, trees,
//! cars and pedestrians, built from a seed) repeats along x on a road plane that keeps
//! rising, so a sensor may drive down it for hours. Moving objects move linearly with
//! time and never wrap; each tile copy of an object is its own instance (see
//! [`GroundTruth::object_id`](crate::GroundTruth::object_id)).

use crate::pose::{sub, wrap_pi};
use crate::rng::SceneRng;
use crate::room::Room;

type Vec3 = [f64; 3];

/// Semantic class of the surface a return came from.
///
/// Values are stable: they are written to label files. Ground classes (see
/// [`Class::is_ground`]) are what a ground segmenter should call ground.
#[repr(u8)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Class {
    /// No surface: the ray escaped or its surface was beyond the maximum range. Never
    /// the class of a returned point.
    #[default]
    Unlabelled = 0,
    /// Asphalt between the curbs.
    Road = 1,
    /// Raised pavement between curb and facade (and the ground behind the facades).
    Sidewalk = 2,
    /// The curb's vertical face and its top stone.
    Curb = 3,
    /// Facades, window and door recesses, roofs' parapets.
    Building = 4,
    /// Light and sign poles.
    Pole = 5,
    /// Sign plates on poles (retro-reflective: high reflectivity).
    TrafficSign = 6,
    /// Tree trunks.
    Trunk = 7,
    /// Tree crowns.
    Vegetation = 8,
    /// Parked and moving cars (body, cabin, wheels).
    Car = 9,
    /// Pedestrians.
    Pedestrian = 10,
    /// The room's floor.
    Floor = 11,
    /// The room's walls.
    Wall = 12,
    /// The room's boxes.
    Obstacle = 13,
}

impl Class {
    /// Every class, in value order.
    pub const ALL: [Class; 14] = [
        Class::Unlabelled,
        Class::Road,
        Class::Sidewalk,
        Class::Curb,
        Class::Building,
        Class::Pole,
        Class::TrafficSign,
        Class::Trunk,
        Class::Vegetation,
        Class::Car,
        Class::Pedestrian,
        Class::Floor,
        Class::Wall,
        Class::Obstacle,
    ];

    /// The class stored as `value`, if there is one.
    pub fn from_u8(value: u8) -> Option<Class> {
        Self::ALL.get(usize::from(value)).copied()
    }

    /// Whether a ground segmenter should call this surface ground: road, sidewalk,
    /// curb and floor.
    pub fn is_ground(self) -> bool {
        matches!(
            self,
            Class::Road | Class::Sidewalk | Class::Curb | Class::Floor
        )
    }

    /// Whether surfaces of this class belong to countable objects, which carry a
    /// non-zero object id (the rest is "stuff", id 0).
    pub fn is_thing(self) -> bool {
        matches!(
            self,
            Class::Pole
                | Class::TrafficSign
                | Class::Trunk
                | Class::Vegetation
                | Class::Car
                | Class::Pedestrian
                | Class::Obstacle
        )
    }

    /// Lower-case name, for reports and CSV.
    pub fn name(self) -> &'static str {
        match self {
            Class::Unlabelled => "unlabelled",
            Class::Road => "road",
            Class::Sidewalk => "sidewalk",
            Class::Curb => "curb",
            Class::Building => "building",
            Class::Pole => "pole",
            Class::TrafficSign => "traffic_sign",
            Class::Trunk => "trunk",
            Class::Vegetation => "vegetation",
            Class::Car => "car",
            Class::Pedestrian => "pedestrian",
            Class::Floor => "floor",
            Class::Wall => "wall",
            Class::Obstacle => "obstacle",
        }
    }
}

/// The road surface: the plane `z = slope x + crossfall y` (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadPlane {
    /// Rise per metre along x (longitudinal grade).
    pub slope: f64,
    /// Rise per metre along y (cross slope, towards the left curb).
    pub crossfall: f64,
}

impl RoadPlane {
    /// Road height at (x, y), metres.
    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.slope * x_m + self.crossfall * y_m
    }
}

/// The street's road: a 1 % grade (a gentle hill, enough that a flat-ground assumption
/// is measurably wrong over 50 m) and a 2 % crossfall, the usual drainage slope.
pub const STREET_ROAD: RoadPlane = RoadPlane {
    slope: 0.01,
    crossfall: 0.02,
};

/// Half the road's width between the curb faces, metres: two 3.5 m driving lanes and
/// two 2 m parking lanes, a common urban cross-section.
pub const ROAD_HALF_WIDTH_M: f64 = 5.5;

/// Height of the curb face above the road at the curb line, metres (typical 0.10-0.18).
pub const CURB_HEIGHT_M: f64 = 0.15;

/// Width of the curb's top stone, labelled [`Class::Curb`], metres.
pub const CURB_TOP_WIDTH_M: f64 = 0.15;

/// Width of the sidewalk from the curb line to the building line, metres.
pub const SIDEWALK_WIDTH_M: f64 = 3.0;

/// Cross slope of the sidewalk, rising away from the road, so it drains into the gutter.
pub const SIDEWALK_CROSSFALL: f64 = 0.02;

/// Length of the street layout that repeats along x, metres: more than twice the
/// VLP-16's 100 m range, so one scan never sees the same object twice.
pub const STREET_TILE_LENGTH_M: f64 = 300.0;

/// Depth of every building behind its facade, metres (only its sides in alleys show).
const BUILDING_DEPTH_M: f64 = 12.0;

/// Smallest ray parameter counted as a hit, metres: rejects self-intersection at the
/// origin from rounding.
const HIT_EPSILON_M: f64 = 1e-9;

// Reflectivity of the stuff surfaces (Velodyne calibrated scale, 0-100 diffuse):
// dark asphalt, lighter concrete, granite curb; the room keeps the intensities of
// `Room::cast` (floor 20, walls 60, boxes 120).
const ROAD_REFLECTIVITY: u8 = 12;
const SIDEWALK_REFLECTIVITY: u8 = 30;
const CURB_REFLECTIVITY: u8 = 45;
const FLOOR_REFLECTIVITY: u8 = 20;
const WALL_REFLECTIVITY: u8 = 60;
const OBSTACLE_REFLECTIVITY: u8 = 120;

/// The first surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance from the ray origin, metres.
    pub range_m: f64,
    /// What the surface is.
    pub class: Class,
    /// Which object it belongs to; 0 for stuff (road, sidewalk, curb, buildings, room).
    pub object_id: u32,
    /// Calibrated reflectivity the sensor would report, 0-255.
    pub reflectivity: u8,
}

/// A ray with its reciprocal direction precomputed for the slab tests.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ray {
    pub(crate) origin: Vec3,
    pub(crate) dir: Vec3,
    inv: Vec3,
}

impl Ray {
    /// A ray from `origin` along the unit vector `dir`.
    pub(crate) fn new(origin: Vec3, dir: Vec3) -> Self {
        Self {
            origin,
            dir,
            inv: dir.map(|d| 1.0 / d),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Ground {
    Street {
        road: RoadPlane,
    },
    Room {
        half_length_m: f64,
        half_width_m: f64,
        wall_height_m: f64,
    },
}

/// Windows and a door cut into a building's street face: a grid of rectangular
/// recesses, one column per `column_pitch_m`, one row per floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Facade {
    first_x_m: f64,
    column_pitch_m: f64,
    columns: u32,
    base_z_m: f64,
    floor_height_m: f64,
    floors: u32,
    window_width_m: f64,
    sill_m: f64,
    window_height_m: f64,
    window_depth_m: f64,
    door_column: u32,
    door_width_m: f64,
    door_height_m: f64,
    door_depth_m: f64,
}

impl Facade {
    /// The opening under the face point (x, z): its x range, z range and depth.
    fn opening_at(&self, x: f64, z: f64) -> Option<([f64; 2], [f64; 2], f64)> {
        let u = (x - self.first_x_m) / self.column_pitch_m;
        let v = (z - self.base_z_m) / self.floor_height_m;
        if !(0.0..f64::from(self.columns)).contains(&u)
            || !(0.0..f64::from(self.floors)).contains(&v)
        {
            return None;
        }
        let (column, floor) = (u.floor(), v.floor());
        let centre_x = self.first_x_m + (column + 0.5) * self.column_pitch_m;
        let floor_z = self.base_z_m + floor * self.floor_height_m;
        let (width, z0, z1, depth) = if floor == 0.0 && column == f64::from(self.door_column) {
            let top = floor_z + self.door_height_m;
            (self.door_width_m, floor_z, top, self.door_depth_m)
        } else {
            let sill = floor_z + self.sill_m;
            let top = sill + self.window_height_m;
            (self.window_width_m, sill, top, self.window_depth_m)
        };
        let half = width / 2.0;
        ((x - centre_x).abs() < half && z >= z0 && z < z1).then_some((
            [centre_x - half, centre_x + half],
            [z0, z1],
            depth,
        ))
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Shape {
    /// A solid axis-aligned box.
    Cuboid { min: Vec3, max: Vec3 },
    /// A solid box whose street face (at min y or max y) has recessed openings.
    Building {
        min: Vec3,
        max: Vec3,
        front_is_min_y: bool,
        facade: Facade,
    },
    /// A solid vertical cylinder with a flat top.
    Cylinder {
        centre_xy: [f64; 2],
        radius_m: f64,
        z_min: f64,
        z_max: f64,
    },
    /// A solid axis-aligned ellipsoid.
    Ellipsoid { centre: Vec3, radii: Vec3 },
}

impl Shape {
    fn bounds(&self) -> (Vec3, Vec3) {
        match *self {
            Shape::Cuboid { min, max } | Shape::Building { min, max, .. } => (min, max),
            Shape::Cylinder {
                centre_xy: [x, y],
                radius_m: r,
                z_min,
                z_max,
            } => ([x - r, y - r, z_min], [x + r, y + r, z_max]),
            Shape::Ellipsoid {
                centre: c,
                radii: r,
            } => (
                [c[0] - r[0], c[1] - r[1], c[2] - r[2]],
                [c[0] + r[0], c[1] + r[1], c[2] + r[2]],
            ),
        }
    }

    /// Distance along `ray` (origin in the shape's frame) to the first contact.
    fn hit(&self, ray: &Ray) -> Option<f64> {
        let (o, d) = (ray.origin, ray.dir);
        match *self {
            Shape::Cuboid { min, max } => {
                let (t_near, _, _) = slab(ray, &min, &max)?;
                (t_near > HIT_EPSILON_M).then_some(t_near)
            }
            Shape::Building {
                min,
                max,
                front_is_min_y,
                facade,
            } => {
                let (t_near, _, axis) = slab(ray, &min, &max)?;
                if t_near <= HIT_EPSILON_M {
                    return None;
                }
                let through_front = axis == 1 && (d[1] > 0.0) == front_is_min_y;
                if through_front {
                    let x = o[0] + t_near * d[0];
                    let z = o[2] + t_near * d[2];
                    if let Some((xs, zs, depth)) = facade.opening_at(x, z) {
                        // The recess is a box carved out of the solid that opens only on
                        // the face, so a ray entering it meets the solid where it leaves
                        // the box (its back wall, jambs, sill or lintel): exact CSG.
                        let (y0, y1) = if front_is_min_y {
                            (min[1], min[1] + depth)
                        } else {
                            (max[1] - depth, max[1])
                        };
                        let recess_min = [xs[0], y0, zs[0]];
                        let recess_max = [xs[1], y1, zs[1]];
                        if let Some((_, t_far, _)) = slab(ray, &recess_min, &recess_max) {
                            return Some(t_far.max(t_near));
                        }
                    }
                }
                Some(t_near)
            }
            Shape::Cylinder {
                centre_xy,
                radius_m,
                z_min,
                z_max,
            } => {
                // |(o + t d - c)_xy|² = r²: a t² + 2 b t + c = 0 with a = |d_xy|².
                let (ox, oy) = (o[0] - centre_xy[0], o[1] - centre_xy[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                if a > 1e-12 {
                    let b = ox * d[0] + oy * d[1];
                    let c = ox * ox + oy * oy - radius_m * radius_m;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = o[2] + t * d[2];
                        if t > HIT_EPSILON_M && (z_min..=z_max).contains(&z) {
                            return Some(t);
                        }
                    }
                }
                // Entering above the top: through the cap, if at all.
                if d[2] < 0.0 && o[2] > z_max {
                    let t = (z_max - o[2]) / d[2];
                    let (px, py) = (ox + t * d[0], oy + t * d[1]);
                    if px * px + py * py <= radius_m * radius_m {
                        return Some(t);
                    }
                }
                None
            }
            Shape::Ellipsoid { centre, radii } => {
                // Scale to the unit sphere; t is unchanged by the linear map.
                let oc = [0, 1, 2].map(|i| (o[i] - centre[i]) / radii[i]);
                let dc = [0, 1, 2].map(|i| d[i] / radii[i]);
                let a = dot(dc, dc);
                let b = dot(oc, dc);
                let c = dot(oc, oc) - 1.0;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                (t > HIT_EPSILON_M).then_some(t)
            }
        }
    }
}

fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Slab method (Kay & Kajiya 1986): the entry and exit distances of a ray through an
/// axis-aligned box and the axis whose faces it entered through, or None on a miss.
fn slab(ray: &Ray, min: &Vec3, max: &Vec3) -> Option<(f64, f64, usize)> {
    let mut t_near = f64::NEG_INFINITY;
    let mut t_far = f64::INFINITY;
    let mut axis = 0;
    for i in 0..3 {
        let o = ray.origin[i];
        if ray.inv[i].is_infinite() {
            if o < min[i] || o > max[i] {
                return None;
            }
            continue;
        }
        let t1 = (min[i] - o) * ray.inv[i];
        let t2 = (max[i] - o) * ray.inv[i];
        let (lo, hi) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
        if lo > t_near {
            t_near = lo;
            axis = i;
        }
        t_far = t_far.min(hi);
    }
    (t_near <= t_far && t_far > 0.0).then_some((t_near, t_far, axis))
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Part {
    shape: Shape,
    class: Class,
    reflectivity: u8,
}

/// One static or moving thing (or a building, with id 0): its parts in `Scene::parts`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Object {
    /// 1..=65535 within a tile, or 0 for stuff.
    id: u32,
    /// Bounds of all parts at t = 0, tile copy 0.
    min_m: Vec3,
    max_m: Vec3,
    velocity_mps: Vec3,
    first_part: usize,
    part_count: usize,
}

/// An object copy a ray may hit: which object, its tile shift, and its instance id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Candidate {
    object: u32,
    shift_m: Vec3,
    id: u32,
}

/// The horizontal wedge a packet's rays sweep, used to skip objects outside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sweep {
    /// Sensor position (x, y) in the middle of the packet, metres.
    pub(crate) origin_xy: [f64; 2],
    /// World azimuth of the wedge's centre, radians (counter-clockwise from +x).
    pub(crate) centre_rad: f64,
    /// Half the wedge's opening, radians, margins included; >= π keeps everything.
    pub(crate) half_width_rad: f64,
    /// Middle of the packet, seconds since the simulation start.
    pub(crate) time_s: f64,
    /// Packet duration, seconds (moving objects' bounds grow by what they travel).
    pub(crate) duration_s: f64,
    /// Extra radius for every object, metres: the sensor's own travel and beam offsets.
    pub(crate) slack_m: f64,
    /// Farthest range that counts, metres.
    pub(crate) max_range_m: f64,
}

/// A static scene with moving objects, ray-cast analytically.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    ground: Ground,
    objects: Vec<Object>,
    parts: Vec<Part>,
    /// The layout repeats every `tile_length_m` along x, rising by `tile_rise_m`.
    tile_length_m: Option<f64>,
    tile_rise_m: f64,
}

/// The running best hit of one ray.
#[derive(Debug, Clone, Copy)]
struct Best {
    t: f64,
    class: Class,
    id: u32,
    reflectivity: u8,
}

impl Scene {
    /// The indoor room (floor at z = 0, walls and boxes of `room`), sensor inside.
    ///
    /// [`Room`] describes the room in the frame of a sensor standing at its centre,
    /// `floor_depth_m` above the floor; this world frame puts the floor at z = 0 instead.
    pub fn room(room: &Room) -> Scene {
        let lift = f64::from(room.floor_depth_m);
        let mut builder = Builder::default();
        for b in &room.boxes {
            let min = [0, 1, 2].map(|i| f64::from(b.min[i]) + if i == 2 { lift } else { 0.0 });
            let max = [0, 1, 2].map(|i| f64::from(b.max[i]) + if i == 2 { lift } else { 0.0 });
            builder.thing(
                [0.0; 3],
                &[Part {
                    shape: Shape::Cuboid { min, max },
                    class: Class::Obstacle,
                    reflectivity: OBSTACLE_REFLECTIVITY,
                }],
            );
        }
        Scene {
            ground: Ground::Room {
                half_length_m: f64::from(room.half_length_m),
                half_width_m: f64::from(room.half_width_m),
                wall_height_m: f64::from(room.wall_height_m),
            },
            objects: builder.objects,
            parts: builder.parts,
            tile_length_m: None,
            tile_rise_m: 0.0,
        }
    }

    /// The street, its layout drawn from `seed`: road on [`STREET_ROAD`] between curbs at
    /// y = ±[`ROAD_HALF_WIDTH_M`], raised sidewalks, facades with window and door
    /// recesses (and alleys between some buildings), poles with signs, trees, parked
    /// cars in the parking lanes, cars driving in the left lane (towards -x) and
    /// pedestrians walking both ways on both sidewalks.
    pub fn street(seed: u64) -> Scene {
        let mut rng = SceneRng::new(seed);
        let mut b = Builder::default();
        let road = STREET_ROAD;
        for side in [1.0, -1.0] {
            street_buildings(&mut b, &mut rng, side);
            let poles = street_poles(&mut b, &mut rng, side);
            street_trees(&mut b, &mut rng, side, &poles);
            street_parked_cars(&mut b, &mut rng, side);
            street_pedestrians(&mut b, &mut rng, side);
        }
        street_moving_cars(&mut b, &mut rng);
        Scene {
            ground: Ground::Street { road },
            objects: b.objects,
            parts: b.parts,
            tile_length_m: Some(STREET_TILE_LENGTH_M),
            tile_rise_m: road.slope * STREET_TILE_LENGTH_M,
        }
    }

    /// Height of the ground (road, sidewalk, floor) at (x, y), metres; on the curb line
    /// itself, the road's.
    pub fn ground_height_m(&self, x_m: f64, y_m: f64) -> f64 {
        match self.ground {
            Ground::Street { road } => {
                if y_m.abs() <= ROAD_HALF_WIDTH_M {
                    road.height_m(x_m, y_m)
                } else {
                    sidewalk_height_m(&road, x_m, y_m)
                }
            }
            Ground::Room { .. } => 0.0,
        }
    }

    /// Length of the repeating street layout, metres; None for the room.
    pub fn tile_length_m(&self) -> Option<f64> {
        self.tile_length_m
    }

    /// The velocity of object instance `object_id` (a [`Hit::object_id`], any tile
    /// copy: copies move alike), m/s in the world frame; `[0.0; 3]` for a static thing,
    /// `None` for stuff (id 0) or an id the scene does not have. With the per-return
    /// object ids this tells which returns came from something moving.
    pub fn object_velocity_mps(&self, object_id: u32) -> Option<[f64; 3]> {
        let base = object_id & 0xFFFF;
        if base == 0 {
            return None;
        }
        self.objects
            .iter()
            .find(|o| o.id == base)
            .map(|o| o.velocity_mps)
    }

    /// The first surface along the ray from `origin_m` in the unit direction
    /// `direction` at `time_s` seconds after the start (moving objects move), if one is
    /// nearer than `max_range_m`. Tests every object; the packet simulator culls first.
    pub fn cast(
        &self,
        origin_m: [f64; 3],
        direction: [f64; 3],
        time_s: f64,
        max_range_m: f64,
    ) -> Option<Hit> {
        let ray = Ray::new(origin_m, direction);
        let mut best = self.ground_hit(&ray, max_range_m);
        for object in &self.objects {
            let centre_x =
                0.5 * (object.min_m[0] + object.max_m[0]) + object.velocity_mps[0] * time_s;
            for copy in self.copies(centre_x, origin_m[0]) {
                let shift = self.copy_shift(copy);
                self.object_hit(
                    object,
                    shift,
                    copy_id(object.id, copy),
                    &ray,
                    time_s,
                    &mut best,
                );
            }
        }
        finish(best)
    }

    /// The most object copies [`Self::collect_candidates`] can gather (three tile copies
    /// of every object), so a simulator can reserve its candidate buffer once.
    pub(crate) fn max_candidates(&self) -> usize {
        self.objects.len().saturating_mul(3)
    }

    /// Casts `ray` against the ground and the objects in `candidates` only.
    pub(crate) fn cast_among(
        &self,
        candidates: &[Candidate],
        ray: &Ray,
        time_s: f64,
        max_range_m: f64,
    ) -> Option<Hit> {
        let mut best = self.ground_hit(ray, max_range_m);
        for c in candidates {
            if let Some(object) = self.objects.get(c.object as usize) {
                self.object_hit(object, c.shift_m, c.id, ray, time_s, &mut best);
            }
        }
        finish(best)
    }

    /// Collects into `out` (cleared first) every object copy whose horizontal bounding
    /// circle, during the sweep, overlaps the sweep's wedge within its range.
    pub(crate) fn collect_candidates(&self, sweep: &Sweep, out: &mut Vec<Candidate>) {
        out.clear();
        let [ox, oy] = sweep.origin_xy;
        for (index, object) in self.objects.iter().enumerate() {
            let v = object.velocity_mps;
            let speed_xy = v[0].hypot(v[1]);
            let cx = 0.5 * (object.min_m[0] + object.max_m[0]) + v[0] * sweep.time_s;
            let cy = 0.5 * (object.min_m[1] + object.max_m[1]) + v[1] * sweep.time_s;
            let radius = 0.5
                * (object.max_m[0] - object.min_m[0]).hypot(object.max_m[1] - object.min_m[1])
                + 0.5 * speed_xy * sweep.duration_s
                + sweep.slack_m;
            for copy in self.copies(cx, ox) {
                let shift = self.copy_shift(copy);
                let (dx, dy) = (cx + shift[0] - ox, cy - oy);
                let distance = dx.hypot(dy);
                if distance - radius > sweep.max_range_m {
                    continue;
                }
                if sweep.half_width_rad < std::f64::consts::PI && distance > radius {
                    let half = (radius / distance).asin();
                    let off = wrap_pi(dy.atan2(dx) - sweep.centre_rad).abs();
                    if off > sweep.half_width_rad + half {
                        continue;
                    }
                }
                out.push(Candidate {
                    object: index as u32,
                    shift_m: shift,
                    id: copy_id(object.id, copy),
                });
            }
        }
    }

    /// The tile copies of an object centred at `centre_x` worth testing from `origin_x`.
    fn copies(&self, centre_x: f64, origin_x: f64) -> std::ops::RangeInclusive<i64> {
        match self.tile_length_m {
            None => 0..=0,
            Some(length) => {
                let nearest = ((origin_x - centre_x) / length).round() as i64;
                nearest - 1..=nearest + 1
            }
        }
    }

    fn copy_shift(&self, copy: i64) -> Vec3 {
        let length = self.tile_length_m.unwrap_or(0.0);
        let k = copy as f64;
        [k * length, 0.0, k * self.tile_rise_m]
    }

    fn object_hit(
        &self,
        object: &Object,
        shift: Vec3,
        id: u32,
        ray: &Ray,
        time_s: f64,
        best: &mut Best,
    ) {
        let v = object.velocity_mps;
        let offset = [
            shift[0] + v[0] * time_s,
            shift[1] + v[1] * time_s,
            shift[2] + v[2] * time_s,
        ];
        // Move the ray into the object's frame rather than the object to the ray.
        let local = Ray {
            origin: sub(ray.origin, offset),
            ..*ray
        };
        match slab(&local, &object.min_m, &object.max_m) {
            Some((t_near, _, _)) if t_near < best.t => {}
            _ => return,
        }
        let parts = self
            .parts
            .get(object.first_part..object.first_part + object.part_count)
            .unwrap_or(&[]);
        for part in parts {
            if let Some(t) = part.shape.hit(&local) {
                if t < best.t {
                    *best = Best {
                        t,
                        class: part.class,
                        id,
                        reflectivity: part.reflectivity,
                    };
                }
            }
        }
    }

    fn ground_hit(&self, ray: &Ray, max_range_m: f64) -> Best {
        let mut best = Best {
            t: max_range_m,
            class: Class::Unlabelled,
            id: 0,
            reflectivity: 0,
        };
        let (o, d) = (ray.origin, ray.dir);
        let mut consider = |t: f64, class: Class, reflectivity: u8| {
            if t > HIT_EPSILON_M && t < best.t {
                best = Best {
                    t,
                    class,
                    id: 0,
                    reflectivity,
                };
            }
        };
        match self.ground {
            Ground::Street { road } => {
                let hw = ROAD_HALF_WIDTH_M;
                if let Some(t) = plane_hit(ray, road.slope, road.crossfall, 0.0) {
                    if (o[1] + t * d[1]).abs() < hw {
                        consider(t, Class::Road, ROAD_REFLECTIVITY);
                    }
                }
                for side in [1.0, -1.0] {
                    // Sidewalk plane: z = road(x, ±hw) + curb + cs (|y| - hw).
                    let b = side * SIDEWALK_CROSSFALL;
                    let h = side * road.crossfall * hw + CURB_HEIGHT_M - SIDEWALK_CROSSFALL * hw;
                    if let Some(t) = plane_hit(ray, road.slope, b, h) {
                        let out = side * (o[1] + t * d[1]) - hw;
                        if out >= 0.0 {
                            if out < CURB_TOP_WIDTH_M {
                                consider(t, Class::Curb, CURB_REFLECTIVITY);
                            } else {
                                consider(t, Class::Sidewalk, SIDEWALK_REFLECTIVITY);
                            }
                        }
                    }
                    // Curb face: the plane y = ±hw between road and sidewalk, seen from
                    // the road side.
                    if side * d[1] > 0.0 && side * o[1] < hw {
                        let t = (side * hw - o[1]) / d[1];
                        let (x, z) = (o[0] + t * d[0], o[2] + t * d[2]);
                        let foot = road.height_m(x, side * hw);
                        if (foot..=foot + CURB_HEIGHT_M).contains(&z) {
                            consider(t, Class::Curb, CURB_REFLECTIVITY);
                        }
                    }
                }
            }
            Ground::Room {
                half_length_m,
                half_width_m,
                wall_height_m,
            } => {
                // The sensor is inside: the ray leaves through the floor, a wall, or
                // over a wall (no return).
                if d[2] < 0.0 {
                    consider(-o[2] / d[2], Class::Floor, FLOOR_REFLECTIVITY);
                }
                for (axis, half) in [(0, half_length_m), (1, half_width_m)] {
                    if d[axis].abs() > 1e-12 {
                        let t = (half.copysign(d[axis]) - o[axis]) / d[axis];
                        let z = o[2] + t * d[2];
                        if (0.0..=wall_height_m).contains(&z) {
                            consider(t, Class::Wall, WALL_REFLECTIVITY);
                        }
                    }
                }
            }
        }
        best
    }

    /// The object with instance `id` (tile copy decoded) and its copy shift: for tests.
    #[cfg(test)]
    pub(crate) fn instance(&self, id: u32) -> Option<(InstanceView, Vec3)> {
        let base = id & 0xFFFF;
        let copy = i64::from((id >> 16) as u16 as i16);
        let object = self.objects.iter().find(|o| o.id == base && base != 0)?;
        let parts = self.parts[object.first_part..object.first_part + object.part_count]
            .iter()
            .map(|p| (p.shape, p.class))
            .collect();
        Some((
            InstanceView {
                velocity_mps: object.velocity_mps,
                parts,
            },
            self.copy_shift(copy),
        ))
    }

    /// Ids (tile copy 0) and velocities of every object: for tests.
    #[cfg(test)]
    pub(crate) fn object_ids(&self) -> Vec<(u32, Vec3, Vec3)> {
        self.objects
            .iter()
            .map(|o| {
                (
                    o.id,
                    o.velocity_mps,
                    [0, 1, 2].map(|i| 0.5 * (o.min_m[i] + o.max_m[i])),
                )
            })
            .collect()
    }
}

/// The shapes of one object instance, for checking points against them in tests.
#[cfg(test)]
#[derive(Debug, Clone)]
pub(crate) struct InstanceView {
    pub(crate) velocity_mps: Vec3,
    pub(crate) parts: Vec<(Shape, Class)>,
}

#[cfg(test)]
impl Shape {
    /// Distance from `p` (shape frame) to the shape's surface, metres (approximate for
    /// the ellipsoid; openings of buildings ignored).
    pub(crate) fn surface_distance(&self, p: Vec3) -> f64 {
        match *self {
            Shape::Cuboid { min, max } | Shape::Building { min, max, .. } => {
                let outside = [0, 1, 2].map(|i| (min[i] - p[i]).max(p[i] - max[i]).max(0.0));
                let out = dot(outside, outside).sqrt();
                if out > 0.0 {
                    out
                } else {
                    (0..3)
                        .map(|i| (p[i] - min[i]).min(max[i] - p[i]))
                        .fold(f64::INFINITY, f64::min)
                }
            }
            Shape::Cylinder {
                centre_xy,
                radius_m,
                z_min,
                z_max,
            } => {
                let radial = (p[0] - centre_xy[0]).hypot(p[1] - centre_xy[1]) - radius_m;
                let vertical = (p[2] - z_max).max(z_min - p[2]);
                if radial > 0.0 || vertical > 0.0 {
                    radial.max(0.0).hypot(vertical.max(0.0))
                } else {
                    -radial.max(vertical)
                }
            }
            Shape::Ellipsoid { centre, radii } => {
                let q = [0, 1, 2].map(|i| (p[i] - centre[i]) / radii[i]);
                let k = dot(q, q).sqrt();
                (k - 1.0).abs() * radii.iter().fold(f64::INFINITY, |a, &b| a.min(b))
            }
        }
    }

    /// The cylinder's axis and radius, if this is a cylinder.
    pub(crate) fn as_cylinder(&self) -> Option<([f64; 2], f64)> {
        match *self {
            Shape::Cylinder {
                centre_xy,
                radius_m,
                ..
            } => Some((centre_xy, radius_m)),
            _ => None,
        }
    }
}

fn finish(best: Best) -> Option<Hit> {
    (best.class != Class::Unlabelled).then_some(Hit {
        range_m: best.t,
        class: best.class,
        object_id: best.id,
        reflectivity: best.reflectivity,
    })
}

/// Instance id of tile copy `copy` of an object whose tile-0 id is `base`: the base in
/// the low 16 bits, the copy index (two's complement) in the high 16; stuff stays 0.
fn copy_id(base: u32, copy: i64) -> u32 {
    if base == 0 {
        0
    } else {
        base | (((copy as u32) & 0xFFFF) << 16)
    }
}

/// Distance along `ray` to the plane `z = a x + b y + h`, if ahead of the origin.
fn plane_hit(ray: &Ray, a: f64, b: f64, h: f64) -> Option<f64> {
    let (o, d) = (ray.origin, ray.dir);
    // o_z + t d_z = a (o_x + t d_x) + b (o_y + t d_y) + h, solved for t.
    let denom = d[2] - a * d[0] - b * d[1];
    if denom.abs() < 1e-12 {
        return None;
    }
    let t = (a * o[0] + b * o[1] + h - o[2]) / denom;
    (t > HIT_EPSILON_M).then_some(t)
}

/// The sidewalk surface height at (x, y) for |y| > the road's half width, metres.
fn sidewalk_height_m(road: &RoadPlane, x_m: f64, y_m: f64) -> f64 {
    let hw = ROAD_HALF_WIDTH_M;
    road.height_m(x_m, hw.copysign(y_m)) + CURB_HEIGHT_M + SIDEWALK_CROSSFALL * (y_m.abs() - hw)
}

#[derive(Debug, Default)]
struct Builder {
    objects: Vec<Object>,
    parts: Vec<Part>,
    next_id: u32,
}

impl Builder {
    /// Adds a countable object with the next id.
    fn thing(&mut self, velocity_mps: Vec3, parts: &[Part]) {
        self.next_id += 1;
        let id = self.next_id;
        self.add(id, velocity_mps, parts);
    }

    /// Adds stuff (id 0).
    fn stuff(&mut self, parts: &[Part]) {
        self.add(0, [0.0; 3], parts);
    }

    fn add(&mut self, id: u32, velocity_mps: Vec3, parts: &[Part]) {
        let mut min_m = [f64::INFINITY; 3];
        let mut max_m = [f64::NEG_INFINITY; 3];
        for part in parts {
            let (lo, hi) = part.shape.bounds();
            for i in 0..3 {
                // A hair of padding keeps rays that graze a face inside the bounds.
                min_m[i] = min_m[i].min(lo[i] - 1e-6);
                max_m[i] = max_m[i].max(hi[i] + 1e-6);
            }
        }
        self.objects.push(Object {
            id,
            min_m,
            max_m,
            velocity_mps,
            first_part: self.parts.len(),
            part_count: parts.len(),
        });
        self.parts.extend_from_slice(parts);
    }
}

fn reflectivity(rng: &mut SceneRng, lo: f64, hi: f64) -> u8 {
    rng.uniform(lo, hi).clamp(0.0, 255.0) as u8
}

/// Buildings along one side (`side` = +1 left, -1 right) of one tile, end to end from
/// x = 0 to the tile length so that tiles join, with the odd alley between them.
fn street_buildings(b: &mut Builder, rng: &mut SceneRng, side: f64) {
    let road = STREET_ROAD;
    let tile = STREET_TILE_LENGTH_M;
    let mut x = 0.0;
    while x < tile - 1e-9 {
        let mut length = rng.uniform(8.0, 25.0);
        if tile - (x + length) < 8.0 {
            length = tile - x;
        }
        let last = x + length >= tile - 1e-9;
        let alley = if !last && rng.chance(0.2) {
            rng.uniform(2.5, 5.0)
        } else {
            0.0
        };
        let (x0, x1) = (x, x + length - alley);
        x += length;
        let setback = if rng.chance(0.6) {
            0.0
        } else {
            rng.uniform(0.3, 1.5)
        };
        let front = ROAD_HALF_WIDTH_M + SIDEWALK_WIDTH_M + setback;
        let (y0, y1) = if side > 0.0 {
            (front, front + BUILDING_DEPTH_M)
        } else {
            (-front - BUILDING_DEPTH_M, -front)
        };
        let base = sidewalk_height_m(&road, x0.min(x1), side * front);
        let floors = 2 + rng.below(6);
        let floor_height = rng.uniform(2.9, 3.4);
        let top = base + f64::from(floors) * floor_height + rng.uniform(0.3, 1.2);
        let width = x1 - x0;
        let pitch = rng.uniform(2.4, 3.6);
        let columns = (((width - 1.0) / pitch).floor() as u32).max(1);
        let sill = rng.uniform(0.8, 1.0);
        let facade = Facade {
            first_x_m: x0 + (width - f64::from(columns) * pitch) / 2.0,
            column_pitch_m: pitch,
            columns,
            base_z_m: base,
            floor_height_m: floor_height,
            floors,
            window_width_m: pitch * rng.uniform(0.4, 0.6),
            sill_m: sill,
            window_height_m: rng.uniform(1.2, 1.7).min(floor_height - sill - 0.3),
            window_depth_m: rng.uniform(0.12, 0.3),
            door_column: rng.below(columns),
            door_width_m: rng.uniform(1.0, 1.8).min(pitch - 0.4),
            door_height_m: rng.uniform(2.1, 2.5).min(floor_height - 0.3),
            door_depth_m: rng.uniform(0.3, 1.0),
        };
        let refl = reflectivity(rng, 30.0, 70.0);
        b.stuff(&[Part {
            shape: Shape::Building {
                min: [x0, y0, base - 2.0],
                max: [x1, y1, top],
                front_is_min_y: side > 0.0,
                facade,
            },
            class: Class::Building,
            reflectivity: refl,
        }]);
    }
}

/// Poles on one side, 0.6 m in from the curb line, some carrying a sign plate that
/// faces traffic coming along +x. Returns their x positions.
fn street_poles(b: &mut Builder, rng: &mut SceneRng, side: f64) -> Vec<f64> {
    let road = STREET_ROAD;
    let y = side * (ROAD_HALF_WIDTH_M + 0.6);
    let mut xs = Vec::new();
    let mut x = rng.uniform(0.0, 12.0);
    while x < STREET_TILE_LENGTH_M - 3.0 {
        let ground = sidewalk_height_m(&road, x, y);
        let radius = rng.uniform(0.07, 0.13);
        let height = rng.uniform(5.5, 8.5);
        let pole = Part {
            shape: Shape::Cylinder {
                centre_xy: [x, y],
                radius_m: radius,
                z_min: ground - 0.1,
                z_max: ground + height,
            },
            class: Class::Pole,
            reflectivity: reflectivity(rng, 40.0, 70.0),
        };
        if rng.chance(0.35) {
            let z = ground + rng.uniform(2.1, 2.6);
            let sign = Part {
                shape: Shape::Cuboid {
                    min: [x - radius - 0.05, y - 0.3, z],
                    max: [x - radius - 0.01, y + 0.3, z + 0.6],
                },
                class: Class::TrafficSign,
                reflectivity: reflectivity(rng, 180.0, 250.0),
            };
            b.thing([0.0; 3], &[pole, sign]);
        } else {
            b.thing([0.0; 3], &[pole]);
        }
        xs.push(x);
        x += rng.uniform(22.0, 32.0);
    }
    xs
}

/// Trees on one side, 1.3 m in from the curb line, kept clear of the poles.
fn street_trees(b: &mut Builder, rng: &mut SceneRng, side: f64, poles_x: &[f64]) {
    let road = STREET_ROAD;
    let y = side * (ROAD_HALF_WIDTH_M + 1.3);
    let mut x = rng.uniform(4.0, 14.0);
    while x < STREET_TILE_LENGTH_M - 3.0 {
        if poles_x.iter().any(|p| (p - x).abs() < 2.5) {
            x += 3.0;
            continue;
        }
        let ground = sidewalk_height_m(&road, x, y);
        let trunk_height = rng.uniform(2.6, 3.4);
        let crown_xy = rng.uniform(1.2, 1.6);
        let crown_z = rng.uniform(1.0, 1.6);
        // The crown's centre sits 0.6 of its half height above the trunk top, so its
        // lowest point (>= 1.96 m) clears pedestrians and parked cars.
        let centre_z = ground + trunk_height + 0.6 * crown_z;
        let trunk = Part {
            shape: Shape::Cylinder {
                centre_xy: [x, y],
                radius_m: rng.uniform(0.12, 0.22),
                z_min: ground - 0.1,
                z_max: ground + trunk_height,
            },
            class: Class::Trunk,
            reflectivity: reflectivity(rng, 15.0, 30.0),
        };
        let crown = Part {
            shape: Shape::Ellipsoid {
                centre: [x, y, centre_z],
                radii: [crown_xy, crown_xy, crown_z],
            },
            class: Class::Vegetation,
            reflectivity: reflectivity(rng, 25.0, 45.0),
        };
        b.thing([0.0; 3], &[trunk, crown]);
        x += rng.uniform(9.0, 16.0);
    }
}

/// A car centred at (x, y) on the road, nose towards `facing` (+1 = +x): a body box on
/// four wheel boxes with a cabin box on top (a van's cabin runs almost its length).
fn car(b: &mut Builder, rng: &mut SceneRng, centre: [f64; 2], facing: f64, velocity_mps: Vec3) {
    let road = STREET_ROAD;
    let length = rng.uniform(3.9, 4.9);
    let width = rng.uniform(1.7, 1.9);
    let (hl, hw) = (length / 2.0, width / 2.0);
    let [x, y] = centre;
    // Rest on the highest corner of the footprint; the wheels reach below the rest.
    let ground = [(-hl, -hw), (-hl, hw), (hl, -hw), (hl, hw)]
        .iter()
        .map(|(dx, dy)| road.height_m(x + dx, y + dy))
        .fold(f64::NEG_INFINITY, f64::max);
    let paint = reflectivity(rng, 30.0, 90.0);
    let van = rng.chance(0.15);
    let (rear, front, roof) = if van {
        (0.45, 0.3, rng.uniform(1.8, 2.1))
    } else {
        (0.35, 0.15, rng.uniform(1.4, 1.55))
    };
    let (cabin_x0, cabin_x1) = if facing > 0.0 {
        (x - rear * length, x + front * length)
    } else {
        (x - front * length, x + rear * length)
    };
    let mut parts = vec![
        Part {
            shape: Shape::Cuboid {
                min: [x - hl, y - hw, ground + 0.3],
                max: [x + hl, y + hw, ground + 1.0],
            },
            class: Class::Car,
            reflectivity: paint,
        },
        Part {
            shape: Shape::Cuboid {
                min: [cabin_x0, y - hw + 0.08, ground + 1.0],
                max: [cabin_x1, y + hw - 0.08, ground + roof],
            },
            class: Class::Car,
            reflectivity: if van { paint } else { 15 },
        },
    ];
    for wx in [x - hl + 0.85, x + hl - 0.85] {
        for (wy0, wy1) in [
            (y - hw + 0.02, y - hw + 0.22),
            (y + hw - 0.22, y + hw - 0.02),
        ] {
            parts.push(Part {
                shape: Shape::Cuboid {
                    min: [wx - 0.31, wy0, ground - 0.1],
                    max: [wx + 0.31, wy1, ground + 0.62],
                },
                class: Class::Car,
                reflectivity: 10,
            });
        }
    }
    b.thing(velocity_mps, &parts);
}

/// Cars parked in the parking lane along one side, with gaps and empty stretches.
fn street_parked_cars(b: &mut Builder, rng: &mut SceneRng, side: f64) {
    let y = side * (ROAD_HALF_WIDTH_M - 1.0);
    let mut x = rng.uniform(0.0, 6.0);
    loop {
        if rng.chance(0.3) {
            x += rng.uniform(4.0, 12.0);
        }
        // The longest car is 4.9 m; keep clear of the tile's end.
        if x + 5.0 > STREET_TILE_LENGTH_M - 1.0 {
            break;
        }
        car(b, rng, [x + 2.5, y], -side, [0.0; 3]);
        x += 5.0 + rng.uniform(0.8, 2.5);
    }
}

/// Three cars per tile driving in the left lane towards -x at one shared speed (so
/// they never overlap), following the road's grade.
fn street_moving_cars(b: &mut Builder, rng: &mut SceneRng) {
    let speed = -rng.uniform(8.0, 11.0);
    let velocity = [speed, 0.0, STREET_ROAD.slope * speed];
    let third = STREET_TILE_LENGTH_M / 3.0;
    for k in 0..3 {
        let x = (f64::from(k) + rng.uniform(0.1, 0.6)) * third;
        car(b, rng, [x, 1.75], -1.0, velocity);
    }
}

/// Pedestrians on one side's sidewalk: one file walking +x 2 m from the curb line,
/// one walking -x 2.5 m from it, each file at one speed (so nobody walks through
/// anybody), following the sidewalk's grade.
fn street_pedestrians(b: &mut Builder, rng: &mut SceneRng, side: f64) {
    let road = STREET_ROAD;
    for (offset_m, direction) in [(2.0, 1.0), (2.5, -1.0)] {
        let y = side * (ROAD_HALF_WIDTH_M + offset_m);
        let speed = direction * rng.uniform(1.1, 1.5);
        let velocity = [speed, 0.0, road.slope * speed];
        let quarter = STREET_TILE_LENGTH_M / 4.0;
        for k in 0..4 {
            let x = (f64::from(k) + rng.uniform(0.0, 0.7)) * quarter;
            let ground = sidewalk_height_m(&road, x, y);
            let body_height = rng.uniform(1.35, 1.55);
            let clothes = reflectivity(rng, 15.0, 60.0);
            b.thing(
                velocity,
                &[
                    Part {
                        shape: Shape::Cylinder {
                            centre_xy: [x, y],
                            radius_m: rng.uniform(0.18, 0.24),
                            z_min: ground - 0.1,
                            z_max: ground + body_height,
                        },
                        class: Class::Pedestrian,
                        reflectivity: clothes,
                    },
                    Part {
                        shape: Shape::Ellipsoid {
                            centre: [x, y, ground + body_height + 0.11],
                            radii: [0.1, 0.1, 0.13],
                        },
                        class: Class::Pedestrian,
                        reflectivity: 25,
                    },
                ],
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn down_from(x: f64, y: f64) -> Ray {
        Ray::new([x, y, 50.0], [0.0, 0.0, -1.0])
    }

    #[test]
    fn class_values_round_trip_and_ground_is_ground() {
        for (i, class) in Class::ALL.iter().enumerate() {
            assert_eq!(*class as u8 as usize, i);
            assert_eq!(Class::from_u8(i as u8), Some(*class));
        }
        assert_eq!(Class::from_u8(14), None);
        assert!(Class::Road.is_ground() && Class::Curb.is_ground());
        assert!(!Class::Car.is_ground() && !Class::Building.is_ground());
        assert!(Class::Car.is_thing() && !Class::Road.is_thing());
    }

    #[test]
    fn curb_is_fifteen_centimetres_and_the_road_slopes() {
        let scene = Scene::street(1);
        let road = STREET_ROAD;
        for x in [-40.0, 0.0, 123.0] {
            for side in [1.0, -1.0] {
                let edge = side * ROAD_HALF_WIDTH_M;
                let step = sidewalk_height_m(&road, x, edge * 1.000_001) - road.height_m(x, edge);
                assert!((step - 0.15).abs() < 1e-6, "{step}");
            }
            assert!((scene.ground_height_m(x, 0.0) - 0.01 * x).abs() < 1e-12);
        }
        // Looking straight down, the ray meets the road at its plane height, and the
        // curb top and sidewalk at the raised height (where nothing stands).
        let ground = scene.ground_hit(&down_from(0.3, -3.0), 100.0);
        assert_eq!(ground.class, Class::Road);
        assert!((50.0 - ground.t - road.height_m(0.3, -3.0)).abs() < 1e-9);
        let curb = scene.ground_hit(&down_from(0.3, 5.55), 100.0);
        assert_eq!(curb.class, Class::Curb);
        let walk = scene.ground_hit(&down_from(0.3, -7.0), 100.0);
        assert_eq!(walk.class, Class::Sidewalk);
        assert!((50.0 - walk.t - sidewalk_height_m(&road, 0.3, -7.0)).abs() < 1e-9);
    }

    #[test]
    fn a_horizontal_ray_at_wheel_height_meets_the_curb_face() {
        let scene = Scene::street(1);
        let road = STREET_ROAD;
        // From 1.5 m inside the right curb (downhill side of the crossfall) towards it,
        // 5 cm above the road at the curb line.
        let z = road.height_m(0.0, -ROAD_HALF_WIDTH_M) + 0.05;
        let best = scene.ground_hit(&Ray::new([0.0, -4.0, z], [0.0, -1.0, 0.0]), 100.0);
        assert_eq!(best.class, Class::Curb);
        assert!((best.t - 1.5).abs() < 1e-9);
    }

    #[test]
    fn window_recesses_are_deeper_than_the_facade() {
        let scene = Scene::street(3);
        // Sweep horizontal rays along the left facades at window height of floor 1:
        // ranges must take (at least) two values, face and recess, per building.
        let mut ranges = Vec::new();
        for i in 0..600 {
            let x = 20.0 + f64::from(i) * 0.1;
            let z = sidewalk_height_m(&STREET_ROAD, x, 8.5) + 3.0 + 1.5;
            let ray = Ray::new([x, 0.0, z], [0.0, 1.0, 0.0]);
            let hit = scene.cast_among(&all_candidates(&scene, x), &ray, 0.0, 100.0);
            if let Some(hit) = hit {
                if hit.class == Class::Building {
                    ranges.push(hit.range_m);
                }
            }
        }
        let front = ROAD_HALF_WIDTH_M + SIDEWALK_WIDTH_M;
        let on_face = ranges.iter().filter(|r| (**r - front).abs() < 1e-6).count();
        let recessed = ranges
            .iter()
            .filter(|r| **r > front + 0.1 && **r < front + 0.31)
            .count();
        assert!(
            on_face > 50 && recessed > 50,
            "{on_face} {recessed} of {}",
            ranges.len()
        );
    }

    fn all_candidates(scene: &Scene, x: f64) -> Vec<Candidate> {
        let mut out = Vec::new();
        scene.collect_candidates(
            &Sweep {
                origin_xy: [x, 0.0],
                centre_rad: 0.0,
                half_width_rad: 4.0,
                time_s: 0.0,
                duration_s: 0.0,
                slack_m: 0.0,
                max_range_m: 100.0,
            },
            &mut out,
        );
        out
    }

    #[test]
    fn street_has_everything_the_issue_asks_for() {
        let scene = Scene::street(42);
        let mut counts = std::collections::HashMap::new();
        for part in &scene.parts {
            *counts.entry(part.class).or_insert(0) += 1;
        }
        for class in [
            Class::Building,
            Class::Pole,
            Class::TrafficSign,
            Class::Trunk,
            Class::Vegetation,
            Class::Car,
            Class::Pedestrian,
        ] {
            assert!(
                counts.get(&class).copied().unwrap_or(0) >= 3,
                "{class:?}: {counts:?}"
            );
        }
        let moving = scene
            .objects
            .iter()
            .filter(|o| o.velocity_mps != [0.0; 3])
            .count();
        assert_eq!(
            moving,
            3 + 16,
            "three cars and sixteen pedestrians per tile"
        );
        // The public lookup agrees, for every tile copy of every object.
        for o in scene.objects.iter().filter(|o| o.id != 0) {
            for copy in [-1, 0, 2] {
                assert_eq!(
                    scene.object_velocity_mps(copy_id(o.id, copy)),
                    Some(o.velocity_mps)
                );
            }
        }
        assert_eq!(scene.object_velocity_mps(0), None);
        let unused = scene.objects.iter().map(|o| o.id).max().unwrap_or(0) + 1;
        assert_eq!(scene.object_velocity_mps(unused), None);
        assert!(scene.objects.iter().all(|o| o.id < 0x1_0000));
        // Different seeds, different streets.
        assert_ne!(Scene::street(42), Scene::street(43));
        assert_eq!(Scene::street(42), scene);
    }

    #[test]
    fn tile_copies_are_distinct_instances_that_repeat_the_layout() {
        let scene = Scene::street(5);
        let down = |x: f64| {
            let ray = down_from(x, 6.8);
            scene.cast_among(&all_candidates(&scene, x), &ray, 0.0, 100.0)
        };
        // The same tree, one tile apart: same class, same height, different instance.
        let mut checked = 0;
        for i in 0..3000 {
            let x = f64::from(i) * 0.1;
            if let (Some(a), Some(b)) = (down(x), down(x + STREET_TILE_LENGTH_M)) {
                assert_eq!(a.class, b.class);
                let rise = STREET_TILE_LENGTH_M * STREET_ROAD.slope;
                assert!((a.range_m - b.range_m - rise).abs() < 1e-6);
                if a.class.is_thing() {
                    assert_eq!(a.object_id & 0xFFFF, b.object_id & 0xFFFF);
                    assert_ne!(a.object_id, b.object_id);
                    checked += 1;
                }
            }
        }
        assert!(checked > 100, "{checked}");
    }

    #[test]
    fn room_scene_matches_room_cast() {
        let room = Room::default();
        let scene = Scene::room(&room);
        let origin = [0.0, 0.0, f64::from(room.floor_depth_m)];
        let mut compared = 0;
        for i in 0..360 {
            for e in [-15.0f64, -5.0, 0.0, 5.0, 14.0] {
                let (az, el) = (f64::from(i).to_radians(), e.to_radians());
                let dir = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
                let a = scene.cast(origin, dir, 0.0, 100.0);
                let b = room.cast(dir.map(|c| c as f32));
                match (a, b) {
                    (Some(a), Some((range, intensity))) => {
                        assert!((a.range_m - f64::from(range)).abs() < 1e-3, "{a:?} {range}");
                        assert_eq!(u16::from(a.reflectivity), intensity);
                        compared += 1;
                    }
                    (None, None) => {}
                    other => panic!("mismatch at {i} {e}: {other:?}"),
                }
            }
        }
        assert!(compared > 1000);
    }
}
