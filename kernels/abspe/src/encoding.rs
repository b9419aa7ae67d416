//! The decoder's bijective absolute position encoding `p = W x + b` and its inverse.

use alloc::vec::Vec;

use unicorrn_tensor::{Mat, MatMut, MatRef, TensorError};

use crate::{AbsPeError, Svd, TORCH_PINVERSE_RCOND};

/// The learnable linear position embedding of the query decoder and its pseudo-inverse.
///
/// `encode(x) = W x + b` maps `c`-dimensional coordinates (`c` = 2 for images, 3 for point
/// clouds) to `R`-dimensional position codes (`R` = 256 in the LARGE model);
/// `decode(p) = W⁺ (p − b)` maps codes back. `W` is stored like a `torch.nn.Linear` weight,
/// `R` rows of `c`. `W⁺` is computed once, here, in f64 and rounded to f32 (the reference
/// recomputes it in f32 at every call; the two differ by ~3e-7 relative).
///
/// Because attention rows sum to one, `A·(W x + b) = W (A·x) + b`: pooling the coordinates
/// first and encoding the pooled `Q × c` result with [`encode`](Self::encode) equals
/// encoding all memory positions and pooling the `N × R` codes, at a fraction of the cost.
#[derive(Clone, Debug, PartialEq)]
pub struct BijectivePosEncoding {
    weight: Mat,
    bias: Vec<f32>,
    pinv: Mat,
    rank: usize,
}

impl BijectivePosEncoding {
    /// Builds the encoding from `weight (R, c)` and `bias (R)`, computing `W⁺`.
    ///
    /// A rank-deficient `W` is accepted (as in the reference); [`is_bijective`] tells.
    ///
    /// [`is_bijective`]: Self::is_bijective
    ///
    /// # Errors
    /// [`AbsPeError::Tensor`] with [`TensorError::Empty`] (`"weight"`), a
    /// [`TensorError::Dim`] (`"bias"`) or [`TensorError::NonFinite`] (`"weight"`, `"bias"`);
    /// [`AbsPeError::Svd`] if the decomposition fails.
    pub fn new(weight: MatRef<'_>, bias: &[f32]) -> Result<Self, AbsPeError> {
        if weight.rows() == 0 || weight.cols() == 0 {
            return Err(TensorError::Empty { tensor: "weight" }.into());
        }
        TensorError::check_dim("bias", "len", weight.rows(), bias.len())?;
        let weight = weight.to_mat();
        TensorError::check_finite("weight", weight.data())?;
        TensorError::check_finite("bias", bias)?;
        let svd = Svd::from_mat(weight.as_ref())?;
        let pinv = svd.pseudo_inverse(TORCH_PINVERSE_RCOND)?;
        // Rounded once to f32; the shape is (c, R) by construction.
        let pinv: Vec<f32> = pinv.iter().map(|&x| x as f32).collect();
        let pinv = Mat::from_vec(pinv, weight.cols(), weight.rows())?;
        // Rank at f32 resolution (`torch.linalg.pinv`'s default tolerance): the singular
        // values below it are rounding noise of an f32 weight.
        let f32_rcond = weight.rows().max(weight.cols()) as f64 * f64::from(f32::EPSILON);
        let rank = svd.rank(f32_rcond);
        Ok(Self {
            weight,
            bias: bias.to_vec(),
            pinv,
            rank,
        })
    }

    /// `c`, the coordinate dimension (columns of `W`).
    pub fn coord_dim(&self) -> usize {
        self.weight.cols()
    }

    /// `R`, the code dimension (rows of `W`).
    pub fn code_dim(&self) -> usize {
        self.weight.rows()
    }

    /// `W (R, c)`.
    pub fn weight(&self) -> MatRef<'_> {
        self.weight.as_ref()
    }

    /// `b (R)`.
    pub fn bias(&self) -> &[f32] {
        &self.bias
    }

    /// `W⁺ (c, R)`.
    pub fn pinv(&self) -> MatRef<'_> {
        self.pinv.as_ref()
    }

    /// Whether `W` has full column rank `c` at f32 resolution (no singular value below
    /// `max(R, c) · f32::EPSILON · s_max`), i.e. whether `decode(encode(x)) = x` holds up to
    /// rounding amplified by the condition number of `W`.
    pub fn is_bijective(&self) -> bool {
        self.rank == self.coord_dim()
    }

    /// `out = coords · Wᵀ + b`: `coords (N, c)` → `out (N, R)`. Each element is accumulated
    /// in f64 and rounded once.
    ///
    /// # Errors
    /// [`TensorError::Dim`] naming `"coords"` or `"output"`; [`TensorError::NonFinite`]
    /// naming `"coords"` (flat row-major index).
    pub fn encode(&self, coords: MatRef<'_>, mut out: MatMut<'_>) -> Result<(), AbsPeError> {
        let (c, r) = (self.coord_dim(), self.code_dim());
        TensorError::check_dim("coords", "cols", c, coords.cols())?;
        TensorError::check_dim("output", "rows", coords.rows(), out.rows())?;
        TensorError::check_dim("output", "cols", r, out.cols())?;
        check_rows_finite("coords", coords)?;
        let w = self.weight.data();
        for (n, x) in coords.iter_rows().enumerate() {
            let row = out.row_mut(n);
            for ((o, wr), &b) in row.iter_mut().zip(w.chunks_exact(c)).zip(&self.bias) {
                let dot: f64 = wr
                    .iter()
                    .zip(x)
                    .map(|(&wi, &xi)| f64::from(wi) * f64::from(xi))
                    .sum();
                *o = (dot + f64::from(b)) as f32;
            }
        }
        Ok(())
    }

    /// `out = (codes − b) · W⁺ᵀ`: `codes (Q, R)` → `out (Q, c)`. The subtraction is done in
    /// f32 as in the reference; the dot products are accumulated in f64 and rounded once.
    ///
    /// # Errors
    /// [`TensorError::Dim`] naming `"codes"` or `"output"`; [`TensorError::NonFinite`]
    /// naming `"codes"` (flat row-major index).
    pub fn decode(&self, codes: MatRef<'_>, mut out: MatMut<'_>) -> Result<(), AbsPeError> {
        let (c, r) = (self.coord_dim(), self.code_dim());
        TensorError::check_dim("codes", "cols", r, codes.cols())?;
        TensorError::check_dim("output", "rows", codes.rows(), out.rows())?;
        TensorError::check_dim("output", "cols", c, out.cols())?;
        check_rows_finite("codes", codes)?;
        let mut centred = alloc::vec![0.0f32; r];
        for (q, p) in codes.iter_rows().enumerate() {
            for ((d, &pi), &b) in centred.iter_mut().zip(p).zip(&self.bias) {
                *d = pi - b;
            }
            for (o, pinv_row) in out
                .row_mut(q)
                .iter_mut()
                .zip(self.pinv.as_ref().iter_rows())
            {
                let dot: f64 = pinv_row
                    .iter()
                    .zip(&centred)
                    .map(|(&a, &d)| f64::from(a) * f64::from(d))
                    .sum();
                *o = dot as f32;
            }
        }
        Ok(())
    }
}

fn check_rows_finite(tensor: &'static str, m: MatRef<'_>) -> Result<(), TensorError> {
    for (i, row) in m.iter_rows().enumerate() {
        if let Some(j) = row.iter().position(|v| !v.is_finite()) {
            return Err(TensorError::NonFinite {
                tensor,
                index: i * m.cols() + j,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encode_then_decode_round_trips() {
        let w = [1.0f32, 0.0, 0.5, 2.0, -1.0, 1.0, 0.0, 3.0];
        let b = [0.1f32, -0.2, 0.3, 0.0];
        let enc = BijectivePosEncoding::new(MatRef::new(&w, 4, 2).unwrap(), &b).unwrap();
        assert!(enc.is_bijective());
        let x = [0.25f32, 0.75, -1.5, 2.0];
        let mut p = Mat::zeros(2, 4);
        enc.encode(MatRef::new(&x, 2, 2).unwrap(), p.as_mut())
            .unwrap();
        // Hand-computed: 0.25·w0 + 0.75·w1 + b.
        assert_eq!(p.row(0), &[0.35, 1.425, 0.8, 2.25]);
        let mut back = Mat::zeros(2, 2);
        enc.decode(p.as_ref(), back.as_mut()).unwrap();
        for (a, b) in back.data().iter().zip(x) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn bad_input_is_named() {
        let w = [1.0f32, 0.0, 0.0, 1.0];
        let wv = MatRef::new(&w, 2, 2).unwrap();
        let err = |e: AbsPeError| match e {
            AbsPeError::Tensor(t) => t,
            other => panic!("unexpected {other:?}"),
        };
        assert_eq!(
            err(BijectivePosEncoding::new(wv, &[0.0]).unwrap_err()),
            TensorError::Dim {
                tensor: "bias",
                dim: "len",
                expected: 2,
                actual: 1
            }
        );
        assert_eq!(
            err(BijectivePosEncoding::new(MatRef::new(&[], 0, 2).unwrap(), &[]).unwrap_err()),
            TensorError::Empty { tensor: "weight" }
        );
        let nan_w = [1.0f32, f32::NAN, 0.0, 1.0];
        assert_eq!(
            err(
                BijectivePosEncoding::new(MatRef::new(&nan_w, 2, 2).unwrap(), &[0.0; 2])
                    .unwrap_err()
            ),
            TensorError::NonFinite {
                tensor: "weight",
                index: 1
            }
        );
        assert_eq!(
            err(BijectivePosEncoding::new(wv, &[0.0, f32::INFINITY]).unwrap_err()),
            TensorError::NonFinite {
                tensor: "bias",
                index: 1
            }
        );
        let enc = BijectivePosEncoding::new(wv, &[0.0; 2]).unwrap();
        let mut out = Mat::zeros(1, 2);
        let x = [0.0f32, 0.0, 0.0];
        assert!(matches!(
            err(enc
                .encode(MatRef::new(&x, 1, 3).unwrap(), out.as_mut())
                .unwrap_err()),
            TensorError::Dim {
                tensor: "coords",
                ..
            }
        ));
        let bad = [0.0f32, f32::NAN];
        assert_eq!(
            err(enc
                .decode(MatRef::new(&bad, 1, 2).unwrap(), out.as_mut())
                .unwrap_err()),
            TensorError::NonFinite {
                tensor: "codes",
                index: 1
            }
        );
        let mut wrong = Mat::zeros(2, 2);
        assert!(matches!(
            err(enc
                .decode(MatRef::new(&x[..2], 1, 2).unwrap(), wrong.as_mut())
                .unwrap_err()),
            TensorError::Dim {
                tensor: "output",
                dim: "rows",
                ..
            }
        ));
    }

    #[test]
    fn rank_deficient_weight_is_accepted_but_not_bijective() {
        let w = [1.0f32, 2.0, 2.0, 4.0, -1.0, -2.0];
        let enc = BijectivePosEncoding::new(MatRef::new(&w, 3, 2).unwrap(), &[0.0; 3]).unwrap();
        assert!(!enc.is_bijective());
    }
}
