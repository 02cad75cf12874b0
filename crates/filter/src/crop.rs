//! Keep-or-drop filters that look at one point at a time.

use lidarflow_cloud::{simd, Point};

/// Most consecutive point tests [`retain_chain`] runs in one pass (a graph rarely
/// lists more than three crops in a row; a longer run is split into passes).
pub(crate) const MAX_CHAIN: usize = 8;

/// A keep-or-drop test of one point: the crops and `RemoveInvalid`, with the
/// predicates of the crate docs.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Test {
    /// Finite and not at the origin.
    Valid,
    /// Finite and `min <= range <= max`.
    Range { min_m: f32, max_m: f32 },
    /// Inside (or outside) the box; `bounded` when every bound is finite.
    Box {
        min_m: [f32; 3],
        max_m: [f32; 3],
        keep_inside: bool,
        bounded: bool,
    },
    /// Finite and `min <= z <= max`.
    Height { min_z_m: f32, max_z_m: f32 },
}

/// Bit j set when `keep(block[j])`.
#[inline(always)]
fn block_mask(block: &[Point], keep: impl Fn(&Point) -> bool) -> u64 {
    let mut mask = 0u64;
    for (j, p) in block.iter().enumerate() {
        mask |= u64::from(keep(p)) << j;
    }
    mask
}

impl Test {
    /// The test's bits over a block of at most 64 points.
    ///
    /// The predicates combine their comparisons with `&`, not `&&`: no branches, so
    /// the loop runs at the same speed whatever the data.
    #[inline(always)]
    fn mask(&self, block: &[Point]) -> u64 {
        match *self {
            Test::Valid => block_mask(block, |p| finite(p) & !at_origin(p)),
            Test::Range { min_m, max_m } => block_mask(block, |p| {
                let range = p.range_m();
                finite(p) & (range >= min_m) & (range <= max_m)
            }),
            Test::Box {
                min_m,
                max_m,
                keep_inside,
                bounded,
            } => {
                let inside = move |p: &Point| {
                    (p.x >= min_m[0])
                        & (p.x <= max_m[0])
                        & (p.y >= min_m[1])
                        & (p.y <= max_m[1])
                        & (p.z >= min_m[2])
                        & (p.z <= max_m[2])
                };
                match (keep_inside, bounded) {
                    // NaN fails every comparison and infinities lie outside finite
                    // bounds, so the inside of a finite box holds only finite points.
                    (true, true) => block_mask(block, inside),
                    (true, false) => block_mask(block, |p| finite(p) & inside(p)),
                    (false, _) => block_mask(block, |p| finite(p) & !inside(p)),
                }
            }
            Test::Height { min_z_m, max_z_m } => {
                block_mask(block, |p| finite(p) & (p.z >= min_z_m) & (p.z <= max_z_m))
            }
        }
    }
}

/// All three coordinates are finite, branch-free: `0 * v` is 0 for finite v and NaN
/// for NaN or infinity.
#[inline(always)]
fn finite(p: &Point) -> bool {
    p.x * 0.0 + p.y * 0.0 + p.z * 0.0 == 0.0
}

/// The point is exactly the sensor origin (a zero-range "no return").
#[inline(always)]
fn at_origin(p: &Point) -> bool {
    (p.x == 0.0) & (p.y == 0.0) & (p.z == 0.0)
}

/// Applies `tests` (at most [`MAX_CHAIN`]) one after the other in a single pass: copies
/// the points of `src` that pass all of them into `dst`, in order, and returns how
/// many; `passed[k]` gets the number that passed tests `0..=k` (the output of step k
/// had the steps run one by one). `dst.len() >= src.len()`.
///
/// Per block of 64 points each test's bits are computed only while some point of the
/// block is still in, then the block is written by `write_block`. One read and one
/// write of the points instead of one per step. Runs under [`lidarflow_cloud::simd::run`]:
/// the tests vectorise, with AVX2 twice as fast as the baseline (0.46 -> 0.22 ms for
/// `graphs/vlp16.toml`'s three tests on a VLP-16 frame).
pub(crate) fn retain_chain(
    src: &[Point],
    dst: &mut [Point],
    tests: &[Test],
    passed: &mut [usize; MAX_CHAIN],
) -> usize {
    simd::run(RetainChain {
        src,
        dst,
        tests,
        passed,
    })
}

/// [`retain_chain`]'s arguments, as a kernel for [`simd::run`].
struct RetainChain<'a> {
    src: &'a [Point],
    dst: &'a mut [Point],
    tests: &'a [Test],
    passed: &'a mut [usize; MAX_CHAIN],
}

impl simd::WithSimd for RetainChain<'_> {
    type Output = usize;

    #[inline(always)]
    fn with_simd<S: simd::Simd>(self, _: S) -> usize {
        retain_chain_kernel(self.src, self.dst, self.tests, self.passed)
    }
}

/// [`retain_chain`]'s loop, compiled for whichever instruction set runs it.
#[inline(always)]
fn retain_chain_kernel(
    src: &[Point],
    dst: &mut [Point],
    tests: &[Test],
    passed: &mut [usize; MAX_CHAIN],
) -> usize {
    let dst = &mut dst[..src.len()];
    *passed = [0; MAX_CHAIN];
    let mut n = 0;
    for block in src.chunks(BLOCK) {
        let mut mask = u64::MAX >> (BLOCK - block.len());
        let all = mask;
        for (k, test) in tests.iter().enumerate().take(MAX_CHAIN) {
            if mask == 0 {
                break;
            }
            mask &= test.mask(block);
            passed[k] += mask.count_ones() as usize;
        }
        n += write_block(block, &mut dst[n..], mask, all);
    }
    n
}

/// Writes the points of `block` whose bit is set in `mask` to the start of `dst`
/// (`dst.len() >= block.len()`), in order; returns how many. `all` is the mask of a
/// block kept whole.
#[inline(always)]
fn write_block(block: &[Point], dst: &mut [Point], mask: u64, all: u64) -> usize {
    if mask == all {
        if let Some(slots) = dst.get_mut(..block.len()) {
            slots.copy_from_slice(block);
        }
        block.len()
    } else if mask != 0 {
        let mut n = 0;
        for (j, p) in block.iter().enumerate() {
            // n <= j < dst.len(): the slot exists.
            if let Some(slot) = dst.get_mut(n) {
                *slot = *p;
            }
            n += ((mask >> j) & 1) as usize;
        }
        n
    } else {
        0
    }
}

/// Points tested together: a block whose points are all kept is copied in one go.
const BLOCK: usize = 64;

/// Copies the points of `src` that `keep` accepts into `dst`, in order; returns how
/// many. `dst.len() >= src.len()`.
///
/// Per block of 64 points: the tests are collected into a bit mask first; a block kept
/// whole (the common case of `RemoveInvalid` and of most crops) is one `memcpy`, a
/// block dropped whole costs nothing more, and a mixed block is compacted without
/// branches (every point is written to the next free slot, which advances only when
/// the point is kept).
#[cfg(test)]
pub(crate) fn retain(src: &[Point], dst: &mut [Point], keep: impl Fn(&Point) -> bool) -> usize {
    let dst = &mut dst[..src.len()];
    let mut n = 0;
    for block in src.chunks(BLOCK) {
        let mask = block_mask(block, &keep);
        n += write_block(
            block,
            &mut dst[n..],
            mask,
            u64::MAX >> (BLOCK - block.len()),
        );
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points on and around every bound of `tests_of_every_kind`, with NaN, infinite
    /// and zero coordinates mixed in.
    fn awkward_points() -> Vec<Point> {
        let values = [
            0.0,
            -0.0,
            0.5,
            1.0,
            2.0,
            -2.0,
            3.0,
            49.9,
            50.0,
            50.1,
            -1.5,
            f32::NAN,
            f32::INFINITY,
            -f32::INFINITY,
            1e-30,
            7.25,
        ];
        let mut points = Vec::new();
        let mut seed = 12345u32;
        for i in 0..3000usize {
            seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let pick = |shift: u32| values[((seed >> shift) as usize) % values.len()];
            let mut p = Point::at(pick(0), pick(8), pick(16));
            if i % 3 == 0 {
                p.x += (seed >> 24) as f32 * 0.1 - 12.0;
            }
            p.intensity = i as u16;
            points.push(p);
        }
        points
    }

    /// Each point test, as `apply` makes them from steps (boxes bounded and not).
    fn tests_of_every_kind() -> Vec<Test> {
        use crate::Step;
        [
            Step::RemoveInvalid,
            Step::CropRange {
                min_m: 1.0,
                max_m: 50.0,
            },
            Step::CropBox {
                min_m: [-20.0, -10.0, -3.0],
                max_m: [20.0, 10.0, 3.0],
                keep_inside: true,
            },
            Step::CropBox {
                min_m: [-2.0, -1.5, f32::NEG_INFINITY],
                max_m: [2.0, 1.5, 0.5],
                keep_inside: true,
            },
            Step::CropBox {
                min_m: [-2.5, -1.2, -2.0],
                max_m: [2.5, 1.2, 0.5],
                keep_inside: false,
            },
            Step::CropHeight {
                min_z_m: -1.5,
                max_z_m: 2.0,
            },
        ]
        .iter()
        .filter_map(crate::point_test)
        .collect()
    }

    #[test]
    fn the_dispatched_kernel_equals_the_baseline_build_of_it() {
        // `retain_chain` runs the kernel compiled for this CPU's widest instruction set
        // (AVX2 here, NEON on aarch64); calling the kernel directly runs it as this test
        // function is compiled: the baseline.
        // On a CPU without AVX2 (or NEON) this compares the baseline with itself: say which.
        println!("comparing {} with baseline", simd::level());
        let src = awkward_points();
        let tests = tests_of_every_kind();
        for first in 0..tests.len() {
            for len in 1..=tests.len() - first {
                let chain = &tests[first..first + len];
                let mut dst_simd = vec![Point::default(); src.len()];
                let mut dst_base = vec![Point::default(); src.len()];
                let (mut passed_simd, mut passed_base) = ([0; MAX_CHAIN], [0; MAX_CHAIN]);
                let n_simd = retain_chain(&src, &mut dst_simd, chain, &mut passed_simd);
                let n_base = retain_chain_kernel(&src, &mut dst_base, chain, &mut passed_base);
                assert_eq!((n_simd, passed_simd), (n_base, passed_base), "{chain:?}");
                let bits = |p: &[Point]| {
                    p.iter()
                        .map(|p| (p.x.to_bits(), p.y.to_bits(), p.z.to_bits(), p.intensity))
                        .collect::<Vec<_>>()
                };
                assert_eq!(
                    bits(&dst_simd[..n_simd]),
                    bits(&dst_base[..n_base]),
                    "{chain:?}"
                );
                assert!(
                    n_base < src.len() && (first > 0 || n_base > 0),
                    "{chain:?} kept {n_base}"
                );
            }
        }
    }

    #[test]
    fn keeps_exactly_the_accepted_points_in_order_across_blocks() {
        let src: Vec<Point> = (0..1000).map(|i| Point::at(i as f32, 0.0, 0.0)).collect();
        let rules: [fn(usize) -> bool; 5] = [
            |_| true,
            |_| false,
            |i| i % 3 == 0,
            |i| (100..300).contains(&i) || i > 990,
            |i| i != 63 && i != 64,
        ];
        for rule in rules {
            let mut dst = vec![Point::default(); src.len()];
            let n = retain(&src, &mut dst, |p| rule(p.x as usize));
            let expected: Vec<Point> = src.iter().copied().filter(|p| rule(p.x as usize)).collect();
            assert_eq!(&dst[..n], &expected[..]);
        }
    }
}
