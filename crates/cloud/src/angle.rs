//! A fast `atan2` for binning points by bearing: the octant reduction the ground and
//! cluster stages share, each with its own polynomial of atan on [0, 1] (their
//! accuracy is part of their results, so each keeps its own).

use std::f32::consts::{FRAC_PI_2, PI};

/// atan2(y, x) in [−π, π] for finite x, y, from `atan_unit`, an approximation of atan
/// on [0, 1]: one division and the octant, none of `atan2`'s special-value branches and
/// range reduction; 0 at the origin.
#[inline(always)]
pub fn atan2_by(y: f32, x: f32, atan_unit: impl Fn(f32) -> f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (lo, hi) = (ax.min(ay), ax.max(ay));
    if hi == 0.0 {
        return 0.0;
    }
    let mut r = atan_unit(lo / hi);
    if ay > ax {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_octants_give_atan2_with_an_exact_unit_atan() {
        for i in 0..3600 {
            let t = i as f32 * 0.1f32.to_radians() - PI + 0.0003;
            let (y, x) = (3.0 * t.sin(), 3.0 * t.cos());
            let got = atan2_by(y, x, f32::atan);
            assert!((got - y.atan2(x)).abs() < 1e-6, "{t}: {got}");
        }
        assert_eq!(atan2_by(0.0, 0.0, f32::atan), 0.0);
        assert_eq!(atan2_by(0.0, -1.0, f32::atan), PI);
        assert_eq!(atan2_by(-1.0, 0.0, f32::atan), -FRAC_PI_2);
    }
}
