//! Exact (erf) GELU, `nn.GELU(approximate='none')`; the model uses no tanh approximation.

use crate::math;

/// `0.5 · x · (1 + erf(x / √2))`, through `libm::erff`: the reference the vectorised
/// [`gelu_inplace`] is tested against.
#[inline]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + math::erf(x * core::f32::consts::FRAC_1_SQRT_2))
}

/// [`gelu`] applied to every element.
///
/// With `std` this is a branch-free polynomial kernel (see `gelu_fast`), run 8 lanes wide
/// with FMA on AVX2 CPUs; it agrees with [`gelu`] to within 1e-6 · max(1, |x|) (a few f32
/// ulp). Without `std` every element goes through `libm::erff`.
pub fn gelu_inplace(values: &mut [f32]) {
    #[cfg(feature = "std")]
    math::vectorized(values, gelu_slice::<true>, gelu_slice::<false>);
    #[cfg(not(feature = "std"))]
    for v in values {
        *v = gelu(*v);
    }
}

#[cfg(feature = "std")]
#[inline(always)]
fn gelu_slice<const FMA: bool>(values: &mut [f32]) {
    for v in values {
        *v = gelu_fast::<FMA>(*v);
    }
}

/// Below this |z| = |x|/√2, `erf` comes from the odd series; above it from `erfc`.
#[cfg(feature = "std")]
const SPLIT: f32 = 1.25;
/// Above this |z|, `erfc(z) < 7.7e-9`: Φ(x) is 0 or 1 to f32 precision (for x < 0 the
/// dropped term is below 1e-8·|x|, far under the accuracy bound).
#[cfg(feature = "std")]
const TAIL: f32 = 4.0;

/// `x · Φ(x)`, Φ the standard normal CDF, for one lane without branches (both halves are
/// computed and one is selected, so the loop vectorises).
///
/// With z = x/√2:
/// * |z| < 1.25: `erf(z) = z · P(z²)`, P of degree 7 in `s = (z² − 0.78125) · 1.28`
///   (z² mapped onto [−1, 1]); relative error 1.6e-8 on [0, 1.25].
/// * 1.25 ≤ |z| ≤ 4: `erfc(z) = e^(−z²) · Q(1/z)`, Q of degree 7 in
///   `t = (1/z − 0.525) · 3.636` (1/z ∈ [0.25, 0.8] mapped onto [−1, 1]), the classic
///   `erfcx` form of vector libraries; relative error 1.3e-7 in `erfcx`, i.e. absolute
///   error under 1e-8 in Φ. Φ = erfc/2 for x < 0 (no cancellation in the negative tail),
///   1 − erfc/2 for x > 0.
///
/// The coefficients are our own weighted least-squares (Lawson) fits to `erf`/`erfcx` in
/// double precision at 400 Chebyshev nodes, rounded to f32 and re-checked on a dense grid.
/// Against `libm::erff`, the GELU outputs agree to ≤ 1e-6 · max(1, |x|) (test
/// `gelu_inplace_matches_libm_erf` and `tests/simd_kernels.rs`).
#[cfg(feature = "std")]
#[inline(always)]
fn gelu_fast<const FMA: bool>(x: f32) -> f32 {
    use math::mul_add;
    const ERF_P: [f32; 8] = [
        8.923_127e-1,
        -1.878_515_3e-1,
        3.998_836_5e-2,
        -7.047_483e-3,
        1.034_353_7e-3,
        -1.291_656_1e-4,
        1.421_633_8e-5,
        -1.345_222_4e-6,
    ];
    const ERFCX_Q: [f32; 8] = [
        2.659_597_7e-1,
        1.149_378_7e-1,
        -1.388_391e-2,
        5.992_624e-4,
        3.115_828_4e-4,
        -1.250_536_3e-4,
        2.376_968e-5,
        -3.430_468_2e-7,
    ];
    let horner = |c: &[f32; 8], s: f32| {
        let mut p = c[7];
        for &k in c[..7].iter().rev() {
            p = mul_add::<FMA>(p, s, k);
        }
        p
    };
    let z = x * core::f32::consts::FRAC_1_SQRT_2;
    let a = z.abs();
    // Near zero: Φ = ½ + ½·erf(z).
    let u = z * z;
    let near = mul_add::<FMA>(0.5 * z, horner(&ERF_P, (u - 0.781_25) * 1.28), 0.5);
    // Tails: h = ½·erfc(|z|); clamping keeps the unused lanes finite.
    let w = a.clamp(SPLIT, TAIL);
    let t = (1.0 / w - 0.525) * 3.636_363_7;
    let h = 0.5 * math::exp_fast::<FMA>(-(w * w)) * horner(&ERFCX_Q, t);
    let h = if a > TAIL { 0.0 } else { h };
    let far = if x < 0.0 { h } else { 1.0 - h };
    x * if a < SPLIT { near } else { far }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // torch.nn.functional.gelu(torch.tensor([-3., -1., 0., 1., 3.]))
        let expect = [-0.004_049_7, -0.158_655_3, 0.0, 0.841_344_7, 2.995_950_3];
        let xs = [-3.0f32, -1.0, 0.0, 1.0, 3.0];
        let mut fast = xs;
        gelu_inplace(&mut fast);
        for ((x, e), f) in xs.into_iter().zip(expect).zip(fast) {
            assert!((gelu(x) - e).abs() < 1e-6, "gelu({x}) = {}", gelu(x));
            assert!((f - e).abs() < 1e-6, "gelu_inplace({x}) = {f}");
        }
    }

    /// Both instantiations of the kernel against `libm::erff` on a dense sweep covering
    /// the branch split (|x| = 1.77), the tail cut (|x| = 5.66) and far beyond.
    #[cfg(feature = "std")]
    #[test]
    fn gelu_inplace_matches_libm_erf() {
        let xs: alloc::vec::Vec<f32> = (-200_000..=200_000)
            .map(|i| i as f32 * 1e-4)
            .chain([-1e4, -100.0, -20.0, 20.0, 100.0, 1e4, 1e-30, -1e-30])
            .collect();
        let (mut plain, mut fused, mut dispatched) = (xs.clone(), xs.clone(), xs.clone());
        gelu_slice::<false>(&mut plain);
        gelu_slice::<true>(&mut fused);
        gelu_inplace(&mut dispatched);
        for (i, &x) in xs.iter().enumerate() {
            let r = gelu(x);
            for (name, y) in [
                ("plain", plain[i]),
                ("fused", fused[i]),
                ("dispatched", dispatched[i]),
            ] {
                assert!(
                    (y - r).abs() <= 1e-6 * x.abs().max(1.0),
                    "{name} gelu({x}) = {y}, libm gives {r}"
                );
            }
        }
    }
}
