//! The part every RoPE variant shares: a per-pair plan (which coordinate, which frequency)
//! and the table builder that turns positions into cos/sin with it.

use alloc::vec::Vec;

use unicorrn_tensor::{Par, TensorError, math};

use crate::par;
use crate::table::{RopeLayout, RopeTable};

/// `ln 10000` in f64, the value of Python's `math.log(10000.0)`. The reference computes
/// `-ln(10000) / n` in double precision; torch rounds that scalar to float32 when it
/// multiplies the float32 `arange`.
const LN_10000: f64 = 9.210340371976184;

/// Below this many (token, pair) angles per thread, `sin_cos` is cheaper than a thread.
const MIN_ANGLES_PER_THREAD: usize = 8 * 1024;

/// `exp(arange(0, n, 2) · (−ln 10000 / n))` in float32: the `ceil(n/2)` frequencies of the
/// continuous 2D RoPE (`n = d/2`) and of the 3D RoPE (`n = ceil(d/3)`).
pub(crate) fn exp_frequencies(n: usize) -> Result<Vec<f32>, TensorError> {
    let scale = (-LN_10000 / n as f64) as f32;
    let mut freq = try_vec(n.div_ceil(2))?;
    freq.extend((0..n).step_by(2).map(|k| math::exp(k as f32 * scale)));
    Ok(freq)
}

/// `1 / base^(arange(0, n, 2) / n)` in float32: the `ceil(n/2)` frequencies of the ViT
/// RoPE, one per pair of a half head of length `n = d/2`.
pub(crate) fn pow_frequencies(base: f32, n: usize) -> Result<Vec<f32>, TensorError> {
    let mut freq = try_vec(n.div_ceil(2))?;
    freq.extend(
        (0..n)
            .step_by(2)
            .map(|k| 1.0 / math::powf(base, k as f32 / n as f32)),
    );
    Ok(freq)
}

/// Checks that a head dimension is positive and a multiple of `of`.
pub(crate) fn check_head_dim(head_dim: usize, of: usize) -> Result<(), TensorError> {
    if head_dim == 0 {
        return Err(TensorError::Invalid {
            param: "head_dim",
            requirement: "positive",
        });
    }
    if !head_dim.is_multiple_of(of) {
        return Err(TensorError::NotMultiple {
            tensor: "head",
            dim: "head dim",
            of,
            actual: head_dim,
        });
    }
    Ok(())
}

/// An empty vector with room for `len` elements, or an error instead of an abort.
pub(crate) fn try_vec<T>(len: usize) -> Result<Vec<T>, TensorError> {
    let mut v = Vec::new();
    v.try_reserve_exact(len)
        .map_err(|_| TensorError::Overflow { tensor: "rope" })?;
    Ok(v)
}

/// Which position coordinate and which frequency rotate each pair of a head.
///
/// Pair `i` of every token gets the angle `position[axis[i]] · freq[i]`, computed in float32
/// like the reference; the layout says which two elements of the head form pair `i`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PairPlan {
    pub(crate) head_dim: usize,
    pub(crate) layout: RopeLayout,
    pub(crate) axis: Vec<usize>,
    pub(crate) freq: Vec<f32>,
}

impl PairPlan {
    /// A plan of `head_dim / 2` pairs, pair `i` driven by `pair(i) = (axis, frequency)`.
    pub(crate) fn new(
        head_dim: usize,
        layout: RopeLayout,
        pair: impl Fn(usize) -> (usize, f32),
    ) -> Result<Self, TensorError> {
        let pairs = head_dim / 2;
        let mut axis = try_vec(pairs)?;
        let mut freq = try_vec(pairs)?;
        for i in 0..pairs {
            let (a, w) = pair(i);
            axis.push(a);
            freq.push(w);
        }
        Ok(Self {
            head_dim,
            layout,
            axis,
            freq,
        })
    }

    /// The cos/sin table of `positions` (one row per token).
    ///
    /// Every `axis` of the plan must be below `A` (the variants construct it so).
    pub(crate) fn table<const A: usize>(
        &self,
        positions: &[[f32; A]],
        par: Par,
    ) -> Result<RopeTable, TensorError> {
        if let Some(index) = positions.as_flattened().iter().position(|v| !v.is_finite()) {
            return Err(TensorError::NonFinite {
                tensor: "positions",
                index,
            });
        }
        let pairs = self.head_dim / 2;
        let len = positions
            .len()
            .checked_mul(pairs)
            .ok_or(TensorError::Overflow {
                tensor: "rope table",
            })?;
        let mut cos = try_vec(len)?;
        cos.resize(len, 0.0);
        let mut sin = try_vec(len)?;
        sin.resize(len, 0.0);

        let threads = par::threads_for(par, len, MIN_ANGLES_PER_THREAD);
        let chunk_rows = positions.len().div_ceil(threads).max(1);
        let chunks = positions
            .chunks(chunk_rows)
            .zip(cos.chunks_mut((chunk_rows * pairs).max(1)))
            .zip(sin.chunks_mut((chunk_rows * pairs).max(1)))
            .map(|((p, c), s)| (p, c, s));
        par::for_each(threads, chunks, |(p, c, s)| self.fill(p, c, s));

        Ok(RopeTable::from_parts(
            self.layout,
            self.head_dim,
            positions.len(),
            cos,
            sin,
        ))
    }

    /// Fills the cos/sin rows of consecutive tokens.
    fn fill<const A: usize>(&self, positions: &[[f32; A]], cos: &mut [f32], sin: &mut [f32]) {
        let pairs = self.freq.len();
        for ((p, cos), sin) in positions
            .iter()
            .zip(cos.chunks_exact_mut(pairs))
            .zip(sin.chunks_exact_mut(pairs))
        {
            for (((c, s), &axis), &w) in cos
                .iter_mut()
                .zip(sin.iter_mut())
                .zip(&self.axis)
                .zip(&self.freq)
            {
                // The reference multiplies in float32 and takes cos/sin of the product.
                let (sv, cv) = math::sin_cos(p[axis] * w);
                *c = cv;
                *s = sv;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_10000_is_the_correctly_rounded_double() {
        // 4 · ln 10 is exact scaling of the correctly rounded ln 10.
        assert_eq!(LN_10000, 4.0 * core::f64::consts::LN_10);
    }

    #[test]
    fn exp_frequencies_follow_the_power_law() {
        // n = 6 (3D RoPE with d = 16): 10000^(−2j/6), j = 0, 1, 2.
        let f = exp_frequencies(6).unwrap();
        assert_eq!(f.len(), 3);
        for (j, &w) in f.iter().enumerate() {
            let expected = 10000f64.powf(-((2 * j) as f64) / 6.0);
            assert!((w as f64 - expected).abs() <= 4e-7 * expected, "{j}: {w}");
        }
        // Odd n keeps ceil(n/2) frequencies.
        assert_eq!(exp_frequencies(3).unwrap().len(), 2);
    }

    #[test]
    fn pow_frequencies_follow_the_power_law() {
        // d = 64, half 32: 100^(−j/16).
        let f = pow_frequencies(100.0, 32).unwrap();
        assert_eq!(f.len(), 16);
        assert_eq!(f[0], 1.0);
        for (j, &w) in f.iter().enumerate() {
            let expected = 100f64.powf(-(j as f64) / 16.0);
            assert!((w as f64 - expected).abs() <= 4e-7 * expected, "{j}: {w}");
        }
    }
}
