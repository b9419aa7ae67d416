//! Properties of both attention kinds: the streaming kernels against their reference twins,
//! and invariants of attention itself.

use proptest::collection::vec;
use proptest::prelude::*;
use unicorrn_attention::{
    AttentionScratch, GaussianParams, SdpaParams, gaussian_attention, gaussian_attention_reference,
    sdpa, sdpa_reference,
};
use unicorrn_tensor::{Mat, MatMut, MatRef, Par};

/// One random attention problem.
#[derive(Clone, Debug)]
struct Case {
    heads: usize,
    head_dim: usize,
    q: Mat,
    k: Mat,
    /// Value streams, each `keys × heads·w` for some `w ≥ 0`.
    values: Vec<Mat>,
    query_block: usize,
    key_block: usize,
}

impl Case {
    fn values(&self) -> Vec<MatRef<'_>> {
        self.values.iter().map(Mat::as_ref).collect()
    }

    fn outputs(&self) -> Vec<Mat> {
        self.values
            .iter()
            .map(|v| Mat::zeros(self.q.rows(), v.cols()))
            .collect()
    }

    fn scratch(&self) -> AttentionScratch {
        AttentionScratch::with_block_sizes(self.query_block, self.key_block).expect("blocks ≥ 1")
    }

    /// Largest `|v|` over all streams.
    fn value_scale(&self) -> f32 {
        self.values
            .iter()
            .flat_map(|v| v.data())
            .fold(0.0f32, |m, x| m.max(x.abs()))
    }
}

fn mat(rows: usize, cols: usize, data: Vec<f32>) -> Mat {
    Mat::from_vec(data, rows, cols).expect("rows × cols elements")
}

/// Random problems with up to `max_q` queries and `max_k` keys, entries in `±range`, and
/// small blocks so that every size has several blocks and ragged tails.
fn case(max_q: usize, max_k: usize, range: f32) -> impl Strategy<Value = Case> {
    (
        1..=3usize,
        1..=5usize,
        1..=max_q,
        1..=max_k,
        vec(0..=3usize, 1..=3),
        1..=6usize,
        1..=7usize,
    )
        .prop_flat_map(move |(heads, head_dim, nq, nk, widths, qb, kb)| {
            let streams: Vec<_> = widths
                .into_iter()
                .map(|w| vec(-range..range, nk * heads * w).prop_map(move |d| (d, heads * w)))
                .collect();
            (
                vec(-range..range, nq * heads * head_dim),
                vec(-range..range, nk * heads * head_dim),
                streams,
            )
                .prop_map(move |(q, k, streams)| Case {
                    heads,
                    head_dim,
                    q: mat(nq, heads * head_dim, q),
                    k: mat(nk, heads * head_dim, k),
                    values: streams.into_iter().map(|(d, w)| mat(nk, w, d)).collect(),
                    query_block: qb,
                    key_block: kb,
                })
        })
}

fn gaussian_streaming(c: &Case, divisor: f32, par: Par) -> Vec<Mat> {
    let mut outs = c.outputs();
    let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
    let params = GaussianParams::new(c.heads, divisor);
    let mut scratch = c.scratch();
    gaussian_attention(
        c.q.as_ref(),
        c.k.as_ref(),
        &c.values(),
        &mut views,
        params,
        &mut scratch,
        par,
    )
    .expect("a valid problem");
    outs
}

fn gaussian_reference(c: &Case, divisor: f32) -> Vec<Mat> {
    let mut outs = c.outputs();
    let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
    let params = GaussianParams::new(c.heads, divisor);
    gaussian_attention_reference(c.q.as_ref(), c.k.as_ref(), &c.values(), &mut views, params)
        .expect("a valid problem");
    outs
}

/// `max ‖row‖²` of `m`.
fn max_sq_norm(m: &Mat) -> f32 {
    (0..m.rows())
        .map(|i| m.row(i).iter().map(|x| x * x).sum::<f32>())
        .fold(0.0, f32::max)
}

/// Rounding budget of a softmax-weighted average: a dot product over `head_dim` terms whose
/// logits reach `logit_scale` in magnitude is off by about `head_dim · ε · logit_scale`, a
/// logit error `δ` moves the average by at most `2δ · max|v|`, and the weighted sum over
/// `keys` terms adds `keys · ε · max|v|`.
fn tolerance(logit_scale: f32, value_scale: f32, head_dim: usize, keys: usize) -> f32 {
    let terms = (head_dim + 2) as f32 * (1.0 + logit_scale) + keys as f32;
    f32::EPSILON * (1.0 + value_scale) * terms
}

fn gaussian_tolerance(c: &Case, divisor: f32) -> f32 {
    let logit_scale = 2.0 * (max_sq_norm(&c.q) + max_sq_norm(&c.k)) / divisor;
    tolerance(logit_scale, c.value_scale(), c.head_dim, c.k.rows())
}

fn assert_close(a: &[Mat], b: &[Mat], tol: f32) -> Result<(), TestCaseError> {
    for (s, (x, y)) in a.iter().zip(b).enumerate() {
        for (i, (p, q)) in x.data().iter().zip(y.data()).enumerate() {
            prop_assert!(
                (p - q).abs() <= tol,
                "stream {s}, element {i}: {p} vs {q} (tolerance {tol})"
            );
        }
    }
    Ok(())
}

fn divisor_for(c: &Case, factor: f32) -> f32 {
    factor * c.head_dim.max(1) as f32
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn gaussian_streaming_matches_reference(c in case(20, 24, 2.0), f in 0.25f32..4.0) {
        let d = divisor_for(&c, f);
        let fast = gaussian_streaming(&c, d, Par::Seq);
        let slow = gaussian_reference(&c, d);
        assert_close(&fast, &slow, gaussian_tolerance(&c, d))?;
    }

    #[test]
    fn one_key_returns_its_value(c in case(12, 1, 3.0), f in 0.25f32..4.0) {
        // A softmax over one key is exactly 1, whatever the logit.
        let d = divisor_for(&c, f);
        for outs in [gaussian_streaming(&c, d, Par::Seq), gaussian_reference(&c, d)] {
            for (out, v) in outs.iter().zip(&c.values) {
                for i in 0..out.rows() {
                    prop_assert_eq!(out.row(i), v.row(0));
                }
            }
        }
    }

    #[test]
    fn weights_sum_to_one(c in case(16, 20, 100.0), f in 0.01f32..4.0) {
        // A stream of ones comes out as ones, even with logits in the thousands.
        let d = divisor_for(&c, f);
        let mut c = c;
        let width = c.heads * 2;
        c.values = vec![mat(c.k.rows(), width, vec![1.0; c.k.rows() * width])];
        for outs in [gaussian_streaming(&c, d, Par::threads(2)), gaussian_reference(&c, d)] {
            for x in outs[0].data() {
                prop_assert!((x - 1.0).abs() <= 8.0 * f32::EPSILON * c.k.rows() as f32, "{x}");
            }
        }
    }

    #[test]
    fn gaussian_depends_only_on_differences(
        c in case(12, 16, 2.0),
        shift in vec(-3.0f32..3.0, 15),
        f in 0.5f32..4.0,
    ) {
        // −‖(q + t) − (k + t)‖² = −‖q − k‖²: translating queries and keys together changes
        // nothing (up to the cancellation of the GEMM form on the longer vectors).
        let d = divisor_for(&c, f);
        let mut moved = c.clone();
        let cols = c.q.cols();
        for m in [&mut moved.q, &mut moved.k] {
            for i in 0..m.rows() {
                for (x, t) in m.row_mut(i).iter_mut().zip(&shift[..cols]) {
                    *x += t;
                }
            }
        }
        let before = gaussian_streaming(&c, d, Par::Seq);
        let after = gaussian_streaming(&moved, d, Par::Seq);
        assert_close(&before, &after, gaussian_tolerance(&moved, d))?;
    }

    #[test]
    fn extreme_logits_give_finite_convex_averages(
        c in case(10, 14, 1e4),
        d in prop_oneof![Just(1e-3f32), 1.0f32..300.0],
        scale in prop_oneof![Just(1e3f32), -1e3f32..1e3],
    ) {
        // |q|, |k| up to 1e4, so logits reach ~−1e11. Every output must be finite and,
        // being a weighted average, lie between the smallest and largest value of its column.
        let params = SdpaParams::new(c.heads, scale);
        let mut checks = vec![gaussian_streaming(&c, d, Par::Seq), gaussian_reference(&c, d)];
        if !c.values.is_empty() {
            let v = &c.values[0];
            let (mut fast, mut slow) = (Mat::zeros(c.q.rows(), v.cols()), Mat::zeros(c.q.rows(), v.cols()));
            sdpa(c.q.as_ref(), c.k.as_ref(), v.as_ref(), fast.as_mut(), params, &mut c.scratch(), Par::threads(2)).unwrap();
            sdpa_reference(c.q.as_ref(), c.k.as_ref(), v.as_ref(), slow.as_mut(), params).unwrap();
            checks.push(vec![fast]);
            checks.push(vec![slow]);
        }
        for outs in checks {
            for (out, v) in outs.iter().zip(&c.values) {
                for col in 0..v.cols() {
                    let column = (0..v.rows()).map(|j| v.row(j)[col]);
                    let lo = column.clone().fold(f32::INFINITY, f32::min);
                    let hi = column.fold(f32::NEG_INFINITY, f32::max);
                    let slack = 1e-5 * (lo.abs().max(hi.abs()) + 1.0);
                    for i in 0..out.rows() {
                        let x = out.row(i)[col];
                        prop_assert!(x.is_finite());
                        prop_assert!(x >= lo - slack && x <= hi + slack, "{x} outside [{lo}, {hi}]");
                    }
                }
            }
        }
    }

    #[test]
    fn streams_share_one_softmax(c in case(12, 20, 2.0), f in 0.25f32..4.0) {
        // All streams at once equal each stream on its own.
        let d = divisor_for(&c, f);
        let together = gaussian_streaming(&c, d, Par::Seq);
        for (s, v) in c.values.iter().enumerate() {
            let alone = Case { values: vec![v.clone()], ..c.clone() };
            let single = gaussian_streaming(&alone, d, Par::Seq);
            let tol = 4.0 * f32::EPSILON * (1.0 + c.value_scale());
            assert_close(&together[s..=s], &single, tol)?;
        }
    }

    #[test]
    fn threads_match_sequential(c in case(24, 16, 2.0), f in 0.25f32..4.0, t in 2..=3usize) {
        let d = divisor_for(&c, f);
        let seq = gaussian_streaming(&c, d, Par::Seq);
        let par = gaussian_streaming(&c, d, Par::threads(t));
        // Threads may shrink the query blocks; the per-query arithmetic is the same.
        assert_close(&seq, &par, 4.0 * f32::EPSILON * (1.0 + c.value_scale()))?;
    }

    #[test]
    fn permuting_keys_changes_nothing(
        (c, perm) in case(10, 16, 2.0).prop_flat_map(|c| {
            let n = c.k.rows();
            (Just(c), Just((0..n).collect::<Vec<_>>()).prop_shuffle())
        }),
        f in 0.25f32..4.0,
        scale in -1.5f32..1.5,
    ) {
        let permute = |m: &Mat| {
            let mut p = Mat::zeros(m.rows(), m.cols());
            for (i, &j) in perm.iter().enumerate() {
                p.row_mut(i).copy_from_slice(m.row(j));
            }
            p
        };
        let shuffled = Case {
            k: permute(&c.k),
            values: c.values.iter().map(permute).collect(),
            ..c.clone()
        };
        let d = divisor_for(&c, f);
        let tol = gaussian_tolerance(&c, d);
        assert_close(&gaussian_streaming(&c, d, Par::Seq), &gaussian_streaming(&shuffled, d, Par::Seq), tol)?;
        // The same for SDPA on the first stream.
        let params = SdpaParams::new(c.heads, scale);
        let run = |case: &Case| {
            let v = &case.values[0];
            let mut out = Mat::zeros(case.q.rows(), v.cols());
            sdpa(case.q.as_ref(), case.k.as_ref(), v.as_ref(), out.as_mut(), params, &mut case.scratch(), Par::Seq).unwrap();
            out
        };
        assert_close(&[run(&c)], &[run(&shuffled)], sdpa_tolerance(&c, scale))?;
    }

    #[test]
    fn sdpa_streaming_matches_reference_on_fused_qkv(
        heads in 1..=3usize,
        dh in 1..=6usize,
        dv in 0..=4usize,
        n in 1..=24usize,
        blocks in (1..=6usize, 1..=7usize),
        scale in -2.0f32..2.0,
        par in 1..=2usize,
        seed in vec(-2.0f32..2.0, 24 * 3 * 3 * 6 + 24),
    ) {
        // q, k, v are column blocks of one `n × (2·H·dh + H·dv + 1)` matrix, as sliced from a
        // fused qkv projection (with one spare column so the stride exceeds every width).
        let (qk, vw) = (heads * dh, heads * dv);
        let stride = 2 * qk + vw + 1;
        let fused = mat(n, stride, seed[..n * stride].to_vec());
        let fused = fused.as_ref();
        let (q, k, v) = (
            fused.columns(0, qk).unwrap(),
            fused.columns(qk, qk).unwrap(),
            fused.columns(2 * qk, vw).unwrap(),
        );
        let params = SdpaParams::new(heads, scale);
        let (mut fast, mut slow) = (Mat::zeros(n, vw), Mat::zeros(n, vw));
        let mut scratch = AttentionScratch::with_block_sizes(blocks.0, blocks.1).unwrap();
        sdpa(q, k, v, fast.as_mut(), params, &mut scratch, Par::threads(par)).unwrap();
        sdpa_reference(q, k, v, slow.as_mut(), params).unwrap();
        let logit_scale = 4.0 * dh as f32 * scale.abs();
        assert_close(&[fast], &[slow], tolerance(logit_scale, 2.0, dh, n))?;
    }
}

fn sdpa_tolerance(c: &Case, scale: f32) -> f32 {
    let logit_scale = (max_sq_norm(&c.q) * max_sq_norm(&c.k)).sqrt() * scale.abs();
    tolerance(logit_scale, c.value_scale(), c.head_dim, c.k.rows())
}

#[test]
fn default_blocks_match_reference() {
    // Sizes above the default blocks (256 queries × 256 keys) with ragged tails, two heads
    // and the decoder's three streams, scaled down.
    let (nq, nk, heads, dh) = (300, 600, 2, 8);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
    };
    let mut random =
        |rows: usize, cols: usize| mat(rows, cols, (0..rows * cols).map(|_| next()).collect());
    let c = Case {
        heads,
        head_dim: dh,
        q: random(nq, heads * dh),
        k: random(nk, heads * dh),
        values: vec![random(nk, 16), random(nk, 16), random(nk, 4)],
        query_block: AttentionScratch::DEFAULT_QUERY_BLOCK,
        key_block: AttentionScratch::DEFAULT_KEY_BLOCK,
    };
    let d = dh as f32;
    let slow = gaussian_reference(&c, d);
    for par in [Par::Seq, Par::threads(2)] {
        let fast = gaussian_streaming(&c, d, par);
        assert_close(&fast, &slow, gaussian_tolerance(&c, d)).unwrap();
    }
}
