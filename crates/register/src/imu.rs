//! Gyroscope integration: the sensor's rotation between two times from its angular
//! rates, for the odometry's motion prediction and deskew.
//!
//! The rate between two samples is taken as linear in time, and each piece between
//! consecutive sample (or interval end) times `a < b` contributes `Exp(ω((a + b) / 2) (b - a))`
//! on the right: the product of exponentials `ΔR_ij = ∏ Exp(ω_k Δt_k)` of on-manifold
//! preintegration (Forster, Carlone, Dellaert, Scaramuzza, "On-Manifold Preintegration
//! for Real-Time Visual-Inertial Odometry", IEEE T-RO 33(1), 2017, Sec. V-A), with the
//! midpoint rate of the linear interpolant (second order in Δt). No bias is estimated:
//! the gyro's bias enters the rotation as `b Δt` (0.1 °/s over a 100 ms frame: 0.01°).

use lidarflow_cloud::ImuSample;
use nalgebra::{UnitQuaternion, Vector3};

/// Samples kept: 2.56 s at the Ouster's 100 Hz, covering the two frames (0.2 s at 10 Hz)
/// the odometry asks about with a wide margin for late frames.
pub const IMU_RING_CAPACITY: usize = 256;

/// How far the samples may stop short of an interval's ends, ns: the last rate is held
/// that long. Two periods of a 100 Hz IMU, because a frame is registered when its last
/// point arrives, before the IMU sample after it (up to one period later) has come.
pub const MAX_IMU_EXTRAPOLATION_NS: u64 = 20_000_000;

/// Largest gap between consecutive samples still integrated, ns: five periods at
/// 100 Hz; a longer gap (lost packets) makes the interval "not covered".
pub const MAX_IMU_GAP_NS: u64 = 50_000_000;

/// The last [`IMU_RING_CAPACITY`] gyroscope readings in time order, and the rotation
/// they integrate to over any interval they cover. Fixed capacity: no allocation.
#[derive(Debug, Clone)]
pub struct GyroIntegrator {
    /// Gyroscope read times, ns; `stamps_ns[(head + k) % CAP]` is the k-th oldest.
    stamps_ns: [u64; IMU_RING_CAPACITY],
    /// Angular rates, rad/s, in the frame of the samples.
    rates_radps: [[f64; 3]; IMU_RING_CAPACITY],
    head: usize,
    len: usize,
}

impl Default for GyroIntegrator {
    fn default() -> Self {
        Self {
            stamps_ns: [0; IMU_RING_CAPACITY],
            rates_radps: [[0.0; 3]; IMU_RING_CAPACITY],
            head: 0,
            len: 0,
        }
    }
}

impl GyroIntegrator {
    /// Adds a reading (its `gyro_stamp_ns` and `gyro_radps`); the oldest is dropped when
    /// full. Returns `false`, keeping nothing, for non-finite rates or a stamp not after
    /// the newest (out of order or repeated).
    pub fn push(&mut self, sample: &ImuSample) -> bool {
        let rate = sample.gyro_radps.map(f64::from);
        if !rate.iter().all(|w| w.is_finite()) {
            return false;
        }
        if self.len > 0 && sample.gyro_stamp_ns <= self.stamp(self.len - 1) {
            return false;
        }
        let slot = if self.len < IMU_RING_CAPACITY {
            self.len += 1;
            (self.head + self.len - 1) % IMU_RING_CAPACITY
        } else {
            let slot = self.head;
            self.head = (self.head + 1) % IMU_RING_CAPACITY;
            slot
        };
        self.stamps_ns[slot] = sample.gyro_stamp_ns;
        self.rates_radps[slot] = rate;
        true
    }

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The newest sample's gyroscope time, ns.
    pub fn newest_stamp_ns(&self) -> Option<u64> {
        (self.len > 0).then(|| self.stamp(self.len - 1))
    }

    /// The rotation `R_start_from_end` of the sample frame over `[start_ns, end_ns]`
    /// (vectors in the frame at `end_ns` to the frame at `start_ns`: `R(start)ᵀ R(end)`),
    /// or `None` when the samples do not cover the interval: they start after
    /// `start_ns` or stop before `end_ns` by more than [`MAX_IMU_EXTRAPOLATION_NS`]
    /// (the nearest rate is held over that), two of them inside it are more than
    /// [`MAX_IMU_GAP_NS`] apart, or `end_ns < start_ns`.
    pub fn rotation(&self, start_ns: u64, end_ns: u64) -> Option<UnitQuaternion<f64>> {
        if end_ns < start_ns || self.len == 0 {
            return None;
        }
        let (first, last) = (self.stamp(0), self.stamp(self.len - 1));
        if first > start_ns.saturating_add(MAX_IMU_EXTRAPOLATION_NS)
            || last.saturating_add(MAX_IMU_EXTRAPOLATION_NS) < end_ns
        {
            return None;
        }
        // The first sample at or after `start_ns` (or the last one), by bisection.
        let (mut lo, mut hi) = (0, self.len);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if self.stamp(mid) < start_ns {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let mut rotation = UnitQuaternion::identity();
        let mut t_ns = start_ns;
        let mut k = lo;
        while t_ns < end_ns {
            let next_ns = if k < self.len {
                self.stamp(k).min(end_ns)
            } else {
                end_ns
            };
            if k > 0 && k < self.len && self.stamp(k) - self.stamp(k - 1) > MAX_IMU_GAP_NS {
                return None;
            }
            if next_ns > t_ns {
                let mid_ns = t_ns + (next_ns - t_ns) / 2;
                let w = self.rate_at(mid_ns, k);
                let dt_s = (next_ns - t_ns) as f64 * 1e-9;
                rotation *= UnitQuaternion::from_scaled_axis(w * dt_s);
            }
            t_ns = next_ns;
            k += 1;
        }
        Some(rotation)
    }

    /// The k-th oldest sample's stamp.
    fn stamp(&self, k: usize) -> u64 {
        self.stamps_ns[(self.head + k) % IMU_RING_CAPACITY]
    }

    fn rate(&self, k: usize) -> Vector3<f64> {
        Vector3::from(self.rates_radps[(self.head + k) % IMU_RING_CAPACITY])
    }

    /// The rate at `t_ns`, linear between the samples `next - 1` and `next` that
    /// bracket it (held before the first and after the last).
    fn rate_at(&self, t_ns: u64, next: usize) -> Vector3<f64> {
        if next == 0 {
            return self.rate(0);
        }
        if next >= self.len {
            return self.rate(self.len - 1);
        }
        let (a, b) = (self.stamp(next - 1), self.stamp(next));
        let s = if b > a {
            (t_ns.saturating_sub(a)) as f64 / (b - a) as f64
        } else {
            1.0
        };
        self.rate(next - 1) * (1.0 - s) + self.rate(next) * s
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn sample(stamp_ns: u64, gyro_radps: [f32; 3]) -> ImuSample {
        ImuSample {
            stamp_ns,
            gyro_stamp_ns: stamp_ns,
            gyro_radps,
            ..ImuSample::default()
        }
    }

    #[test]
    fn a_constant_rate_integrates_to_rate_times_time() {
        let mut gyro = GyroIntegrator::default();
        // 0.8 rad/s about a tilted axis, 100 Hz, for 1 s.
        let axis = Vector3::new(0.2, -0.3, 1.0).normalize();
        let w = axis * 0.8;
        for k in 0..=100u64 {
            let r = [w.x as f32, w.y as f32, w.z as f32];
            assert!(gyro.push(&sample(1_000_000_000 + k * 10_000_000, r)));
        }
        // Start and end between samples: 0.3137 s.
        let (a, b) = (1_101_234_567u64, 1_414_934_567u64);
        let r = gyro.rotation(a, b).unwrap();
        let expected = 0.8 * (b - a) as f64 * 1e-9;
        assert!(
            (r.angle() - expected).abs() < 1e-6,
            "{} vs {expected}",
            r.angle()
        );
        let got_axis = r.axis().unwrap().into_inner();
        assert!((got_axis - axis).norm() < 1e-6);
        // The reverse interval is refused; an empty one is the identity.
        assert!(gyro.rotation(b, a).is_none());
        assert!(gyro.rotation(a, a).unwrap().angle() < 1e-12);
    }

    #[test]
    fn a_ramp_in_rate_integrates_exactly_about_one_axis() {
        // ω_z(t) = 2 t rad/s: the angle over [0, 0.5] s is 0.25 rad (midpoint of a
        // linear rate is exact).
        let mut gyro = GyroIntegrator::default();
        for k in 0..=60u64 {
            let t = k as f64 * 0.01;
            gyro.push(&sample(k * 10_000_000, [0.0, 0.0, (2.0 * t) as f32]));
        }
        let r = gyro.rotation(0, 500_000_000).unwrap();
        assert!((r.scaled_axis().z - 0.25).abs() < 1e-6);
    }

    #[test]
    fn uncovered_intervals_gaps_and_bad_samples_are_refused() {
        let mut gyro = GyroIntegrator::default();
        assert!(gyro.rotation(0, 10).is_none());
        for k in 0..10u64 {
            gyro.push(&sample(1_000_000_000 + k * 10_000_000, [0.0, 0.0, 1.0]));
        }
        // Newest at 1.09 s: holding it up to 20 ms is allowed, beyond is not.
        assert!(gyro.rotation(1_000_000_000, 1_110_000_000).is_some());
        assert!(gyro.rotation(1_000_000_000, 1_111_000_000).is_none());
        assert!(gyro.rotation(900_000_000, 1_050_000_000).is_none());
        // Out of order, repeated and non-finite samples are refused.
        assert!(!gyro.push(&sample(1_050_000_000, [0.0; 3])));
        assert!(!gyro.push(&sample(1_090_000_000, [0.0; 3])));
        assert!(!gyro.push(&sample(1_200_000_000, [f32::NAN, 0.0, 0.0])));
        assert_eq!(gyro.len(), 10);
        // A 100 ms hole (lost packets) inside the interval.
        gyro.push(&sample(1_190_000_000, [0.0, 0.0, 1.0]));
        assert!(gyro.rotation(1_050_000_000, 1_190_000_000).is_none());
        // The ring keeps the newest IMU_RING_CAPACITY.
        gyro.clear();
        for k in 0..(IMU_RING_CAPACITY as u64 + 10) {
            gyro.push(&sample(k * 10_000_000, [0.0, 0.0, 1.0]));
        }
        assert_eq!(gyro.len(), IMU_RING_CAPACITY);
        assert!(gyro.rotation(0, 50_000_000).is_none());
        let newest = gyro.newest_stamp_ns().unwrap();
        let r = gyro.rotation(newest - 1_000_000_000, newest).unwrap();
        assert!((r.angle() - 1.0).abs() < 1e-6);
    }
}
