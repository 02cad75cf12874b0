//! The local map: a voxel hash with a bounded number of points per voxel, pruned by
//! distance from the sensor (Vizzo et al. 2023, Sec. III-C), stored flat so that a
//! voxel's points are contiguous and a new voxel costs no allocation once the slab has
//! grown to the working size.

use std::collections::HashMap;

use lidarflow_cloud::Point;
use nalgebra::Isometry3;

use crate::normals::{Moments, Shape};
use crate::voxel::{KeyBuild, VoxelKey};
use crate::RegisterError;

/// Farthest ring of voxels [`VoxelMap::distance_to_nearest_m`] searches: 17³ = 4913
/// lookups per query at most (8 m at the odometry's 1 m voxels).
pub const MAX_SEARCH_RING_VOXELS: i32 = 8;

/// The nearest map point to a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Neighbor {
    /// The map point, metres, map frame.
    pub point: [f32; 3],
    /// Squared distance to the query, m².
    pub dist2: f32,
    /// Slot of the voxel holding it (for [`VoxelMap::shape`]).
    pub slot: u32,
}

#[derive(Debug, Clone, Copy)]
struct VoxelMeta {
    count: u16,
    shape: Shape,
    shape_valid: bool,
}

/// A voxel-hash point map: at most `max_points_per_voxel` points per cubic voxel, kept
/// at least `voxel_size / sqrt(max_points_per_voxel)` apart (KISS-ICP 1.x's map
/// resolution), and a hard cap on the number of voxels so memory is bounded whatever
/// the input.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    voxel_size_m: f64,
    inv_voxel_size: f64,
    max_points_per_voxel: usize,
    min_spacing2_m2: f32,
    max_voxels: usize,
    index: HashMap<VoxelKey, u32, KeyBuild>,
    meta: Vec<VoxelMeta>,
    points: Vec<[f32; 3]>,
    free: Vec<u32>,
    point_count: usize,
    refused_points: u64,
    /// The 27 neighbour offsets of the search, nearest first (centre, faces, edges,
    /// corners), so the pruning bound rejects most of them before any hash lookup.
    offsets: [[i32; 3]; 27],
}

impl VoxelMap {
    /// An empty map of cubic voxels `voxel_size_m` wide holding at most
    /// `max_points_per_voxel` points each and at most `max_voxels` voxels.
    pub fn new(
        voxel_size_m: f64,
        max_points_per_voxel: usize,
        max_voxels: usize,
    ) -> Result<Self, RegisterError> {
        if !(voxel_size_m.is_finite() && voxel_size_m > 0.0) {
            return Err(RegisterError::invalid("voxel_size_m", voxel_size_m));
        }
        if max_points_per_voxel == 0 || max_points_per_voxel > usize::from(u16::MAX) {
            return Err(RegisterError::invalid(
                "max_points_per_voxel",
                max_points_per_voxel as f64,
            ));
        }
        if max_voxels == 0 || max_voxels > u32::MAX as usize {
            return Err(RegisterError::invalid("max_voxels", max_voxels as f64));
        }
        let mut offsets = [[0i32; 3]; 27];
        let mut n = 0;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    offsets[n] = [dx, dy, dz];
                    n += 1;
                }
            }
        }
        offsets.sort_by_key(|d| d[0].abs() + d[1].abs() + d[2].abs());
        let spacing = voxel_size_m / (max_points_per_voxel as f64).sqrt();
        Ok(Self {
            voxel_size_m,
            inv_voxel_size: 1.0 / voxel_size_m,
            max_points_per_voxel,
            min_spacing2_m2: (spacing * spacing) as f32,
            max_voxels,
            index: HashMap::default(),
            meta: Vec::new(),
            points: Vec::new(),
            free: Vec::new(),
            point_count: 0,
            refused_points: 0,
            offsets,
        })
    }

    /// Reserves room for `voxels` voxels, so a map that stays below that size never
    /// allocates again.
    pub fn reserve_voxels(&mut self, voxels: usize) {
        let voxels = voxels.min(self.max_voxels);
        self.index.reserve(voxels.saturating_sub(self.index.len()));
        let more = voxels.saturating_sub(self.meta.len());
        self.meta.reserve(more);
        self.points.reserve(more * self.max_points_per_voxel);
        self.free.reserve(voxels.saturating_sub(self.free.len()));
    }

    /// Edge length of a voxel, metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.voxel_size_m
    }

    /// Most points one voxel holds.
    pub fn max_points_per_voxel(&self) -> usize {
        self.max_points_per_voxel
    }

    /// Voxels holding points.
    pub fn voxel_count(&self) -> usize {
        self.index.len()
    }

    /// Points held.
    pub fn point_count(&self) -> usize {
        self.point_count
    }

    /// Whether the map holds no points.
    pub fn is_empty(&self) -> bool {
        self.point_count == 0
    }

    /// Points refused because the map already held `max_voxels` voxels (a count that
    /// grows only on inputs far larger than the configured working size).
    pub fn refused_points(&self) -> u64 {
        self.refused_points
    }

    /// Bytes reserved by the map's buffers (what it keeps allocated, not just what it uses).
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        // hashbrown stores one (key, value) pair and one control byte per bucket.
        self.index.capacity() * (size_of::<(VoxelKey, u32)>() + 1)
            + self.meta.capacity() * size_of::<VoxelMeta>()
            + self.points.capacity() * size_of::<[f32; 3]>()
            + self.free.capacity() * size_of::<u32>()
    }

    /// Forgets every point (keeping the buffers).
    pub fn clear(&mut self) {
        self.index.clear();
        self.meta.clear();
        self.points.clear();
        self.free.clear();
        self.point_count = 0;
    }

    /// Adds points given in the map frame (non-finite ones are skipped).
    pub fn insert_points(&mut self, points_in_map: &[Point]) {
        for p in points_in_map {
            self.insert([f64::from(p.x), f64::from(p.y), f64::from(p.z)]);
        }
    }

    /// Adds sensor-frame points transformed by `map_from_sensor`.
    pub(crate) fn insert_transformed(
        &mut self,
        points: &[[f64; 3]],
        map_from_sensor: &Isometry3<f64>,
    ) {
        let r = map_from_sensor.rotation.to_rotation_matrix();
        let t = map_from_sensor.translation.vector;
        for p in points {
            let q = r * nalgebra::Vector3::from(*p) + t;
            self.insert([q.x, q.y, q.z]);
        }
    }

    /// Adds one map-frame point unless its voxel is full or already has a point closer
    /// than the map resolution. Returns whether it was stored.
    pub(crate) fn insert(&mut self, p: [f64; 3]) -> bool {
        if !p.iter().all(|c| c.is_finite()) {
            return false;
        }
        let key = VoxelKey::of(p, self.inv_voxel_size);
        let pf = [p[0] as f32, p[1] as f32, p[2] as f32];
        let max = self.max_points_per_voxel;
        if let Some(&slot) = self.index.get(&key) {
            let s = slot as usize;
            let count = usize::from(self.meta[s].count);
            if count >= max {
                return false;
            }
            let stored = &self.points[s * max..s * max + count];
            if stored.iter().any(|q| dist2(q, &pf) < self.min_spacing2_m2) {
                return false;
            }
            self.points[s * max + count] = pf;
            self.meta[s].count += 1;
            self.meta[s].shape_valid = false;
            self.point_count += 1;
            return true;
        }
        if self.index.len() >= self.max_voxels {
            self.refused_points += 1;
            return false;
        }
        let slot = match self.free.pop() {
            Some(slot) => slot,
            None => {
                let slot = self.meta.len() as u32;
                self.meta.push(VoxelMeta {
                    count: 0,
                    shape: Shape::Unknown,
                    shape_valid: false,
                });
                self.points.extend(std::iter::repeat_n([0.0f32; 3], max));
                // Keep room to free every slot without the free list allocating later.
                if self.free.capacity() < self.meta.len() {
                    self.free.reserve(self.meta.len() - self.free.len());
                }
                slot
            }
        };
        let s = slot as usize;
        self.meta[s] = VoxelMeta {
            count: 1,
            shape: Shape::Unknown,
            shape_valid: false,
        };
        self.points[s * max] = pf;
        self.index.insert(key, slot);
        self.point_count += 1;
        true
    }

    /// Drops every voxel whose first point lies farther than `max_distance_m` from
    /// `origin_m` (KISS-ICP's eviction), keeping memory bounded on a drive of any length.
    pub fn remove_far_from(&mut self, origin_m: [f64; 3], max_distance_m: f64) {
        let max = self.max_points_per_voxel;
        let limit2 = max_distance_m * max_distance_m;
        let (points, meta, free) = (&self.points, &mut self.meta, &mut self.free);
        let mut removed_points = 0usize;
        self.index.retain(|_, slot| {
            let s = *slot as usize;
            let q = points[s * max];
            let d2 = (f64::from(q[0]) - origin_m[0]).powi(2)
                + (f64::from(q[1]) - origin_m[1]).powi(2)
                + (f64::from(q[2]) - origin_m[2]).powi(2);
            // `!(d2 <= limit2)` also drops voxels when the limit is NaN.
            if d2 <= limit2 {
                true
            } else {
                removed_points += usize::from(meta[s].count);
                meta[s].count = 0;
                free.push(*slot);
                false
            }
        });
        self.point_count -= removed_points;
    }

    /// Writes every map point (map frame) to `out`, replacing its contents.
    pub fn points(&self, out: &mut Vec<Point>) {
        out.clear();
        let max = self.max_points_per_voxel;
        for &slot in self.index.values() {
            let s = slot as usize;
            let count = usize::from(self.meta[s].count);
            for q in &self.points[s * max..s * max + count] {
                out.push(Point::at(q[0], q[1], q[2]));
            }
        }
    }

    /// Distance from `point_in_map` to the nearest map point, if one lies within
    /// `max_distance_m` (searching every voxel that can hold one).
    pub fn distance_to_nearest_m(
        &self,
        point_in_map: [f64; 3],
        max_distance_m: f64,
    ) -> Option<f64> {
        if !(max_distance_m.is_finite() && max_distance_m >= 0.0) {
            return None;
        }
        let ring = (max_distance_m * self.inv_voxel_size)
            .ceil()
            .clamp(1.0, 64.0) as i32;
        self.nearest_in_ring(point_in_map, max_distance_m, ring)
            .map(|n| f64::from(n.dist2).sqrt())
    }

    /// Nearest map point within `max_distance_m` among the 27 voxels around `q`
    /// (KISS-ICP's search); exact within those voxels, pruned by the distance to each
    /// voxel's box so most voxels are never looked up.
    #[inline]
    pub(crate) fn nearest(&self, q: [f64; 3], max_distance_m: f64) -> Option<Neighbor> {
        if !q.iter().all(|c| c.is_finite()) {
            return None;
        }
        let centre = VoxelKey::of(q, self.inv_voxel_size);
        let v = self.voxel_size_m;
        let lo = [0, 1, 2].map(|a| q[a] - f64::from(centre.0[a]) * v);
        let hi = lo.map(|l| v - l);
        let qf = [q[0] as f32, q[1] as f32, q[2] as f32];
        let mut best2 = (max_distance_m * max_distance_m) as f32;
        let mut best: Option<Neighbor> = None;
        for d in &self.offsets {
            let mut bound2 = 0.0;
            for a in 0..3 {
                let gap = match d[a] {
                    -1 => lo[a],
                    1 => hi[a],
                    _ => 0.0,
                };
                bound2 += gap * gap;
            }
            if bound2 as f32 >= best2 {
                continue;
            }
            let Some(&slot) = self.index.get(&centre.offset(*d)) else {
                continue;
            };
            self.closer_in_voxel(slot, &qf, &mut best2, &mut best);
        }
        best
    }

    /// Replaces `best` with the point of voxel `slot` nearest to `qf`, if it is closer
    /// than `best2` (which it then lowers): the inner scan of both nearest searches.
    #[inline]
    fn closer_in_voxel(
        &self,
        slot: u32,
        qf: &[f32; 3],
        best2: &mut f32,
        best: &mut Option<Neighbor>,
    ) {
        let max = self.max_points_per_voxel;
        let s = slot as usize;
        let count = usize::from(self.meta[s].count);
        for p in &self.points[s * max..s * max + count] {
            let d2 = dist2(p, qf);
            if d2 < *best2 {
                *best2 = d2;
                *best = Some(Neighbor {
                    point: *p,
                    dist2: d2,
                    slot,
                });
            }
        }
    }

    /// Like [`Self::nearest`] over the `(2 ring + 1)³` voxels around `q`.
    fn nearest_in_ring(&self, q: [f64; 3], max_distance_m: f64, ring: i32) -> Option<Neighbor> {
        if ring <= 1 {
            return self.nearest(q, max_distance_m);
        }
        if !q.iter().all(|c| c.is_finite()) {
            return None;
        }
        let centre = VoxelKey::of(q, self.inv_voxel_size);
        let v = self.voxel_size_m;
        let lo = [0, 1, 2].map(|a| q[a] - f64::from(centre.0[a]) * v);
        let hi = lo.map(|l| v - l);
        let qf = [q[0] as f32, q[1] as f32, q[2] as f32];
        let mut best2 = (max_distance_m * max_distance_m) as f32;
        let mut best = None;
        let gap = |a: usize, d: i32| -> f64 {
            match d.cmp(&0) {
                std::cmp::Ordering::Less => lo[a] + f64::from(-d - 1) * v,
                std::cmp::Ordering::Greater => hi[a] + f64::from(d - 1) * v,
                std::cmp::Ordering::Equal => 0.0,
            }
        };
        for dx in -ring..=ring {
            let gx = gap(0, dx);
            for dy in -ring..=ring {
                let gy = gap(1, dy);
                for dz in -ring..=ring {
                    let gz = gap(2, dz);
                    if (gx * gx + gy * gy + gz * gz) as f32 >= best2 {
                        continue;
                    }
                    let Some(&slot) = self.index.get(&centre.offset([dx, dy, dz])) else {
                        continue;
                    };
                    self.closer_in_voxel(slot, &qf, &mut best2, &mut best);
                }
            }
        }
        best
    }

    /// The shape of the points in voxel `slot` (PCA over the voxel, computed on first
    /// use after the voxel changed and cached).
    pub(crate) fn shape(&mut self, slot: u32) -> Shape {
        let s = slot as usize;
        let Some(meta) = self.meta.get(s) else {
            return Shape::Unknown;
        };
        if meta.shape_valid {
            return meta.shape;
        }
        let max = self.max_points_per_voxel;
        let count = usize::from(meta.count);
        let mut centroid = [0.0f64; 3];
        for p in &self.points[s * max..s * max + count] {
            for a in 0..3 {
                centroid[a] += f64::from(p[a]) / count.max(1) as f64;
            }
        }
        let key = VoxelKey::of(centroid, self.inv_voxel_size);
        let r2 = (self.voxel_size_m * self.voxel_size_m) as f32;
        let c = centroid.map(|x| x as f32);
        let mut moments = Moments::default();
        for d in &self.offsets {
            let Some(&slot) = self.index.get(&key.offset(*d)) else {
                continue;
            };
            let s = slot as usize;
            let count = usize::from(self.meta[s].count);
            for p in &self.points[s * max..s * max + count] {
                if dist2(p, &c) <= r2 {
                    moments.add([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]);
                }
            }
        }
        let shape = moments.shape();
        self.meta[s].shape = shape;
        self.meta[s].shape_valid = true;
        shape
    }
}

#[inline]
fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let (dx, dy, dz) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    dx * dx + dy * dy + dz * dz
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn caps_points_per_voxel_and_spacing() {
        let mut map = VoxelMap::new(1.0, 20, 1000).unwrap();
        // 30 points 1 cm apart in one voxel: the 0.22 m resolution keeps two.
        for i in 0..30 {
            map.insert([0.5 + 0.01 * f64::from(i), 0.5, 0.5]);
        }
        assert_eq!(map.point_count(), 2);
        let mut rng = 7;
        for _ in 0..500 {
            map.insert([0.0, 1.0, 2.0].map(|o| o + 0.999 * lcg(&mut rng)));
        }
        let mut out = Vec::new();
        map.points(&mut out);
        let in_second = out.iter().filter(|p| p.y >= 1.0).count();
        assert_eq!(in_second, 20);
        assert_eq!(map.voxel_count(), 2);
    }

    #[test]
    fn nearest_matches_brute_force_within_the_neighbourhood() {
        let mut map = VoxelMap::new(1.0, 20, 100_000).unwrap();
        let mut rng = 3;
        let mut all = Vec::new();
        for _ in 0..4000 {
            let p = [0, 1, 2].map(|_| lcg(&mut rng) * 10.0 - 5.0);
            if map.insert(p) {
                all.push(p);
            }
        }
        for _ in 0..500 {
            let q = [0, 1, 2].map(|_| lcg(&mut rng) * 10.0 - 5.0);
            let brute = all
                .iter()
                .map(|p| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            // The nearest point is always within one voxel of a dense cloud here.
            let found = map.nearest(q, 1.0).map(|n| f64::from(n.dist2));
            if brute < 1.0 {
                assert!(
                    (found.unwrap() - brute).abs() < 1e-5,
                    "{found:?} vs {brute}"
                );
            }
            let far = map.distance_to_nearest_m(q, 3.0).unwrap();
            assert!((far - brute.sqrt()).abs() < 1e-4);
        }
        assert_eq!(map.nearest([f64::NAN, 0.0, 0.0], 1.0), None);
    }

    #[test]
    fn eviction_frees_slots_for_reuse_and_memory_stays_flat() {
        let mut map = VoxelMap::new(1.0, 5, 1_000_000).unwrap();
        let mut rng = 11;
        let mut peak = 0;
        let mut after_warmup = 0;
        // Drive 2 km along x in 1 m steps, dropping a shell of points around the
        // position each step, keeping 50 m.
        for step in 0..2000 {
            let x = f64::from(step);
            for _ in 0..300 {
                let (a, r) = (
                    lcg(&mut rng) * std::f64::consts::TAU,
                    5.0 + 40.0 * lcg(&mut rng),
                );
                map.insert([x + r * a.cos(), r * a.sin(), lcg(&mut rng) * 3.0]);
            }
            map.remove_far_from([x, 0.0, 0.0], 50.0);
            if step == 200 {
                after_warmup = map.memory_bytes();
            }
            peak = peak.max(map.memory_bytes());
        }
        assert!(after_warmup > 0);
        // Capacity doubles at most once more after the map filled its 50 m disc.
        assert!(peak <= 2 * after_warmup, "{peak} vs {after_warmup}");
        let mut out = Vec::new();
        map.points(&mut out);
        assert_eq!(out.len(), map.point_count());
        assert!(out.iter().all(|p| (f64::from(p.x) - 1999.0).abs() < 52.0));
        // Every indexed slot holds points of its own voxel.
        let max = map.max_points_per_voxel;
        for (key, &slot) in &map.index {
            let first = map.points[slot as usize * max];
            let p = [first[0], first[1], first[2]].map(f64::from);
            assert_eq!(VoxelKey::of(p, 1.0), *key);
        }
    }

    #[test]
    fn refuses_beyond_max_voxels_and_rejects_bad_parameters() {
        let mut map = VoxelMap::new(1.0, 4, 3).unwrap();
        for i in 0..10 {
            map.insert([f64::from(i) * 2.0, 0.0, 0.0]);
        }
        assert_eq!(map.voxel_count(), 3);
        assert_eq!(map.refused_points(), 7);
        assert!(VoxelMap::new(0.0, 4, 3).is_err());
        assert!(VoxelMap::new(f64::NAN, 4, 3).is_err());
        assert!(VoxelMap::new(1.0, 0, 3).is_err());
        assert!(!map.insert([f64::INFINITY, 0.0, 0.0]));
    }

    #[test]
    fn shape_of_a_wall_voxel_is_planar() {
        let mut map = VoxelMap::new(1.0, 20, 100).unwrap();
        let mut rng = 5;
        for _ in 0..200 {
            map.insert([
                0.2 + 0.001 * lcg(&mut rng),
                lcg(&mut rng) * 0.99,
                lcg(&mut rng) * 0.99,
            ]);
        }
        let n = map.nearest([0.5, 0.5, 0.5], 1.0).unwrap();
        match map.shape(n.slot) {
            Shape::Planar(normal) => assert!(normal[0].abs() > 0.99),
            other => panic!("{other:?}"),
        }
    }
}
