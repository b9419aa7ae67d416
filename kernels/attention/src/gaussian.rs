//! Gaussian-kernel attention of the query decoder: logits `−‖q − k‖² / D`, one softmax per
//! (query, head) shared by several value streams.

use alloc::vec::Vec;

use unicorrn_tensor::{MatMut, MatRef, Par};

use crate::logits::Logits;
use crate::stream::{self, Problem};
use crate::{AttentionError, AttentionScratch, Bf16Backend, check, reference};

/// The parameters of Gaussian attention.
///
/// Build it with [`for_head_dim`](Self::for_head_dim) (the model's divisor) or
/// [`new`](Self::new); the fields stay public to read and to change. New parameters may be
/// added (the struct is `#[non_exhaustive]`), so it cannot be written as a literal outside
/// this crate.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct GaussianParams {
    /// Number of heads `H`; `q` and `k` are split into `H` column blocks, and so is each value
    /// stream.
    pub heads: usize,
    /// The divisor `D` in `−‖q − k‖² / D`. The reference uses the head dim itself (not its
    /// square root): 256 in the decoder.
    pub divisor: f32,
    /// Where set, the products `q·kᵀ` and `P·V` (wide value streams) run in bf16 on this
    /// backend with f32 accumulation; `‖k‖²` (of the rounded keys), the softmax, the narrow
    /// streams and the normalisation stay f32. `None` (the default): f32 throughout.
    pub bf16: Option<Bf16Backend>,
}

impl GaussianParams {
    /// `heads` heads and the divisor `D` of `−‖q − k‖² / D`. Nothing is checked here; the
    /// attention calls refuse zero heads and a `D` that is not positive and finite.
    pub fn new(heads: usize, divisor: f32) -> Self {
        Self {
            heads,
            divisor,
            bf16: None,
        }
    }

    /// The model's choice: `D` = the head dim.
    pub fn for_head_dim(heads: usize, head_dim: usize) -> Self {
        Self::new(heads, head_dim as f32)
    }

    /// These parameters with the products in bf16 on `backend` (`None`: f32).
    pub fn with_bf16(self, backend: Option<Bf16Backend>) -> Self {
        Self {
            bf16: backend,
            ..self
        }
    }

    /// The divisor, then the backend, checked (the heads are checked with the shapes).
    fn checked(self) -> Result<check::Params, AttentionError> {
        check::Params::new(self.heads, Logits::gaussian(self.divisor)?, self.bf16)
    }
}

/// Gaussian attention, streaming: for every query `i` and head `h`,
/// `w_ij = softmax_j(−‖q_ih − k_jh‖² / D)` and, for every value stream `s`,
/// `outputs[s]_ih = Σ_j w_ij · values[s]_jh`.
///
/// * `q (Nq × H·dh)`, `k (Nk × H·dh)`: head `h` is the columns `h·dh .. (h+1)·dh`. Either
///   may be a column block of a wider matrix (row stride > cols).
/// * `values[s] (Nk × W_s)`, `outputs[s] (Nq × W_s)`: each stream is split into `H` blocks of
///   `W_s / H` columns the same way, and head `h`'s result goes to the same columns of the
///   output. The decoder passes three streams (appearance 256, position 256, raw
///   coordinates 4) with one head.
///
/// Keys are visited in blocks with an online softmax (see [`AttentionScratch`] for the
/// blocks and the memory); the logits come from the GEMM form
/// `2 q·k − ‖k‖² (− ‖q‖²)`, in which the per-query `−‖q‖²` is dropped because the softmax
/// cancels it. `‖k‖²` is computed once per key and head per call. With `Par::Threads(n)` (and
/// the `std` feature) the query blocks are split over up to `n` scoped threads, each with its
/// own part of `scratch`.
///
/// Results equal [`gaussian_attention_reference`] up to rounding; the GEMM form loses
/// relative precision to cancellation when `‖q‖², ‖k‖² ≫ ‖q − k‖²` (as the reference
/// implementation's augmented-vector form does).
///
/// # Errors
/// See [`AttentionError`]: no heads, widths not divisible by `heads`, mismatched dims (named
/// `query`, `key`, `value stream s`, `output stream s`), no keys, a divisor that is not
/// positive and finite, NaN/Inf in any input, or inputs above the overflow bounds
/// ([`MAX_ROW_SQUARED_NORM`](crate::MAX_ROW_SQUARED_NORM)). On error the outputs are
/// untouched. On success every output element is finite.
pub fn gaussian_attention(
    q: MatRef<'_>,
    k: MatRef<'_>,
    values: &[MatRef<'_>],
    outputs: &mut [MatMut<'_>],
    params: GaussianParams,
    scratch: &mut AttentionScratch,
    par: Par,
) -> Result<(), AttentionError> {
    let problem = Problem::checked(q, k, values, outputs, params.checked()?)?;
    stream::attend(&problem, outputs, scratch, par)
}

/// The keys and value streams of many [`gaussian_attention`] calls, validated and prepared
/// once — `‖k‖²`, the keys and values packed for the GEMM kernel, narrow streams
/// transposed — into an [`AttentionScratch`]: one decoder layer's memory, met by every chunk
/// of its queries. [`attend`](Self::attend) then does only the work that depends on the
/// queries, with the same results as [`gaussian_attention`] on the same inputs, bit for bit.
///
/// The preparation lives in the scratch it was made with: pass that scratch to every
/// `attend`. Preparing other keys in it (or calling [`gaussian_attention`] with it) makes
/// this memory stale, and `attend` refuses it ([`AttentionError::StaleMemory`]).
///
/// ```
/// use unicorrn_attention::{AttentionScratch, GaussianMemory, GaussianParams};
/// use unicorrn_tensor::{Mat, Par};
///
/// let (k, v) = (Mat::zeros(6, 8), Mat::zeros(6, 8));
/// let mut scratch = AttentionScratch::new();
/// let params = GaussianParams::for_head_dim(1, 8);
/// let memory = GaussianMemory::prepare(k.as_ref(), &[v.as_ref()], params, &mut scratch, Par::Seq)?;
/// for chunk in 0..3 {
///     let q = Mat::zeros(4, 8);
///     let mut out = Mat::zeros(4, 8);
///     memory.attend(q.as_ref(), &mut [out.as_mut()], &mut scratch, Par::Seq)?;
/// }
/// # Ok::<(), unicorrn_attention::AttentionError>(())
/// ```
#[derive(Clone, Debug)]
pub struct GaussianMemory<'a> {
    k: MatRef<'a>,
    values: Vec<MatRef<'a>>,
    logits: Logits,
    plan: check::Plan,
    bf16: Option<Bf16Backend>,
    id: stream::MemoryId,
}

impl<'a> GaussianMemory<'a> {
    /// Validates `k (Nk × H·dh)` and `values[s] (Nk × W_s)` as [`gaussian_attention`]
    /// does and prepares them in `scratch`, on up to `par` threads.
    ///
    /// # Errors
    /// As [`gaussian_attention`], for the keys, the values and the parameters.
    pub fn prepare(
        k: MatRef<'a>,
        values: &[MatRef<'a>],
        params: GaussianParams,
        scratch: &mut AttentionScratch,
        par: Par,
    ) -> Result<Self, AttentionError> {
        let params = params.checked()?;
        let plan = check::check_memory(k, values, params.heads)?;
        let values = values.to_vec();
        let memory = stream::Memory {
            k,
            values: &values,
            plan,
            logits: params.logits,
            bf16: params.bf16,
        };
        let id = stream::prepare_memory(&memory, scratch, par)?;
        Ok(Self {
            k,
            values,
            logits: params.logits,
            plan,
            bf16: params.bf16,
            id,
        })
    }

    /// Number of keys.
    pub fn keys(&self) -> usize {
        self.plan.keys
    }

    /// For every query `i` of `q (Nq × H·dh)` and head `h`, the softmax over this memory's
    /// keys and, per value stream `s`, `outputs[s] (Nq × W_s)` = the weighted sum of its
    /// values, as [`gaussian_attention`].
    ///
    /// # Errors
    /// [`AttentionError::StaleMemory`] if `scratch` is not the one this memory was prepared
    /// in, or was prepared again since; otherwise as [`gaussian_attention`], for the queries
    /// and the outputs. On error the outputs are untouched.
    pub fn attend(
        &self,
        q: MatRef<'_>,
        outputs: &mut [MatMut<'_>],
        scratch: &mut AttentionScratch,
        par: Par,
    ) -> Result<(), AttentionError> {
        let plan = check::check_queries(q, outputs, &self.values, self.plan)?;
        let problem = Problem {
            q,
            k: self.k,
            values: &self.values,
            plan,
            logits: self.logits,
            bf16: self.bf16,
        };
        stream::attend_prepared(&problem, outputs, scratch, self.id, par)
    }
}

/// The reference twin of [`gaussian_attention`]: every logit `−‖q − k‖² / D` from the
/// differences, a full softmax over all keys per (query, head), then the weighted sums.
/// Allocates one `Nk` vector; `O(Nq · Nk · (dh + Σ W_s / H))` operations on one thread.
///
/// # Errors
/// As [`gaussian_attention`].
pub fn gaussian_attention_reference(
    q: MatRef<'_>,
    k: MatRef<'_>,
    values: &[MatRef<'_>],
    outputs: &mut [MatMut<'_>],
    params: GaussianParams,
) -> Result<(), AttentionError> {
    let problem = Problem::checked(q, k, values, outputs, params.checked()?)?;
    reference::attend(&problem, outputs);
    Ok(())
}

#[cfg(test)]
mod tests {
    use alloc::string::ToString;

    use unicorrn_tensor::{Mat, math};

    use super::*;
    use crate::Operand;

    fn mat(rows: usize, cols: usize, data: &[f32]) -> Mat {
        Mat::from_vec(data.to_vec(), rows, cols).unwrap()
    }

    /// Runs both implementations on one value stream and returns (streaming, reference).
    fn both(q: &Mat, k: &Mat, v: &Mat, params: GaussianParams) -> (Mat, Mat) {
        let mut fast = Mat::zeros(q.rows(), v.cols());
        let mut slow = Mat::zeros(q.rows(), v.cols());
        let mut scratch = AttentionScratch::with_block_sizes(2, 2).unwrap();
        one_stream(q, k, v, &mut fast, params, &mut scratch, Par::Seq).unwrap();
        gaussian_attention_reference(
            q.as_ref(),
            k.as_ref(),
            &[v.as_ref()],
            &mut [slow.as_mut()],
            params,
        )
        .unwrap();
        (fast, slow)
    }

    #[test]
    fn two_keys_by_hand() {
        // q = (0, 0); k0 = (1, 0), k1 = (0, 2); D = 2: logits −1/2 and −2, so
        // w0 = 1 / (1 + e^{−3/2}).
        let q = mat(1, 2, &[0.0, 0.0]);
        let k = mat(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let v = mat(2, 1, &[10.0, 20.0]);
        let w0 = 1.0 / (1.0 + math::exp(-1.5));
        let expected = 10.0 * w0 + 20.0 * (1.0 - w0);
        let params = GaussianParams::new(1, 2.0);
        let (fast, slow) = both(&q, &k, &v, params);
        assert!((fast.data()[0] - expected).abs() < 1e-5, "{fast:?}");
        assert!((slow.data()[0] - expected).abs() < 1e-5, "{slow:?}");
    }

    #[test]
    fn narrow_kernel_picks_the_coinciding_key() {
        // Five keys on a line, the query sits on key 3; with a tiny divisor every other
        // key's weight underflows to zero.
        let k = mat(5, 1, &[0.0, 1.0, 2.0, 3.0, 4.0]);
        let q = mat(1, 1, &[3.0]);
        let v = mat(5, 2, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        let params = GaussianParams::new(1, 1e-3);
        let (fast, slow) = both(&q, &k, &v, params);
        assert_eq!(fast.data(), &[6.0, 7.0]);
        assert_eq!(slow.data(), &[6.0, 7.0]);
    }

    #[test]
    fn heads_use_their_own_columns() {
        // Head 0 sees key 0 as the match, head 1 sees key 1; the value stream (width 2) is
        // split into one column per head.
        let q = mat(1, 2, &[0.0, 5.0]);
        let k = mat(2, 2, &[0.0, 0.0, 9.0, 5.0]);
        let v = mat(2, 2, &[1.0, 2.0, 3.0, 4.0]);
        let params = GaussianParams::new(2, 0.01);
        let (fast, slow) = both(&q, &k, &v, params);
        assert_eq!(fast.data(), &[1.0, 4.0]);
        assert_eq!(slow.data(), &[1.0, 4.0]);
    }

    #[test]
    fn errors_name_the_argument() {
        let q = Mat::zeros(3, 4);
        let k = Mat::zeros(5, 4);
        let v = Mat::zeros(5, 6);
        let gm = Mat::zeros(5, 3);
        let mut o = Mat::zeros(3, 6);
        let mut o_gm = Mat::zeros(3, 3);
        let mut scratch = AttentionScratch::new();
        let params = GaussianParams::for_head_dim(2, 2);
        let mut run = |q: &Mat, k: &Mat, vs: &[MatRef<'_>], os: &mut [MatMut<'_>], p| {
            gaussian_attention(q.as_ref(), k.as_ref(), vs, os, p, &mut scratch, Par::Seq)
        };
        // A 3-wide stream cannot be split over 2 heads.
        let err = run(
            &q,
            &k,
            &[v.as_ref(), gm.as_ref()],
            &mut [o.as_mut(), o_gm.as_mut()],
            params,
        )
        .unwrap_err();
        assert_eq!(
            err,
            AttentionError::NotDivisible {
                operand: Operand::Value(1),
                cols: 3,
                heads: 2
            }
        );
        assert!(err.to_string().contains("value stream 1"), "{err}");
        let err = run(&q, &k, &[v.as_ref()], &mut [o_gm.as_mut()], params).unwrap_err();
        assert!(matches!(
            err,
            AttentionError::Dim {
                operand: Operand::Output(0),
                dim: "cols",
                ..
            }
        ));
        let err = run(&q, &k, &[v.as_ref()], &mut [], params).unwrap_err();
        assert!(matches!(err, AttentionError::StreamCount { .. }));
        let no_heads = GaussianParams::new(0, 1.0);
        let err = run(&q, &k, &[v.as_ref()], &mut [o.as_mut()], no_heads).unwrap_err();
        assert_eq!(err, AttentionError::NoHeads);
        for divisor in [0.0, -1.0, f32::NAN, f32::INFINITY, 1e-40] {
            let bad = GaussianParams::new(2, divisor);
            let err = run(&q, &k, &[v.as_ref()], &mut [o.as_mut()], bad).unwrap_err();
            assert!(
                matches!(
                    err,
                    AttentionError::Parameter {
                        name: "divisor",
                        ..
                    }
                ),
                "{divisor}: {err}"
            );
        }
        let no_keys = Mat::zeros(0, 4);
        let v0 = Mat::zeros(0, 6);
        let err = run(&q, &no_keys, &[v0.as_ref()], &mut [o.as_mut()], params).unwrap_err();
        assert_eq!(err, AttentionError::NoKeys);
        let narrow_k = Mat::zeros(5, 2);
        let err = run(&q, &narrow_k, &[v.as_ref()], &mut [o.as_mut()], params).unwrap_err();
        assert!(matches!(
            err,
            AttentionError::Dim {
                operand: Operand::Key,
                ..
            }
        ));
        let short_v = Mat::zeros(4, 6);
        let err = run(&q, &k, &[short_v.as_ref()], &mut [o.as_mut()], params).unwrap_err();
        assert!(matches!(
            err,
            AttentionError::Dim {
                operand: Operand::Value(0),
                dim: "rows",
                ..
            }
        ));
    }

    #[test]
    fn bad_numbers_are_refused_and_outputs_untouched() {
        let q = Mat::zeros(2, 2);
        let v = Mat::zeros(3, 1);
        let mut scratch = AttentionScratch::new();
        let params = GaussianParams::for_head_dim(1, 2);
        let mut k = Mat::zeros(3, 2);
        k.row_mut(2)[1] = f32::NAN;
        let mut o = Mat::from_vec(alloc::vec![7.0; 2], 2, 1).unwrap();
        let err = one_stream(&q, &k, &v, &mut o, params, &mut scratch, Par::Seq).unwrap_err();
        assert_eq!(
            err,
            AttentionError::NonFinite {
                operand: Operand::Key,
                row: 2,
                col: 1
            }
        );
        assert_eq!(o.data(), &[7.0, 7.0]);
        k.row_mut(2)[1] = 1e30;
        let err = refused_by_reference(&q, &k, &v, &mut o, params);
        assert!(matches!(
            err,
            AttentionError::TooLarge {
                operand: Operand::Key,
                row: 2,
                ..
            }
        ));
        let k = Mat::zeros(3, 2);
        let mut v = Mat::zeros(3, 1);
        v.row_mut(1)[0] = f32::NEG_INFINITY;
        let err = refused_by_reference(&q, &k, &v, &mut o, params);
        assert!(matches!(
            err,
            AttentionError::NonFinite {
                operand: Operand::Value(0),
                row: 1,
                col: 0
            }
        ));
    }

    #[test]
    fn zero_queries_and_zero_width_streams_are_fine_zero_head_dim_is_not() {
        let q = Mat::zeros(0, 4);
        let k = Mat::zeros(3, 4);
        let v = Mat::zeros(3, 0);
        let mut o = Mat::zeros(0, 0);
        let mut scratch = AttentionScratch::new();
        let params = GaussianParams::for_head_dim(2, 2);
        one_stream(&q, &k, &v, &mut o, params, &mut scratch, Par::threads(2)).unwrap();
        // Zero-width query and key rows are refused: a head needs a dimension.
        let q = Mat::zeros(2, 0);
        let k = Mat::zeros(4, 0);
        let v = Mat::zeros(4, 1);
        let mut o = Mat::zeros(2, 1);
        let err = refused_by_reference(&q, &k, &v, &mut o, GaussianParams::for_head_dim(1, 1));
        assert_eq!(err, AttentionError::ZeroHeadDim);
    }

    /// The streaming attention on one value stream.
    fn one_stream(
        q: &Mat,
        k: &Mat,
        v: &Mat,
        o: &mut Mat,
        params: GaussianParams,
        scratch: &mut AttentionScratch,
        par: Par,
    ) -> Result<(), AttentionError> {
        gaussian_attention(
            q.as_ref(),
            k.as_ref(),
            &[v.as_ref()],
            &mut [o.as_mut()],
            params,
            scratch,
            par,
        )
    }

    /// The reference's error for one value stream (the test expects a refusal).
    fn refused_by_reference(
        q: &Mat,
        k: &Mat,
        v: &Mat,
        o: &mut Mat,
        params: GaussianParams,
    ) -> AttentionError {
        gaussian_attention_reference(
            q.as_ref(),
            k.as_ref(),
            &[v.as_ref()],
            &mut [o.as_mut()],
            params,
        )
        .expect_err("the reference refuses these operands")
    }

    fn filled(rows: usize, cols: usize, seed: u32) -> Mat {
        Mat::pseudo_random(rows, cols, seed)
    }

    /// A prepared memory met by query chunks gives, chunk by chunk, exactly what one call
    /// over all the queries gives: wide and narrow streams, one and two threads, one key
    /// block and several.
    #[test]
    fn prepared_memory_matches_one_call_bit_for_bit() {
        let (nq, nk, heads) = (37, 50, 2);
        let q = filled(nq, 8, 1);
        let k = filled(nk, 8, 2);
        let (wide, narrow) = (filled(nk, 64, 3), filled(nk, 6, 4));
        let values = [wide.as_ref(), narrow.as_ref()];
        let params = GaussianParams::for_head_dim(heads, 4);
        for (blocks, par) in [
            ((8, 16), Par::Seq),
            ((8, 16), Par::threads(2)),
            ((64, 2048), Par::Seq),
        ] {
            let mut scratch = AttentionScratch::with_block_sizes(blocks.0, blocks.1).unwrap();
            let (mut wide_one, mut narrow_one) = (Mat::zeros(nq, 64), Mat::zeros(nq, 6));
            gaussian_attention(
                q.as_ref(),
                k.as_ref(),
                &values,
                &mut [wide_one.as_mut(), narrow_one.as_mut()],
                params,
                &mut scratch,
                par,
            )
            .unwrap();
            let memory =
                GaussianMemory::prepare(k.as_ref(), &values, params, &mut scratch, par).unwrap();
            assert_eq!(memory.keys(), nk);
            let (mut wide_chunks, mut narrow_chunks) = (Mat::zeros(nq, 64), Mat::zeros(nq, 6));
            for start in (0..nq).step_by(10) {
                let c = 10.min(nq - start);
                let (mut wide_all, mut narrow_all) = (wide_chunks.as_mut(), narrow_chunks.as_mut());
                let mut outs = [
                    wide_all.row_block_mut(start, c).unwrap(),
                    narrow_all.row_block_mut(start, c).unwrap(),
                ];
                let chunk = q.as_ref().row_block(start, c).unwrap();
                memory.attend(chunk, &mut outs, &mut scratch, par).unwrap();
            }
            assert_eq!(wide_chunks.data(), wide_one.data(), "{blocks:?} {par:?}");
            assert_eq!(
                narrow_chunks.data(),
                narrow_one.data(),
                "{blocks:?} {par:?}"
            );
        }
    }

    /// A memory is refused by a scratch that holds another one, and bad queries are refused
    /// by name with the outputs untouched.
    #[test]
    fn stale_memories_and_bad_queries_are_refused() {
        let (q, k, v) = (filled(3, 4, 1), filled(5, 4, 2), filled(5, 2, 3));
        let params = GaussianParams::for_head_dim(1, 4);
        let mut scratch = AttentionScratch::new();
        let mut other = AttentionScratch::new();
        let memory =
            GaussianMemory::prepare(k.as_ref(), &[v.as_ref()], params, &mut scratch, Par::Seq)
                .unwrap();
        let mut out = Mat::zeros(3, 2);
        let mut attend = |scratch: &mut AttentionScratch, q: &Mat| {
            memory.attend(q.as_ref(), &mut [out.as_mut()], scratch, Par::Seq)
        };
        assert_eq!(attend(&mut other, &q), Err(AttentionError::StaleMemory));
        assert!(attend(&mut scratch, &q).is_ok());
        let mut bad = q.clone();
        bad.as_mut().row_mut(1)[2] = f32::NAN;
        assert!(matches!(
            attend(&mut scratch, &bad),
            Err(AttentionError::NonFinite {
                operand: Operand::Query,
                row: 1,
                col: 2
            })
        ));
        let wide = filled(3, 6, 4);
        assert!(matches!(
            attend(&mut scratch, &wide),
            Err(AttentionError::Dim {
                operand: Operand::Query,
                ..
            })
        ));
        // Another call on the same scratch replaces its preparation.
        gaussian_attention(
            q.as_ref(),
            k.as_ref(),
            &[v.as_ref()],
            &mut [Mat::zeros(3, 2).as_mut()],
            params,
            &mut scratch,
            Par::Seq,
        )
        .unwrap();
        let before = out.clone();
        let stale = memory.attend(q.as_ref(), &mut [out.as_mut()], &mut scratch, Par::Seq);
        assert_eq!(stale, Err(AttentionError::StaleMemory));
        assert_eq!(out.data(), before.data());
        // Bad keys are refused at preparation.
        let mut bad_k = k.clone();
        bad_k.as_mut().row_mut(4)[0] = f32::INFINITY;
        let err = GaussianMemory::prepare(
            bad_k.as_ref(),
            &[v.as_ref()],
            params,
            &mut scratch,
            Par::Seq,
        )
        .unwrap_err();
        assert!(matches!(
            err,
            AttentionError::NonFinite {
                operand: Operand::Key,
                row: 4,
                col: 0
            }
        ));
    }
}
