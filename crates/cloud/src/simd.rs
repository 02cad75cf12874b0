//! Runtime-detected SIMD for the hot loops, with no `unsafe` in lidarflow.
//!
//! [`run`] runs a kernel (a [`WithSimd`] whose `with_simd` is `#[inline(always)]`)
//! inside a copy of itself compiled for the widest instruction set this CPU has (AVX2 +
//! FMA, i.e. x86-64-v3, on x86-64; NEON on aarch64; the baseline otherwise), chosen at
//! run time by [`pulp`]: one binary runs on any x86-64 and uses AVX2 where it exists.
//! The kernel's loops, and whatever it inlines, are auto-vectorised for that set. (A
//! closure would not do: it is compiled on its own, for the baseline, and called.) Rust neither
//! contracts `a * b + c` into an FMA nor reorders float sums, so a kernel gives the
//! same bits under [`run`] as without it; each kernel has a test that checks.
//!
//! Why `pulp` and not `std::arch`: the hot loops are plain Rust the compiler vectorises
//! well once it may use 256-bit registers; hand-written intrinsics would need `unsafe`
//! (the workspace denies it) and one copy per instruction set. Measured with the whole
//! workspace built for `-C target-cpu=x86-64-v3` against the baseline, alternated on
//! one CPU (AMD EPYC, AVX2): the filter stage's crops 0.46 -> 0.22 ms per VLP-16 frame,
//! the Velodyne decoder about 10 % faster; the kNN searches (statistical outliers,
//! normals), the Ouster decoder and the ground and cluster stages 0-5 %, within noise
//! (memory- and latency-bound). So [`run`] wraps the loops that gained, not every loop.
//! `LIDARFLOW_SIMD=off` in the environment (or [`force_baseline`]) runs the baseline
//! code instead, for a side-by-side benchmark or to rule SIMD out when debugging.

use std::sync::atomic::{AtomicU8, Ordering};

/// 0: not chosen yet; 1: detected set; 2: baseline forced.
static MODE: AtomicU8 = AtomicU8::new(0);

pub use pulp::{Simd, WithSimd};

/// Runs `kernel` compiled for the best instruction set of this CPU (see the module docs).
#[inline(always)]
pub fn run<K: WithSimd>(kernel: K) -> K::Output {
    arch().dispatch(kernel)
}

/// The instruction set [`run`] uses: `"avx2"`, `"neon"` or `"baseline"`.
pub fn level() -> &'static str {
    match arch() {
        #[cfg(target_arch = "x86_64")]
        pulp::Arch::V3(_) => "avx2",
        #[cfg(target_arch = "aarch64")]
        pulp::Arch::Neon(_) => "neon",
        _ => "baseline",
    }
}

/// Makes [`run`] use the baseline code (`true`) or the detected set again (`false`).
pub fn force_baseline(baseline: bool) {
    MODE.store(if baseline { 2 } else { 1 }, Ordering::Relaxed);
}

#[inline(always)]
fn arch() -> pulp::Arch {
    let mode = match MODE.load(Ordering::Relaxed) {
        0 => {
            let off = std::env::var_os("LIDARFLOW_SIMD").is_some_and(|v| v == "off");
            let mode = if off { 2 } else { 1 };
            MODE.store(mode, Ordering::Relaxed);
            mode
        }
        m => m,
    };
    if mode == 2 {
        pulp::Arch::Scalar
    } else {
        pulp::Arch::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct SumSq<'a>(&'a [f32]);

    impl WithSimd for SumSq<'_> {
        type Output = f32;

        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) -> f32 {
            self.0
                .iter()
                .map(|x| x * x + 0.5)
                .fold(0.0f32, |a, b| a + b)
        }
    }

    #[test]
    fn run_gives_the_baseline_bits_and_baseline_can_be_forced() {
        let v: Vec<f32> = (0..1000).map(|i| i as f32 * 0.37).collect();
        let plain: f32 = v.iter().map(|x| x * x + 0.5).fold(0.0f32, |a, b| a + b);
        assert_eq!(run(SumSq(&v)).to_bits(), plain.to_bits());
        force_baseline(true);
        assert_eq!(level(), "baseline");
        assert_eq!(run(SumSq(&v)).to_bits(), plain.to_bits());
        force_baseline(false);
        #[cfg(target_arch = "aarch64")]
        assert_eq!(level(), "neon");
        #[cfg(target_arch = "x86_64")]
        assert_eq!(
            level(),
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                "avx2"
            } else {
                "baseline"
            }
        );
    }
}
