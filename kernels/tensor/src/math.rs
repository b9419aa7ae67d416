//! The one shim for transcendental functions.
//!
//! Every kernel calls these instead of `f32::exp` & co., so the crate builds without `std`
//! (through `libm`) and uses the platform's faster implementations when `std` is on.
//! `erf` has no `std` counterpart and always comes from `libm`.

/// `e^x`.
#[inline]
pub fn exp(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.exp()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::expf(x)
    }
}

/// Natural logarithm.
#[inline]
pub fn ln(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.ln()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::logf(x)
    }
}

/// Square root.
#[inline]
pub fn sqrt(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrtf(x)
    }
}

/// Square root in f64 (used by the pseudo-inverse and other small solvers).
#[inline]
pub fn sqrt_f64(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrt(x)
    }
}

/// `x^y`.
#[inline]
pub fn powf(x: f32, y: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.powf(y)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::powf(x, y)
    }
}

/// Sine and cosine of the same angle, `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f32) -> (f32, f32) {
    #[cfg(feature = "std")]
    {
        x.sin_cos()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sincosf(x)
    }
}

/// Largest integer not greater than `x`.
#[inline]
pub fn floor(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.floor()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::floorf(x)
    }
}

/// The error function (exact GELU needs it; `std` has none).
#[inline]
pub fn erf(x: f32) -> f32 {
    libm::erff(x)
}

/// `e^x` for every element, in a branch-free loop the compiler vectorises (a Cephes-style
/// degree-6 polynomial after range reduction by `ln 2`; within 2 ulp of `expf`).
///
/// Results below the smallest normal f32 are flushed to exactly 0 (`x < −87.33`), so no
/// subnormal number — which costs a micro-code assist per operation on x86 — ever leaves
/// it; `x > 88.72` saturates to about `f32::MAX`. NaN input gives an unspecified finite
/// value: callers validate their inputs.
pub fn exp_inplace(values: &mut [f32]) {
    for v in values {
        *v = exp_fast(*v);
    }
}

#[inline(always)]
fn exp_fast(x: f32) -> f32 {
    const LOG2E: f32 = core::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    const MIN_X: f32 = -87.336_55;
    const MAX_X: f32 = 88.722_83;
    // Adding 1.5·2²³ rounds to the nearest integer without a libm call (|x·log2 e| < 2²²).
    const ROUND: f32 = 12_582_912.0;
    let c = x.clamp(MIN_X, MAX_X);
    let n = (c * LOG2E + ROUND) - ROUND;
    let r = (c - n * LN2_HI) - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    // 2^n by building the exponent bits; n ∈ [−126, 128] after the clamp.
    let n = n as i32;
    let scale = f32::from_bits(((n.min(127) + 127) as u32) << 23);
    let y = e * scale * if n > 127 { 2.0 } else { 1.0 };
    if x < MIN_X { 0.0 } else { y }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_inplace_agrees_with_expf() {
        let mut xs: alloc::vec::Vec<f32> = (-8800..=8800).map(|i| i as f32 / 100.0).collect();
        xs.extend([-87.3, -87.4, -100.0, -1e30, 0.0, 1e-8, -1e-8, 88.7]);
        let mut ys = xs.clone();
        exp_inplace(&mut ys);
        for (x, y) in xs.iter().zip(&ys) {
            let e = libm::expf(*x);
            if *x < -87.336_55 {
                assert_eq!(*y, 0.0, "exp({x})");
            } else {
                let ulp = (e.to_bits() as i64 - y.to_bits() as i64).abs();
                assert!(
                    ulp <= 2 || (y - e).abs() <= f32::MIN_POSITIVE,
                    "exp({x}) = {y}, expf = {e} ({ulp} ulp)"
                );
            }
        }
    }
}
