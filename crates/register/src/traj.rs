//! Trajectory evaluation against ground truth: absolute trajectory error (ATE, after a
//! rigid alignment) and KITTI-style relative pose error over fixed path lengths, and the
//! TUM and KITTI trajectory text formats (for `lidarflow eval-traj`).
//!
//! Trajectories are `(stamp_ns, pose)` pairs, `pose` = `world_from_sensor`. Estimates
//! are paired with the ground truth interpolated at their stamps (linear in position,
//! spherical in rotation), so a 10 Hz estimate can be compared with a 750 Hz truth.

use std::io;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::global::kabsch;
use crate::se3::Pose;

/// Absolute trajectory error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ate {
    /// RMS position error after alignment, metres.
    pub rmse_m: f64,
    /// Mean position error, metres.
    pub mean_m: f64,
    /// Largest position error, metres.
    pub max_m: f64,
    /// Estimated poses paired with the truth.
    pub pairs: usize,
}

/// Relative pose error over segments of one path length (the KITTI odometry metric).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rpe {
    /// Mean translation error as a percentage of the segment length.
    pub translation_percent: f64,
    /// Mean rotation error, degrees per metre.
    pub rotation_deg_per_m: f64,
    /// Segments averaged.
    pub segments: usize,
    /// The segment length, metres.
    pub segment_m: f64,
}

/// Why an evaluation or a parse failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajError {
    /// A line of a trajectory file is malformed.
    #[error("line {line}: {reason}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// Too few estimated poses fall within the ground truth's time span.
    #[error("only {found} estimated poses overlap the ground truth in time (need {needed})")]
    TooFewPairs {
        /// Pairs found.
        found: usize,
        /// Pairs needed.
        needed: usize,
    },
    /// The segment length is not a positive finite number.
    #[error("segment length {0} m is not positive")]
    InvalidSegment(f64),
    /// The truth path is shorter than one segment.
    #[error("the ground-truth path ({path_m:.1} m) is shorter than one {segment_m} m segment")]
    PathTooShort {
        /// Length of the truth path, metres.
        path_m: f64,
        /// Segment asked for, metres.
        segment_m: f64,
    },
}

/// Pairs each estimate with the truth interpolated at its stamp; estimates outside the
/// truth's time span are skipped. Both inputs may be in any order.
pub fn associate(est: &[(u64, Pose)], truth: &[(u64, Pose)]) -> Vec<(u64, Pose, Pose)> {
    let mut truth: Vec<(u64, Pose)> = truth.to_vec();
    truth.sort_by_key(|(t, _)| *t);
    let mut est: Vec<(u64, Pose)> = est.to_vec();
    est.sort_by_key(|(t, _)| *t);
    let mut out = Vec::with_capacity(est.len());
    for (t, e) in est {
        let i = truth.partition_point(|(tt, _)| *tt < t);
        let g = match truth.get(i) {
            Some((ti, pi)) if *ti == t => *pi,
            Some((t1, p1)) if i > 0 => {
                let (t0, p0) = truth[i - 1];
                let s = (t - t0) as f64 / (*t1 - t0) as f64;
                interpolate(&p0, p1, s)
            }
            _ => continue,
        };
        out.push((t, e, g));
    }
    out
}

fn interpolate(a: &Pose, b: &Pose, s: f64) -> Pose {
    let (ia, ib) = (a.to_isometry(), b.to_isometry());
    let t = ia.translation.vector.lerp(&ib.translation.vector, s);
    let r = ia.rotation.slerp(&ib.rotation, s);
    Pose::from_isometry(&Isometry3::from_parts(Translation3::from(t), r))
}

/// ATE: RMS distance between estimated and true positions after the rigid motion that
/// best aligns them (Umeyama 1991 without scale, as `evo_ape -a`), so the arbitrary map
/// frame of an odometry does not count as error.
pub fn ate_rmse(est: &[(u64, Pose)], truth: &[(u64, Pose)]) -> Result<Ate, TrajError> {
    let pairs = associate(est, truth);
    if pairs.len() < 3 {
        return Err(TrajError::TooFewPairs {
            found: pairs.len(),
            needed: 3,
        });
    }
    let pos = |p: &Pose| Vector3::from(p.translation_m);
    let align = kabsch(pairs.iter().map(|(_, e, g)| (pos(e), pos(g))));
    // Collinear trajectories leave the rotation about the line free; the first pose's
    // alignment is then the honest choice.
    let align = align.unwrap_or_else(|| {
        let (_, e, g) = pairs[0];
        g.to_isometry() * e.to_isometry().inverse()
    });
    let (mut sum2, mut sum, mut max) = (0.0, 0.0, 0.0f64);
    for (_, e, g) in &pairs {
        let d = (align * nalgebra::Point3::from(pos(e)) - nalgebra::Point3::from(pos(g))).norm();
        sum2 += d * d;
        sum += d;
        max = max.max(d);
    }
    let n = pairs.len() as f64;
    Ok(Ate {
        rmse_m: (sum2 / n).sqrt(),
        mean_m: sum / n,
        max_m: max,
        pairs: pairs.len(),
    })
}

/// RPE over `segment_m` of travelled path (KITTI's metric): for every estimated pose,
/// the first later pose at least `segment_m` further along the true path; the error of
/// the estimated relative motion against the true one, in percent of the segment's true
/// length and in degrees per metre, averaged over all such segments.
pub fn rpe_percent(
    est: &[(u64, Pose)],
    truth: &[(u64, Pose)],
    segment_m: f64,
) -> Result<Rpe, TrajError> {
    if !(segment_m.is_finite() && segment_m > 0.0) {
        return Err(TrajError::InvalidSegment(segment_m));
    }
    let pairs = associate(est, truth);
    if pairs.len() < 2 {
        return Err(TrajError::TooFewPairs {
            found: pairs.len(),
            needed: 2,
        });
    }
    let mut path = Vec::with_capacity(pairs.len());
    let mut total = 0.0;
    for (k, (_, _, g)) in pairs.iter().enumerate() {
        if k > 0 {
            let prev = Vector3::from(pairs[k - 1].2.translation_m);
            total += (Vector3::from(g.translation_m) - prev).norm();
        }
        path.push(total);
    }
    let (mut t_sum, mut r_sum, mut segments) = (0.0, 0.0, 0usize);
    let mut j = 0;
    for i in 0..pairs.len() {
        j = j.max(i + 1);
        while j < pairs.len() && path[j] - path[i] < segment_m {
            j += 1;
        }
        if j >= pairs.len() {
            break;
        }
        let (ei, gi) = (pairs[i].1.to_isometry(), pairs[i].2.to_isometry());
        let (ej, gj) = (pairs[j].1.to_isometry(), pairs[j].2.to_isometry());
        let error = (gi.inverse() * gj).inverse() * (ei.inverse() * ej);
        // Divided by the segment's true length, which overshoots `segment_m` by up to
        // one pose step (KITTI divides by the nominal length).
        let length = path[j] - path[i];
        t_sum += error.translation.vector.norm() / length;
        r_sum += error.rotation.angle() / length;
        segments += 1;
    }
    if segments == 0 {
        return Err(TrajError::PathTooShort {
            path_m: total,
            segment_m,
        });
    }
    Ok(Rpe {
        translation_percent: 100.0 * t_sum / segments as f64,
        rotation_deg_per_m: (r_sum / segments as f64).to_degrees(),
        segments,
        segment_m,
    })
}

/// Parses a TUM trajectory: lines `t x y z qx qy qz qw`, `t` in seconds (read to the
/// nanosecond without floating-point rounding), `#` comments and blank lines skipped.
pub fn parse_tum(text: &str) -> Result<Vec<(u64, Pose)>, TrajError> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fail = |reason: String| TrajError::Parse {
            line: k + 1,
            reason,
        };
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 8 {
            return Err(fail(format!(
                "expected 8 fields (t x y z qx qy qz qw), found {}",
                fields.len()
            )));
        }
        let t = parse_seconds_ns(fields[0])
            .ok_or_else(|| fail(format!("bad timestamp {:?}", fields[0])))?;
        let mut v = [0.0f64; 7];
        for (slot, f) in v.iter_mut().zip(&fields[1..]) {
            *slot = f
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| fail(format!("bad number {f:?}")))?;
        }
        let q = [v[3], v[4], v[5], v[6]];
        let norm = q.iter().map(|c| c * c).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(fail("zero quaternion".to_string()));
        }
        let pose = Pose {
            translation_m: [v[0], v[1], v[2]],
            rotation_xyzw: q,
        };
        out.push((t, Pose::from_isometry(&pose.to_isometry())));
    }
    Ok(out)
}

/// `"1700000000.123456789"` as ns; up to nine decimals are exact, more are truncated;
/// exponent notation goes through f64.
fn parse_seconds_ns(s: &str) -> Option<u64> {
    if s.contains(['e', 'E']) {
        let x: f64 = s.parse().ok()?;
        return (0.0..1.8e10).contains(&x).then(|| (x * 1e9).round() as u64);
    }
    let (int, frac) = s.split_once('.').unwrap_or((s, ""));
    if int.is_empty() && frac.is_empty() {
        return None;
    }
    let int: u64 = if int.is_empty() { 0 } else { int.parse().ok()? };
    if !frac.chars().all(|c| c.is_ascii_digit()) {
        return None;
    }
    let mut digits: String = frac.chars().take(9).collect();
    while digits.len() < 9 {
        digits.push('0');
    }
    let nanos: u64 = digits.parse().ok()?;
    int.checked_mul(1_000_000_000)?.checked_add(nanos)
}

/// Writes a TUM trajectory (seconds with nine decimals, positions and quaternions with
/// nine).
pub fn write_tum(out: &mut impl io::Write, poses: &[(u64, Pose)]) -> io::Result<()> {
    // Formatted straight into `out`: a mapper writes a line per frame without allocating.
    for (t, p) in poses {
        let [x, y, z] = p.translation_m;
        let [qx, qy, qz, qw] = p.rotation_xyzw;
        writeln!(
            out,
            "{}.{:09} {x:.9} {y:.9} {z:.9} {qx:.9} {qy:.9} {qz:.9} {qw:.9}",
            t / 1_000_000_000,
            t % 1_000_000_000
        )?;
    }
    Ok(())
}

/// Parses a KITTI trajectory: one pose per line, the 12 entries of the 3×4 matrix
/// `[R | t]` row by row. Rotations are re-orthonormalised (files carry 6-9 digits).
pub fn parse_kitti(text: &str) -> Result<Vec<Pose>, TrajError> {
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fail = |reason: String| TrajError::Parse {
            line: k + 1,
            reason,
        };
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|f| f.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| fail("bad number".to_string()))?;
        if v.len() != 12 {
            return Err(fail(format!("expected 12 numbers, found {}", v.len())));
        }
        let m = Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
        if m.determinant() <= 0.0 {
            return Err(fail("rotation block is not a rotation".to_string()));
        }
        let r = Rotation3::from_matrix_eps(&m, 1e-12, 100, Rotation3::identity());
        let iso = Isometry3::from_parts(
            Translation3::new(v[3], v[7], v[11]),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        out.push(Pose::from_isometry(&iso));
    }
    Ok(out)
}

/// Writes a KITTI trajectory (12 numbers per line, nine decimals).
pub fn write_kitti(out: &mut impl io::Write, poses: &[Pose]) -> io::Result<()> {
    for p in poses {
        let iso = p.to_isometry();
        let r = iso.rotation.to_rotation_matrix();
        let t = iso.translation.vector;
        for row in 0..3 {
            for col in 0..3 {
                write!(out, "{:.9} ", r[(row, col)])?;
            }
            write!(out, "{:.9}{}", t[row], if row == 2 { '\n' } else { ' ' })?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn circle(n: usize, noise: f64) -> Vec<(u64, Pose)> {
        (0..n)
            .map(|i| {
                let a = i as f64 * 0.05;
                let wobble = noise * ((i * 7919) % 13) as f64 / 13.0;
                let pose = Pose::from_translation_rotation_vector(
                    [20.0 * a.cos() + wobble, 20.0 * a.sin(), 0.1 * a],
                    [0.0, 0.0, a + std::f64::consts::FRAC_PI_2],
                );
                (1_000_000_000 + i as u64 * 100_000_000, pose)
            })
            .collect()
    }

    #[test]
    fn perfect_estimate_in_another_frame_has_zero_error() {
        let truth = circle(100, 0.0);
        let offset = Pose::from_translation_rotation_vector([5.0, -3.0, 1.0], [0.0, 0.0, 1.0]);
        let est: Vec<_> = truth.iter().map(|(t, p)| (*t, offset.compose(p))).collect();
        let ate = ate_rmse(&est, &truth).unwrap();
        assert!(ate.rmse_m < 1e-9, "{ate:?}");
        assert_eq!(ate.pairs, 100);
        let rpe = rpe_percent(&est, &truth, 10.0).unwrap();
        assert!(
            rpe.translation_percent < 1e-9 && rpe.rotation_deg_per_m < 1e-7,
            "{rpe:?}"
        );
        assert!(rpe.segments > 50);
    }

    #[test]
    fn scale_drift_shows_as_percent() {
        // An estimate that overestimates every motion by 2 % has 2 % RPE.
        let truth = circle(200, 0.0);
        let est: Vec<_> = truth
            .iter()
            .map(|(t, p)| {
                let mut q = *p;
                q.translation_m = p.translation_m.map(|c| c * 1.02);
                (*t, q)
            })
            .collect();
        let rpe = rpe_percent(&est, &truth, 10.0).unwrap();
        assert!((rpe.translation_percent - 2.0).abs() < 0.05, "{rpe:?}");
        assert!(ate_rmse(&est, &truth).unwrap().rmse_m > 0.1);
        assert!(matches!(
            rpe_percent(&est, &truth, 1e6),
            Err(TrajError::PathTooShort { .. })
        ));
        assert!(rpe_percent(&est, &truth, f64::NAN).is_err());
    }

    #[test]
    fn truth_is_interpolated_at_estimate_stamps() {
        let truth = vec![
            (
                1000,
                Pose::from_translation_rotation_vector([0.0, 0.0, 0.0], [0.0; 3]),
            ),
            (
                3000,
                Pose::from_translation_rotation_vector([2.0, 0.0, 0.0], [0.0, 0.0, 0.2]),
            ),
        ];
        let pairs = associate(&[(2000, Pose::IDENTITY), (5000, Pose::IDENTITY)], &truth);
        assert_eq!(pairs.len(), 1);
        let g = pairs[0].2;
        assert!((g.translation_m[0] - 1.0).abs() < 1e-12);
        assert!((g.rotation_angle_rad() - 0.1).abs() < 1e-12);
    }

    #[test]
    fn tum_and_kitti_round_trip() {
        let poses = circle(5, 0.3);
        let mut text = Vec::new();
        write_tum(&mut text, &poses).unwrap();
        let text = String::from_utf8(text).unwrap();
        let back = parse_tum(&format!("# header\n\n{text}")).unwrap();
        assert_eq!(back.len(), 5);
        for ((t0, p0), (t1, p1)) in poses.iter().zip(&back) {
            assert_eq!(t0, t1);
            assert!(p0.inverse().compose(p1).translation_norm_m() < 1e-8);
        }
        assert_eq!(parse_seconds_ns("12.5"), Some(12_500_000_000));
        assert_eq!(parse_seconds_ns("0.0000000019"), Some(1));
        assert_eq!(parse_seconds_ns("1e-9"), Some(1));
        assert_eq!(parse_seconds_ns("x"), None);
        assert!(matches!(
            parse_tum("1 2 3"),
            Err(TrajError::Parse { line: 1, .. })
        ));
        assert!(parse_tum("1 0 0 0 0 0 0 0").is_err());
        assert!(parse_tum("1 0 0 nan 0 0 0 1").is_err());

        let mut kitti = Vec::new();
        let only: Vec<Pose> = poses.iter().map(|(_, p)| *p).collect();
        write_kitti(&mut kitti, &only).unwrap();
        let back = parse_kitti(&String::from_utf8(kitti).unwrap()).unwrap();
        for (a, b) in only.iter().zip(&back) {
            assert!(a.inverse().compose(b).translation_norm_m() < 1e-8);
            assert!(a.inverse().compose(b).rotation_angle_rad() < 1e-8);
        }
        assert!(parse_kitti("1 0 0 0 0 1 0 0 0 0 1").is_err());
        assert!(parse_kitti("-1 0 0 0 0 1 0 0 0 0 1 0").is_err());
    }
}
