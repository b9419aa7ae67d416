//! The two logit formulas. Everything else — softmax, value accumulation, blocking — is
//! shared between the two kinds of attention.

use crate::AttentionError;

/// How a (query, key) pair of one head becomes a logit.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Logits {
    /// `−‖q − k‖² / divisor`.
    Gaussian {
        /// `1 / divisor`, finite (checked at construction).
        inv_divisor: f32,
        divisor: f32,
    },
    /// `(q · k) · scale`.
    ScaledDot { scale: f32 },
}

impl Logits {
    /// # Errors
    /// [`AttentionError::Parameter`] unless `divisor` is positive and finite with a finite
    /// reciprocal (a subnormal divisor would make `0 · (1/D)` a NaN).
    pub(crate) fn gaussian(divisor: f32) -> Result<Self, AttentionError> {
        let inv_divisor = 1.0 / divisor;
        if divisor.is_finite() && divisor > 0.0 && inv_divisor.is_finite() {
            Ok(Self::Gaussian {
                inv_divisor,
                divisor,
            })
        } else {
            Err(AttentionError::Parameter {
                name: "divisor",
                value: divisor,
                requirement: "positive, finite and not subnormal",
            })
        }
    }

    /// # Errors
    /// [`AttentionError::Parameter`] unless `scale` is finite.
    pub(crate) fn scaled_dot(scale: f32) -> Result<Self, AttentionError> {
        if scale.is_finite() {
            Ok(Self::ScaledDot { scale })
        } else {
            Err(AttentionError::Parameter {
                name: "scale",
                value: scale,
                requirement: "finite",
            })
        }
    }

    /// Whether [`Logits::finish_row`] needs `‖k‖²` for every key.
    pub(crate) fn uses_key_norms(self) -> bool {
        matches!(self, Self::Gaussian { .. })
    }

    /// The reference form: one logit straight from the definition.
    pub(crate) fn pair(self, q: &[f32], k: &[f32]) -> f32 {
        let logit = match self {
            Self::Gaussian { divisor, .. } => {
                let squared: f32 = q.iter().zip(k).map(|(a, b)| (a - b) * (a - b)).sum();
                -squared / divisor
            }
            Self::ScaledDot { scale } => q.iter().zip(k).map(|(a, b)| a * b).sum::<f32>() * scale,
        };
        clamp_finite(logit)
    }

    /// The streaming form: turns one row of dot products `q · k_j` into logits, in place.
    ///
    /// For the Gaussian kernel, `−‖q − k‖² = 2 q·k − ‖k‖² − ‖q‖²`, and the last term is the
    /// same for every key of a query: the softmax cancels it, so it is dropped (one fewer
    /// operation and one fewer rounding per logit). The logits are then not `≤ 0`, which
    /// the running maximum of the online softmax absorbs. `key_norms[j] = ‖k_j‖²`.
    #[inline(always)]
    pub(crate) fn finish_row(self, dots: &mut [f32], key_norms: &[f32]) {
        match self {
            Self::Gaussian { inv_divisor, .. } => {
                debug_assert_eq!(dots.len(), key_norms.len());
                for (s, kk) in dots.iter_mut().zip(key_norms) {
                    *s = clamp_finite((2.0 * *s - kk) * inv_divisor);
                }
            }
            Self::ScaledDot { scale } => {
                for s in dots.iter_mut() {
                    *s = clamp_finite(*s * scale);
                }
            }
        }
    }
}

/// Maps `±∞` to `±f32::MAX`, so that `logit − max` is never `∞ − ∞`. The inputs are
/// validated, so the only infinities come from multiplying a large, finite dot product by
/// a large scale; the clamped logit still dominates (or vanishes from) the softmax as the
/// infinite one would.
#[inline(always)]
fn clamp_finite(x: f32) -> f32 {
    x.clamp(-f32::MAX, f32::MAX)
}
