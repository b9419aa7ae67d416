//! Standard scaled-dot-product attention `softmax(q kᵀ · scale) v`, multi-head.

use unicorrn_tensor::{MatMut, MatRef, Par, math};

use crate::logits::Logits;
use crate::stream::{self, Problem};
use crate::{AttentionError, AttentionScratch, Bf16Backend, check, reference};

/// The parameters of scaled-dot-product attention.
///
/// Build it with [`for_head_dim`](Self::for_head_dim) (the usual `head_dim^-1/2`) or
/// [`new`](Self::new); the fields stay public to read and to change. New parameters may be
/// added (the struct is `#[non_exhaustive]`), so it cannot be written as a literal outside
/// this crate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct SdpaParams {
    /// Number of heads `H`.
    pub heads: usize,
    /// The factor applied to `q·k` before the softmax.
    pub scale: f32,
    /// Where set, the products `q·kᵀ` and `P·V` run in bf16 on this backend with f32
    /// accumulation; the softmax and the normalisation stay f32. `None` (the default): f32
    /// throughout.
    pub bf16: Option<Bf16Backend>,
}

impl SdpaParams {
    /// `heads` heads and the factor `scale` applied to `q·k`. Nothing is checked here; the
    /// attention calls refuse zero heads and a non-finite `scale`.
    pub fn new(heads: usize, scale: f32) -> Self {
        Self {
            heads,
            scale,
            bf16: None,
        }
    }

    /// The model's choice (and xFormers' default): `scale = head_dim^-1/2`.
    pub fn for_head_dim(heads: usize, head_dim: usize) -> Self {
        Self::new(heads, 1.0 / math::sqrt(head_dim as f32))
    }

    /// These parameters with the products in bf16 on `backend` (`None`: f32).
    pub fn with_bf16(self, backend: Option<Bf16Backend>) -> Self {
        Self {
            bf16: backend,
            ..self
        }
    }

    /// The scale, then the backend, checked (the heads are checked with the shapes).
    fn checked(self) -> Result<check::Params, AttentionError> {
        check::Params::new(self.heads, Logits::scaled_dot(self.scale)?, self.bf16)
    }
}

/// Multi-head SDPA, streaming: `out_ih = Σ_j softmax_j(q_ih · k_jh · scale) v_jh`.
///
/// `q (Nq × H·dh)`, `k (Nk × H·dh)`, `v (Nk × H·dv)`, `out (Nq × H·dv)`; head `h` is the
/// column block `h·dh .. (h+1)·dh` of `q` and `k` and `h·dv .. (h+1)·dv` of `v` and `out`,
/// i.e. heads concatenated in head order, as the ViT (16 × 64), PTv3 (head 16) and fusion
/// (head 48) blocks use. `q`, `k` and `v` may be column blocks of one fused `qkv` matrix.
/// The same streaming kernel as [`gaussian_attention`](crate::gaussian_attention), with
/// the logit block `q_block · k_blockᵀ · scale`.
///
/// # Errors
/// As [`gaussian_attention`](crate::gaussian_attention), with `v` named `value stream 0`,
/// `out` named `output stream 0`, and a non-finite `scale` refused.
pub fn sdpa(
    q: MatRef<'_>,
    k: MatRef<'_>,
    v: MatRef<'_>,
    out: MatMut<'_>,
    params: SdpaParams,
    scratch: &mut AttentionScratch,
    par: Par,
) -> Result<(), AttentionError> {
    let values = [v];
    let mut outputs = [out];
    let problem = Problem::checked(q, k, &values, &outputs, params.checked()?)?;
    stream::attend(&problem, &mut outputs, scratch, par)
}

/// The reference twin of [`sdpa`]: a full softmax over all keys per (query, head).
///
/// # Errors
/// As [`sdpa`].
pub fn sdpa_reference(
    q: MatRef<'_>,
    k: MatRef<'_>,
    v: MatRef<'_>,
    out: MatMut<'_>,
    params: SdpaParams,
) -> Result<(), AttentionError> {
    let values = [v];
    let mut outputs = [out];
    let problem = Problem::checked(q, k, &values, &outputs, params.checked()?)?;
    reference::attend(&problem, &mut outputs);
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use unicorrn_tensor::{Mat, math};

    use super::*;
    use crate::Operand;

    /// [`sdpa`] (on one thread, in `scratch`) and [`sdpa_reference`] on the same operands:
    /// (streaming, reference) outputs.
    pub(crate) fn both(
        q: &Mat,
        k: &Mat,
        v: &Mat,
        params: SdpaParams,
        scratch: &mut AttentionScratch,
    ) -> (Mat, Mat) {
        let mut fast = Mat::zeros(q.rows(), v.cols());
        let mut slow = Mat::zeros(q.rows(), v.cols());
        sdpa(
            q.as_ref(),
            k.as_ref(),
            v.as_ref(),
            fast.as_mut(),
            params,
            scratch,
            Par::Seq,
        )
        .unwrap();
        sdpa_reference(q.as_ref(), k.as_ref(), v.as_ref(), slow.as_mut(), params).unwrap();
        (fast, slow)
    }

    #[test]
    fn weights_by_hand() {
        // Logits q·k·scale = 0 and ln 3, so the weights are 1/4 and 3/4.
        let ln3 = math::ln(3.0);
        let q = Mat::from_vec(alloc::vec![1.0, 0.0], 1, 2).unwrap();
        let k = Mat::from_vec(alloc::vec![0.0, 1.0, 2.0 * ln3, 0.0], 2, 2).unwrap();
        let v = Mat::from_vec(alloc::vec![4.0, -8.0, 8.0, 4.0], 2, 2).unwrap();
        let params = SdpaParams::new(1, 0.5);
        let expected = [4.0 * 0.25 + 8.0 * 0.75, -8.0 * 0.25 + 4.0 * 0.75];
        let mut scratch = AttentionScratch::with_block_sizes(1, 1).unwrap();
        let (fast, slow) = both(&q, &k, &v, params, &mut scratch);
        for (got, want) in fast.data().iter().zip(&expected) {
            assert!((got - want).abs() < 1e-5, "{fast:?}");
        }
        for (got, want) in slow.data().iter().zip(&expected) {
            assert!((got - want).abs() < 1e-5, "{slow:?}");
        }
    }

    #[test]
    fn default_scale_is_inverse_sqrt_head_dim() {
        assert_eq!(SdpaParams::for_head_dim(16, 64).scale, 0.125);
        assert_eq!(SdpaParams::for_head_dim(2, 16).scale, 0.25);
    }

    #[test]
    fn errors_name_the_argument() {
        let q = Mat::zeros(2, 6);
        let k = Mat::zeros(3, 6);
        let v = Mat::zeros(3, 4);
        let mut out = Mat::zeros(3, 4);
        let err = sdpa_reference(
            q.as_ref(),
            k.as_ref(),
            v.as_ref(),
            out.as_mut(),
            SdpaParams::for_head_dim(2, 3),
        )
        .unwrap_err();
        assert!(matches!(
            err,
            AttentionError::Dim {
                operand: Operand::Output(0),
                dim: "rows",
                expected: 2,
                actual: 3
            }
        ));
        let mut out = Mat::zeros(2, 4);
        let err = sdpa(
            q.as_ref(),
            k.as_ref(),
            v.as_ref(),
            out.as_mut(),
            SdpaParams::for_head_dim(4, 3),
            &mut AttentionScratch::new(),
            Par::Seq,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            AttentionError::NotDivisible {
                operand: Operand::Query,
                cols: 6,
                heads: 4
            }
        ));
        let bad = SdpaParams::new(2, f32::INFINITY);
        let err =
            sdpa_reference(q.as_ref(), k.as_ref(), v.as_ref(), out.as_mut(), bad).unwrap_err();
        assert!(matches!(
            err,
            AttentionError::Parameter { name: "scale", .. }
        ));
    }
}
