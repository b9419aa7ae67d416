//! 3-D Hilbert codes exactly as PTv3 computes them (Skilling's transpose algorithm,
//! spec §3.2 item 4), on whole bit masks instead of arrays of bits.
//!
//! The result depends on the depth `d`: the curve is built from the most significant of `d`
//! bits down. Coarsening is consistent, `hilbert(c, d) >> 3 == hilbert(c >> 1, d - 1)`,
//! which is what pooling relies on.

use crate::morton::morton3;

/// Hilbert index of `c` (coordinates already reduced to `depth` bits, `depth ≤ 21`).
#[inline]
pub(crate) fn hilbert3(c: [u32; 3], depth: u32) -> u64 {
    let [mut c0, mut c1, mut c2] = c;
    // Walk the bit levels from the most significant one. At each level every axis, in the
    // order x, y, z, either flips the lower bits of x (its bit is set) or swaps its lower
    // bits with x's (its bit is clear). Branch-free, as the bits are data.
    for level in (0..depth).rev() {
        let lower = (1u32 << level) - 1;
        // Axis 0: only the flip can happen (a swap with itself does nothing).
        c0 ^= lower & ((c0 >> level) & 1).wrapping_neg();
        for cd in [&mut c1, &mut c2] {
            let set = ((*cd >> level) & 1).wrapping_neg();
            c0 ^= lower & set;
            let swap = (c0 ^ *cd) & lower & !set;
            c0 ^= swap;
            *cd ^= swap;
        }
    }
    // Interleaving bit-major with x first is exactly the Morton layout; then Gray-decode
    // (prefix XOR from the most significant bit).
    gray_decode(morton3([c0, c1, c2]))
}

/// Inverse Gray code: bit `k` of the result is the XOR of bits `k..` of `g`.
#[inline]
fn gray_decode(mut g: u64) -> u64 {
    g ^= g >> 1;
    g ^= g >> 2;
    g ^= g >> 4;
    g ^= g >> 8;
    g ^= g >> 16;
    g ^= g >> 32;
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gray_decode_inverts_gray_encode() {
        for b in [0u64, 1, 2, 3, 5, 0x1234_5678_9abc, (1 << 63) - 1] {
            assert_eq!(gray_decode(b ^ (b >> 1)), b);
        }
    }

    #[test]
    fn depth_one_visits_the_cube_corners_in_gray_order() {
        // At depth 1 the transform does nothing, so the code is the Gray decode of the
        // Morton code: the 8 corners are visited with one bit changing per step.
        let mut corner_at = [[0u32; 3]; 8];
        for m in 0..8u32 {
            let c = [m >> 2 & 1, m >> 1 & 1, m & 1];
            let h = usize::try_from(hilbert3(c, 1)).expect("code < 8");
            corner_at[h] = c;
        }
        for w in corner_at.windows(2) {
            let diff: u32 = (0..3).map(|a| w[0][a] ^ w[1][a]).sum();
            assert_eq!(diff, 1, "{w:?}");
        }
    }
}
