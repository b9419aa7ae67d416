//! f64 transcendental functions, always from `libm`.
//!
//! `unicorrn_tensor::math` is f32-only; the solvers here need f64. Using libm with and
//! without `std` keeps seeded RANSAC runs bit-identical across feature sets.

#[inline]
pub(crate) fn sqrt(x: f64) -> f64 {
    libm::sqrt(x)
}

#[inline]
pub(crate) fn acos(x: f64) -> f64 {
    libm::acos(x)
}

#[inline]
pub(crate) fn cbrt(x: f64) -> f64 {
    libm::cbrt(x)
}

#[inline]
pub(crate) fn cos(x: f64) -> f64 {
    libm::cos(x)
}

#[inline]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

#[inline]
pub(crate) fn ln(x: f64) -> f64 {
    libm::log(x)
}

#[inline]
pub(crate) fn floor(x: f64) -> f64 {
    libm::floor(x)
}

#[inline]
pub(crate) fn ceil(x: f64) -> f64 {
    libm::ceil(x)
}

#[inline]
pub(crate) fn sqrtf(x: f32) -> f32 {
    libm::sqrtf(x)
}

/// Degrees from radians.
#[inline]
pub(crate) fn degrees(rad: f64) -> f64 {
    rad * (180.0 / core::f64::consts::PI)
}

/// `x > 0`, false for NaN: the guard for divisions by a computed quantity.
#[inline]
pub(crate) fn is_positive(x: f64) -> bool {
    x > 0.0
}
