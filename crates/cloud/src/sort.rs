//! The stable sorts the ground and cluster stages share: a least-significant-digit
//! radix sort (Knuth, TAOCP vol. 3, §5.2.5) of u32 keys (heights, by [`z_key`]) or u64
//! keys (the cluster grid's packed cells). Pure, allocation-free once its buffers have
//! grown.

/// Bits sorted per pass: a 2048-entry histogram stays in L1; 32-bit keys take three.
const RADIX_BITS: u32 = 11;
/// Passes whose histograms are counted in one read of the keys: a 32-bit key's
/// three (24 KiB of counts, within L1); longer keys take a second group.
const GROUP: usize = u32::BITS.div_ceil(RADIX_BITS) as usize;
/// Entries of one pass's histogram.
const BUCKETS: usize = 1 << RADIX_BITS;

/// A key [`radix_sort_by_key`] sorts by: u32 or u64.
pub trait RadixKey: Copy + Default {
    /// Bits of the key.
    const BITS: u32;
    /// The histogram bucket of the digit at `shift`.
    fn digit(self, shift: u32) -> usize;
}

impl RadixKey for u32 {
    const BITS: u32 = u32::BITS;
    #[inline]
    fn digit(self, shift: u32) -> usize {
        ((self >> shift) as usize) & (BUCKETS - 1)
    }
}

impl RadixKey for u64 {
    const BITS: u32 = u64::BITS;
    #[inline]
    fn digit(self, shift: u32) -> usize {
        ((self >> shift) as usize) & (BUCKETS - 1)
    }
}

/// A u32 whose unsigned order is `f32::total_cmp`'s order of `z` (flip the sign bit
/// of positives, every bit of negatives).
#[inline]
pub fn z_key(z: f32) -> u32 {
    let bits = z.to_bits();
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | 0x8000_0000
    }
}

/// Sorts `order` by the low `bits` bits of `key` (same length, moved along; higher
/// bits must be 0, or they are ignored), stably; `order_tmp` and `key_tmp` are
/// scratch. The histograms of up to three passes are counted in one read of the keys,
/// and a pass whose digit every key shares is skipped.
pub fn radix_sort_by_key<K: RadixKey>(
    order: &mut Vec<u32>,
    key: &mut Vec<K>,
    order_tmp: &mut Vec<u32>,
    key_tmp: &mut Vec<K>,
    bits: u32,
) {
    let n = order.len();
    debug_assert_eq!(n, key.len());
    order_tmp.clear();
    order_tmp.resize(n, 0);
    key_tmp.clear();
    key_tmp.resize(n, K::default());
    let passes = bits.min(K::BITS).div_ceil(RADIX_BITS) as usize;
    for first in (0..passes).step_by(GROUP) {
        // A digit's histogram does not depend on the keys' order, so a group's can be
        // counted after the passes before it.
        let mut counts = [[0u32; BUCKETS]; GROUP];
        let counts = &mut counts[..(passes - first).min(GROUP)];
        for &k in key.iter() {
            for (g, count) in counts.iter_mut().enumerate() {
                count[k.digit((first + g) as u32 * RADIX_BITS)] += 1;
            }
        }
        for (g, count) in counts.iter_mut().enumerate() {
            if count.iter().any(|&c| c as usize == n) {
                continue;
            }
            let mut running = 0;
            for c in count.iter_mut() {
                (*c, running) = (running, running + *c);
            }
            let shift = (first + g) as u32 * RADIX_BITS;
            let (dst_order, dst_key) = (&mut order_tmp[..], &mut key_tmp[..]);
            for (&i, &k) in order.iter().zip(key.iter()) {
                let at = &mut count[k.digit(shift)];
                dst_order[*at as usize] = i;
                dst_key[*at as usize] = k;
                *at += 1;
            }
            std::mem::swap(order, order_tmp);
            std::mem::swap(key, key_tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The order (and moved keys) the radix sort gives `keys` by their low `bits`.
    fn radix_order<K: RadixKey>(keys: &[K], bits: u32) -> (Vec<u32>, Vec<K>) {
        let mut order: Vec<u32> = (0..keys.len() as u32).collect();
        let mut key = keys.to_vec();
        radix_sort_by_key(&mut order, &mut key, &mut Vec::new(), &mut Vec::new(), bits);
        (order, key)
    }

    /// The order a stable comparison sort gives `keys`.
    fn stable_order<K: RadixKey + Ord>(keys: &[K]) -> Vec<u32> {
        let mut want: Vec<u32> = (0..keys.len() as u32).collect();
        want.sort_by_key(|&i| keys[i as usize]);
        want
    }

    #[test]
    fn radix_sort_orders_z_as_total_cmp_and_keeps_ties_in_order() {
        let mut rng = 12345u64;
        let mut next = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1);
            (rng >> 33) as u32
        };
        let specials = [0.0, -0.0, 1e-30, -1e-30, 3.0e38, -3.0e38, 1.5, -1.5, 1.5];
        let z: Vec<f32> = (0..5000)
            .map(|i| match i % 7 {
                0 => specials[(next() % 9) as usize],
                1 => (next() % 16) as f32 * 0.25 - 2.0, // many ties
                _ => (next() as f32 / u32::MAX as f32 - 0.5) * 80.0,
            })
            .collect();
        let keys: Vec<u32> = z.iter().map(|&v| z_key(v)).collect();
        let (order, key) = radix_order(&keys, u32::BITS);
        let mut want: Vec<u32> = (0..z.len() as u32).collect();
        want.sort_by(|&a, &b| z[a as usize].total_cmp(&z[b as usize])); // stable
        assert_eq!(order, want);
        for (&i, &k) in order.iter().zip(&key) {
            assert_eq!(k, z_key(z[i as usize]));
        }
        // Empty and one key.
        for n in [0, 1] {
            assert_eq!(radix_order(&vec![7u32; n], u32::BITS).0.len(), n);
        }
    }

    #[test]
    fn keys_that_share_digits_skip_those_passes_and_still_sort() {
        // Only the middle digit differs (the others are shared and skipped), and a
        // key set where every digit differs somewhere.
        for keys in [
            vec![5u32 << 11, 3 << 11, 5 << 11, 1 << 11],
            vec![0xFFFF_FFFF, 0, 0x0040_0001, 0x0040_0000, 0x7FF],
        ] {
            assert_eq!(radix_order(&keys, u32::BITS).0, stable_order(&keys));
        }
    }

    #[test]
    fn u64_keys_sort_by_their_low_bits() {
        let mut rng = 99u64;
        let keys: Vec<u64> = (0..3000)
            .map(|_| {
                rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1);
                ((rng >> 27) % 5000) << 30 // 43 bits, many ties: four passes, two groups
            })
            .collect();
        assert_eq!(radix_order(&keys, 43).0, stable_order(&keys));
        // No bits: nothing moves.
        assert_eq!(radix_order(&[3u64, 1, 2, 0], 0).0, [0, 1, 2, 3]);
    }
}
