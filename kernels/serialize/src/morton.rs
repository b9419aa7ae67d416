//! Morton (z-order) codes, PTv3's bit layout: in every 3-bit group x is the most
//! significant bit, then y, then z.

/// Spreads the low 21 bits of `v` so that bit `i` lands on bit `3i`.
///
/// The classic magic-number cascade; it gives the same interleave as PTv3's 256-entry
/// tables (which only cover 16 bits, enough for depth ≤ 16).
#[inline]
pub(crate) fn spread3(v: u32) -> u64 {
    let mut x = u64::from(v) & 0x1f_ffff;
    x = (x | x << 32) & 0x001f_0000_0000_ffff;
    x = (x | x << 16) & 0x001f_0000_ff00_00ff;
    x = (x | x << 8) & 0x100f_00f0_0f00_f00f;
    x = (x | x << 4) & 0x10c3_0c30_c30c_30c3;
    x = (x | x << 2) & 0x1249_2492_4924_9249;
    x
}

/// Morton code of `c = (x, y, z)`: bit `i` of x → bit `3i+2`, of y → `3i+1`, of z → `3i`.
/// Coordinates must already be reduced to the depth's bits.
#[inline]
pub(crate) fn morton3(c: [u32; 3]) -> u64 {
    spread3(c[0]) << 2 | spread3(c[1]) << 1 | spread3(c[2])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_each_bit_to_every_third_position() {
        for i in 0..21 {
            assert_eq!(spread3(1 << i), 1 << (3 * i), "bit {i}");
        }
        assert_eq!(spread3(u32::MAX), 0x1249_2492_4924_9249);
    }

    #[test]
    fn x_is_the_most_significant_of_each_triple() {
        assert_eq!(morton3([1, 0, 0]), 0b100);
        assert_eq!(morton3([0, 1, 0]), 0b010);
        assert_eq!(morton3([0, 0, 1]), 0b001);
        assert_eq!(morton3([2, 0, 0]), 0b100_000);
    }
}
