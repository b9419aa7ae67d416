//! Stable argsort of serialization codes and its inverse permutation.
//!
//! PTv3 calls `torch.argsort` without `stable=True`, and on CPU torch does not keep ties in
//! index order. Ties only arise for duplicate voxels, so we sort stably (ties by ascending
//! point index) and treat the reference's tie order as a tolerance case (spec §3.2 item 5).

use alloc::vec;
use alloc::vec::Vec;

/// Bits per radix digit; 2^11 counters fit comfortably in L1.
const DIGIT_BITS: u32 = 11;
const BUCKETS: usize = 1 << DIGIT_BITS;
/// Below this length a comparison sort beats the radix passes' fixed cost.
const SMALL: usize = 256;

/// `order` such that `code[order[0]] ≤ code[order[1]] ≤ …`, ties by ascending index.
pub(crate) fn argsort_stable(code: &[u64]) -> Vec<usize> {
    if code.len() < SMALL {
        let mut order: Vec<usize> = (0..code.len()).collect();
        // `sort_by_key` is stable.
        order.sort_by_key(|&i| code[i]);
        return order;
    }
    radix_argsort(code)
}

/// LSD radix sort on (code, index) pairs: every pass is a stable counting sort, so ties
/// keep the index order they start with. Only the digits that hold bits of the largest
/// code are sorted (codes use `3·depth + batch` bits, usually far fewer than 64).
fn radix_argsort(code: &[u64]) -> Vec<usize> {
    let max = code.iter().copied().max().unwrap_or(0);
    let bits = u64::BITS - max.leading_zeros();
    let mut keys = code.to_vec();
    let mut order: Vec<usize> = (0..code.len()).collect();
    let mut keys_tmp = vec![0u64; code.len()];
    let mut order_tmp = vec![0usize; code.len()];
    let mut count = vec![0usize; BUCKETS];
    let digit = |k: u64, shift: u32| (k >> shift) as usize & (BUCKETS - 1);

    let mut shift = 0;
    while shift < bits {
        count.fill(0);
        for &k in &keys {
            count[digit(k, shift)] += 1;
        }
        // A digit every code shares moves nothing.
        if !count.contains(&code.len()) {
            let mut start = 0;
            for c in &mut count {
                let n = *c;
                *c = start;
                start += n;
            }
            for (&k, &i) in keys.iter().zip(&order) {
                let slot = &mut count[digit(k, shift)];
                keys_tmp[*slot] = k;
                order_tmp[*slot] = i;
                *slot += 1;
            }
            core::mem::swap(&mut keys, &mut keys_tmp);
            core::mem::swap(&mut order, &mut order_tmp);
        }
        shift += DIGIT_BITS;
    }
    order
}

/// `inverse[order[j]] = j`; `order` must be a permutation of `0..order.len()`.
pub(crate) fn inverse_permutation(order: &[usize]) -> Vec<usize> {
    let mut inverse = vec![0; order.len()];
    for (j, &p) in order.iter().enumerate() {
        inverse[p] = j;
    }
    inverse
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> u64 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        *state >> 11
    }

    #[test]
    fn radix_matches_a_stable_comparison_sort() {
        let mut s = 7;
        for (n, bits) in [(300, 5), (1000, 40), (2000, 63), (600, 1)] {
            let code: Vec<u64> = (0..n).map(|_| lcg(&mut s) & ((1 << bits) - 1)).collect();
            let mut want: Vec<usize> = (0..n).collect();
            want.sort_by_key(|&i| (code[i], i));
            assert_eq!(radix_argsort(&code), want, "n {n} bits {bits}");
        }
    }

    #[test]
    fn all_equal_codes_keep_index_order() {
        let code = vec![5u64; 1000];
        let want: Vec<usize> = (0..1000).collect();
        assert_eq!(radix_argsort(&code), want);
        assert_eq!(argsort_stable(&code[..10]), want[..10]);
    }

    #[test]
    fn inverse_undoes_order() {
        let order = [2, 0, 3, 1];
        assert_eq!(inverse_permutation(&order), [1, 3, 0, 2]);
    }
}
