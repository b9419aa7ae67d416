//! The one f32 → bf16 rounding every backend uses, bit for bit the hardware's
//! `VCVTNE2PS2BF16` (Intel SDM, `convert_fp32_to_bfloat16`).

use half::bf16;

/// The bits of `x` rounded to bf16: round to nearest, ties to even; zero and subnormal
/// inputs become a zero of the same sign; infinities stay; NaNs stay NaN (quietened).
#[inline]
pub(crate) const fn bf16_bits(x: f32) -> u16 {
    let bits = x.to_bits();
    let exponent = bits & 0x7f80_0000;
    if exponent == 0 {
        // Zero or subnormal: signed zero, as the hardware treats denormal inputs.
        return ((bits >> 16) & 0x8000) as u16;
    }
    if exponent == 0x7f80_0000 {
        if bits & 0x007f_ffff != 0 {
            // NaN: truncate and set the quiet bit.
            return ((bits >> 16) as u16) | 0x0040;
        }
        return (bits >> 16) as u16;
    }
    let lsb = (bits >> 16) & 1;
    // No overflow: the largest finite f32 plus the bias stays below 2^32.
    ((bits + 0x7fff + lsb) >> 16) as u16
}

/// The bits of a bf16 value with subnormals flushed to a signed zero, as the hardware's
/// dot products read them (`TDPBF16PS` and `VDPBF16PS` treat denormal inputs as zero).
#[inline]
pub(crate) const fn flush_bits(bits: u16) -> u16 {
    if bits & 0x7f80 == 0 {
        bits & 0x8000
    } else {
        bits
    }
}

/// The f32 value of bf16 bits (exact).
#[inline]
pub(crate) const fn bits_to_f32(bits: u16) -> f32 {
    f32::from_bits((bits as u32) << 16)
}

/// `x` rounded to bf16 by this crate's convention, the one every backend applies to both
/// the weights ([`PackedBf16::from_f32`](crate::PackedBf16::from_f32)) and the inputs:
/// round to nearest, ties to even; zeros and subnormals become a zero of the same sign
/// (the hardware's dot products ignore denormals); infinities stay; NaNs stay NaN.
///
/// This is exactly Intel's `VCVTNE2PS2BF16`, so packed weights do not depend on the
/// machine that packed them. For normal numbers it equals `half::bf16::from_f32`.
///
/// ```
/// use unicorrn_bf16_gemm::round_to_bf16;
/// assert_eq!(round_to_bf16(1.0 + 1.0 / 256.0).to_f32(), 1.0); // a tie: to even
/// assert_eq!(round_to_bf16(1.0 + 3.0 / 256.0).to_f32(), 1.0 + 1.0 / 64.0);
/// assert_eq!(round_to_bf16(1e-40).to_f32(), 0.0); // subnormal: flushed
/// ```
#[must_use]
pub fn round_to_bf16(x: f32) -> bf16 {
    bf16::from_bits(bf16_bits(x))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_half_on_normal_numbers() {
        let mut state = 0x1234_5678u32;
        for _ in 0..100_000 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let x = f32::from_bits(state);
            if x.is_normal() {
                assert_eq!(bf16_bits(x), bf16::from_f32(x).to_bits(), "{x:e}");
            }
        }
    }

    #[test]
    fn special_values() {
        assert_eq!(bf16_bits(0.0), 0);
        assert_eq!(bf16_bits(-0.0), 0x8000);
        assert_eq!(bf16_bits(-1e-40), 0x8000);
        assert_eq!(bf16_bits(f32::INFINITY), 0x7f80);
        assert_eq!(bf16_bits(f32::NEG_INFINITY), 0xff80);
        assert_eq!(bf16_bits(f32::MAX), 0x7f80, "rounds up to infinity");
        assert!(bits_to_f32(bf16_bits(f32::NAN)).is_nan());
        // A signalling NaN whose payload sits only in the low bits stays a NaN.
        assert!(bits_to_f32(bf16_bits(f32::from_bits(0x7f80_0001))).is_nan());
        assert_eq!(flush_bits(0x0001), 0);
        assert_eq!(flush_bits(0x8001), 0x8000);
        assert_eq!(flush_bits(0x3f80), 0x3f80);
    }
}
