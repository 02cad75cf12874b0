//! Ring neighbours: consecutive returns of one scan ring that lie on one surface
//! ([`crate::RingNeighbourParams`]), the pairs ring bridging joins besides its
//! distance relation.
//!
//! A surface seen at a grazing angle (the side of a car parked along the street, a
//! facade) is sampled along each ring at `r · step / sin(incidence)`: 0.4-0.7 m apart
//! at 20-30 m from a VLP-16, beyond any tolerance that keeps pedestrians apart, so the
//! grazing side falls into pieces of one or two points and the car's cluster keeps
//! only its near face. Two returns that are consecutive in their ring (no return of
//! that ring between them in firing order, and at most `max_step_rad` apart in
//! azimuth: none missing) are on one surface when the segment between them is not
//! nearly along the line of sight. That is the angle criterion of range-image
//! segmentation (Bogoslavskyi and Stachniss, "Fast Range Image-Based Segmentation of
//! Sparse 3D Laser Scans for Online Operation", IROS 2016: β, the angle at the
//! nearer return between its beam and the segment to the farther one). A
//! pedestrian's edge return followed by the wall behind them makes a small β and stays
//! apart. The criterion is made exact in f32 without trigonometry: with p, q the two
//! horizontal positions, `|p × q| = r_p r_q sin ψ` and `p · q = r_p r_q cos ψ`, so
//! `tan β = |p × q| / (r_far² − p · q)`.

use lidarflow_cloud::Point;

use crate::RingNeighbourParams;

/// Rings a frame's points are told apart by: 256 rings × 2 returns × 8 sensors.
const KEYS: usize = 256 * 2 * 8;

/// No candidate is the latest return of the ring (none yet, or a return that is not
/// a candidate ended the run).
const NONE: u32 = u32::MAX;

/// Per ring, its latest candidate; the pairs found so far (candidate indices).
#[derive(Debug, Default, Clone)]
pub(crate) struct RingNeighbours {
    last: Vec<u32>,
    relation: Relation,
    /// Pairs of candidate indices (input order) that are ring neighbours.
    pub(crate) pairs: Vec<(u32, u32)>,
}

/// The ring a point belongs to: its ring, return (first / others) and sensor (mod 8).
#[inline]
fn key(p: &Point) -> usize {
    usize::from(p.ring)
        | (usize::from(p.return_index.min(1)) << 8)
        | (usize::from(p.sensor & 7) << 9)
}

impl RingNeighbours {
    /// Starts a frame; `vertical` is ring bridging's (t, slope), see [`Relation`].
    pub(crate) fn reset(&mut self, params: &RingNeighbourParams, vertical: (f32, f32)) {
        self.last.clear();
        self.last.resize(KEYS, NONE);
        self.pairs.clear();
        self.relation = Relation::new(params, vertical);
    }

    /// A return that is not a candidate (ground, non-finite): it stands between the
    /// candidates before and after it in its ring.
    #[inline]
    pub(crate) fn interrupt(&mut self, p: &Point) {
        self.last[key(p)] = NONE;
    }

    /// Candidate `k` (its coordinates `xyz[k]`, the next in input order): pairs it with
    /// the latest candidate of its ring when they are neighbours.
    #[inline]
    pub(crate) fn visit(&mut self, p: &Point, k: u32, xyz: &[[f32; 3]]) {
        let slot = &mut self.last[key(p)];
        let prev = std::mem::replace(slot, k);
        if prev != NONE && self.relation.holds(xyz[prev as usize], [p.x, p.y, p.z]) {
            self.pairs.push((prev, k));
        }
    }
}

/// Whether two consecutive returns of one ring lie on one surface: at most
/// `max_step_rad` apart in azimuth, at most `max_gap_m` apart horizontally, the
/// segment between them at least `min_incidence_rad` off the line of sight (β), and
/// within ring bridging's vertical tolerance `max(t, slope × min range)`, so a "ring"
/// that is not one (points without ring numbers) is not bridged across heights. The
/// parameters' sine and tangent are taken once per frame.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct Relation {
    sin_step: f32,
    tan_incidence: f32,
    gap_sq: f32,
    t: f32,
    slope: f32,
}

impl Relation {
    pub(crate) fn new(params: &RingNeighbourParams, (t, slope): (f32, f32)) -> Self {
        Self {
            sin_step: params.max_step_rad.sin(),
            tan_incidence: params.min_incidence_rad.tan(),
            gap_sq: params.max_gap_m * params.max_gap_m,
            t,
            slope,
        }
    }

    /// Whether `q` and `p` (consecutive returns of one ring) are neighbours.
    #[inline]
    pub(crate) fn holds(&self, q: [f32; 3], p: [f32; 3]) -> bool {
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        let gap_sq = dx * dx + dy * dy;
        let (rp_sq, rq_sq) = (p[0] * p[0] + p[1] * p[1], q[0] * q[0] + q[1] * q[1]);
        // r_p r_q sin ψ and r_p r_q cos ψ.
        let cross = (p[0] * q[1] - p[1] * q[0]).abs();
        let dot = p[0] * q[0] + p[1] * q[1];
        let step_ok = (cross <= self.sin_step * (rp_sq * rq_sq).sqrt()) & (dot > 0.0);
        // tan β = cross / (r_far² − dot); β >= min  <=>  cross >= tan(min) (r_far² − dot).
        let incidence_ok = cross >= self.tan_incidence * (rp_sq.max(rq_sq) - dot);
        let vertical_ok = (p[2] - q[2]).abs() < self.t.max(self.slope * rp_sq.min(rq_sq).sqrt());
        step_ok & incidence_ok & vertical_ok & (gap_sq < self.gap_sq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const VLP16: RingNeighbourParams = RingNeighbourParams {
        max_step_rad: 0.3 * std::f32::consts::PI / 180.0,
        min_incidence_rad: 8.0 * std::f32::consts::PI / 180.0,
        max_gap_m: 1.0,
    };
    const VERTICAL: (f32, f32) = (0.34, 0.05);

    fn neighbours(q: [f32; 3], p: [f32; 3], params: &RingNeighbourParams, v: (f32, f32)) -> bool {
        Relation::new(params, v).holds(q, p)
    }

    /// A return at horizontal range `r` and azimuth `az_deg`, height z.
    fn at(r: f32, az_deg: f32, z: f32) -> [f32; 3] {
        let a = az_deg.to_radians();
        [r * a.cos(), r * a.sin(), z]
    }

    /// The horizontal angle β at the nearer of two returns, from atan2 (the
    /// definition, not the cross-product form the code uses).
    fn beta_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
        let (near, far) = if a[0].hypot(a[1]) <= b[0].hypot(b[1]) {
            (a, b)
        } else {
            (b, a)
        };
        let beam = (-near[0], -near[1]); // from the return back to the sensor
        let seg = (far[0] - near[0], far[1] - near[1]);
        let cos = (beam.0 * seg.0 + beam.1 * seg.1) / (beam.0.hypot(beam.1) * seg.0.hypot(seg.1));
        180.0 - cos.acos().to_degrees()
    }

    /// Two consecutive returns, 0.2° apart, on a wall along x at `y`, the first at `x`.
    fn wall_pair(x: f32, y: f32) -> ([f32; 3], [f32; 3]) {
        let az = y.atan2(x) - 0.2f32.to_radians();
        ([x, y, -1.0], [y / az.tan(), y, -1.0])
    }

    #[test]
    fn a_grazing_car_side_is_one_surface_a_person_before_a_wall_is_not() {
        // A car's side along the street, 5.2 m aside, seen 24.5 m ahead: 12° off the
        // beams, its returns 0.43 m apart (beyond the 0.34 m tolerance).
        let (a, b) = wall_pair(24.5, 5.2);
        assert!((beta_deg(a, b) - 12.0).abs() < 0.2, "{}", beta_deg(a, b));
        assert!((a[0] - b[0]).abs() > 0.4);
        assert!(neighbours(a, b, &VLP16, VERTICAL));
        assert!(neighbours(b, a, &VLP16, VERTICAL), "symmetric");
        // 3.2 m aside at 25 m: 7.3° off the beams, below the 8° least incidence.
        let (a, b) = wall_pair(25.0, 3.2);
        assert!(
            beta_deg(a, b) < 8.0 && beta_deg(a, b) > 7.0,
            "{}",
            beta_deg(a, b)
        );
        assert!(!neighbours(a, b, &VLP16, VERTICAL));
        // A person's edge at 11.9 m, then the wall 0.47 m behind, one step on: β 5°.
        let (edge, behind) = (at(11.88, 123.78, -1.0), at(12.35, 123.58, -1.05));
        assert!(beta_deg(edge, behind) < 6.0, "{}", beta_deg(edge, behind));
        assert!(!neighbours(edge, behind, &VLP16, VERTICAL));
    }

    #[test]
    fn a_missing_return_a_long_gap_or_another_height_ends_a_surface() {
        let (a, b) = (at(20.0, 10.0, -1.0), at(20.1, 10.2, -1.0));
        assert!(neighbours(a, b, &VLP16, VERTICAL));
        // 0.4°: a return is missing between them.
        assert!(!neighbours(a, at(20.1, 10.4, -1.0), &VLP16, VERTICAL));
        // At 40 m, 1.15 m deeper one step on: β 8.7°, but more than 1 m apart.
        let (far, next) = (at(40.0, 10.0, -1.0), at(41.15, 10.25, -1.0));
        assert!(beta_deg(far, next) > 8.0, "{}", beta_deg(far, next));
        assert!(!neighbours(far, next, &VLP16, VERTICAL));
        let wider = RingNeighbourParams {
            max_gap_m: 2.0,
            ..VLP16
        };
        assert!(neighbours(far, next, &wider, VERTICAL));
        // The same azimuth step at another height beyond the vertical tolerance:
        // max(0.34, 0.05 × 20) = 1.0 m.
        assert!(neighbours(a, at(20.1, 10.2, -0.1), &VLP16, VERTICAL));
        assert!(!neighbours(a, at(20.1, 10.2, 0.1), &VLP16, VERTICAL));
        // Opposite bearings (cos ψ < 0) are never neighbours.
        assert!(!neighbours(
            [1.0, 0.0, 0.0],
            [-1.0, 0.0, 0.0],
            &VLP16,
            VERTICAL
        ));
    }

    #[test]
    fn rings_returns_and_sensors_are_runs_of_their_own_and_other_returns_interrupt() {
        let params = RingNeighbourParams {
            max_step_rad: 0.5f32.to_radians(),
            ..VLP16
        };
        // A flat wall across the beams at x = 10: every consecutive pair is near.
        let point = |y: f32, ring: u8, ret: u8, sensor: u8| {
            let mut p = Point::at(10.0, y, 0.0);
            (p.ring, p.return_index, p.sensor) = (ring, ret, sensor);
            p
        };
        let input = [
            point(0.00, 0, 0, 0),
            point(0.03, 1, 0, 0),
            point(0.03, 0, 1, 0),
            point(0.03, 0, 0, 1),
            point(0.03, 0, 0, 0), // pairs with the first
            point(0.06, 1, 0, 0), // pairs with the second
            point(0.06, 0, 0, 0), // interrupted below: no pair
            point(0.09, 0, 0, 0),
        ];
        let xyz: Vec<[f32; 3]> = input.iter().map(|p| [p.x, p.y, p.z]).collect();
        let mut ring = RingNeighbours::default();
        ring.reset(&params, VERTICAL);
        for (k, p) in input.iter().enumerate() {
            if k == 6 {
                ring.interrupt(p);
            } else {
                ring.visit(p, k as u32, &xyz);
            }
        }
        assert_eq!(ring.pairs, [(0, 4), (1, 5)]);
    }
}
