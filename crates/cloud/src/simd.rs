//! Runtime-detected SIMD for the hot loops, with no `unsafe` in lidarflow.
//!
//! [`run`] runs a kernel (a [`WithSimd`] whose `with_simd` is `#[inline(always)]`)
//! inside a copy of itself compiled for the widest instruction set this CPU has (AVX2 +
//! FMA, i.e. x86-64-v3, on x86-64; NEON on aarch64; the baseline otherwise), chosen at
//! run time by [`pulp`]: one binary runs on any x86-64 and uses AVX2 where it exists.
//! The kernel's loops, and whatever it inlines, are auto-vectorised for that set. (A
//! closure would not do: it is compiled on its own, for the baseline, and called.)
//! Rust neither contracts `a * b + c` into an FMA nor reorders float sums, so a kernel
//! gives the same bits under [`run`] as without it; each kernel has a test that checks.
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

/// The instruction set [`run`] uses: `"avx2"`, `"neon"`, `"baseline"` (or `"avx512"`
/// should a dependency turn on pulp's `x86-v4`).
pub fn level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    return match arch() {
        pulp::Arch::Scalar => "baseline",
        pulp::Arch::V3(_) => "avx2",
        _ => "avx512",
    };
    #[cfg(target_arch = "aarch64")]
    return match arch() {
        pulp::Arch::Neon(_) => "neon",
        _ => "baseline",
    };
    #[allow(unreachable_code)]
    "baseline"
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

    /// `a * x + b` per element: a loop the compiler vectorises, and would turn into
    /// FMAs (other bits) if it contracted floating-point arithmetic.
    struct MulAdd<'a>(&'a mut [f32]);

    impl WithSimd for MulAdd<'_> {
        type Output = ();

        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) {
            for x in self.0.iter_mut() {
                *x = *x * 1.000_1 + 0.3;
            }
        }
    }

    fn input() -> Vec<f32> {
        (0..1000).map(|i| (i as f32 * 0.37).sin() * 1e3).collect()
    }

    fn mul_add_bits(baseline: bool) -> Vec<u32> {
        let mut v = input();
        force_baseline(baseline);
        run(MulAdd(&mut v));
        force_baseline(false);
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn run_gives_the_baseline_bits_and_baseline_can_be_forced() {
        let plain: Vec<u32> = input()
            .iter()
            .map(|x| (x * 1.000_1 + 0.3).to_bits())
            .collect();
        assert_eq!(mul_add_bits(false), plain);
        assert_eq!(mul_add_bits(true), plain);
        force_baseline(true);
        assert_eq!(level(), "baseline");
        force_baseline(false);
        // What pulp detects (V3 needs AVX2, FMA, BMI1/2, LZCNT and more, not AVX2 alone).
        let detected = match pulp::Arch::new() {
            pulp::Arch::Scalar => "baseline",
            _ if cfg!(target_arch = "aarch64") => "neon",
            _ => "avx2",
        };
        assert_eq!(level(), detected);
        println!("SIMD here: {}", level());
    }
}
