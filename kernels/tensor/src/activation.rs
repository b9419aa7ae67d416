//! Exact (erf) GELU, `nn.GELU(approximate='none')`; the model uses no tanh approximation.

use crate::math;

/// `0.5 · x · (1 + erf(x / √2))`.
#[inline]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + math::erf(x * core::f32::consts::FRAC_1_SQRT_2))
}

/// [`gelu`] applied to every element.
pub fn gelu_inplace(values: &mut [f32]) {
    for v in values {
        *v = gelu(*v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // torch.nn.functional.gelu(torch.tensor([-3., -1., 0., 1., 3.]))
        let expect = [-0.004_049_7, -0.158_655_3, 0.0, 0.841_344_7, 2.995_950_3];
        for (x, e) in [-3.0f32, -1.0, 0.0, 1.0, 3.0].into_iter().zip(expect) {
            assert!((gelu(x) - e).abs() < 1e-6, "gelu({x}) = {}", gelu(x));
        }
    }
}
