//! The bf16 products (`GaussianParams::bf16`, `SdpaParams::bf16`) on every backend this CPU
//! supports: against the f32 reference run on the bf16-rounded inputs, within the rounding
//! of the softmax weights; against each other; and independent of threads and of query
//! chunking, bit for bit.

use proptest::collection::vec;
use proptest::prelude::*;
use unicorrn_attention::{
    AttentionScratch, Bf16Backend, GaussianMemory, GaussianParams, SdpaParams, gaussian_attention,
    gaussian_attention_reference, sdpa, sdpa_reference,
};
use unicorrn_bf16_gemm::round_to_bf16;
use unicorrn_tensor::{Mat, MatMut, MatRef, Par};

fn backends() -> Vec<Bf16Backend> {
    Bf16Backend::ALL
        .into_iter()
        .filter(|b| b.is_supported())
        .collect()
}

fn mat(rows: usize, cols: usize, data: Vec<f32>) -> Mat {
    Mat::from_vec(data, rows, cols).expect("rows × cols elements")
}

fn rounded(m: &Mat) -> Mat {
    let data = m
        .data()
        .iter()
        .map(|&x| round_to_bf16(x).to_f32())
        .collect();
    mat(m.rows(), m.cols(), data)
}

/// A decoder-like problem: heads, queries, keys, one wide stream (rounded in bf16) and one
/// narrow stream (2 columns per head, kept in f32).
#[derive(Clone, Debug)]
struct Case {
    heads: usize,
    q: Mat,
    k: Mat,
    wide: Mat,
    narrow: Mat,
}

fn case() -> impl Strategy<Value = Case> {
    (
        1..=2usize,
        1..=40usize,
        1..=70usize,
        1..=300usize,
        9..=40usize,
    )
        .prop_flat_map(|(heads, dh, nq, nk, w)| {
            (
                vec(-2.0f32..2.0, nq * heads * dh),
                vec(-2.0f32..2.0, nk * heads * dh),
                vec(-3.0f32..3.0, nk * heads * w),
                vec(-1.0f32..1.0, nk * heads * 2),
            )
                .prop_map(move |(q, k, wide, narrow)| Case {
                    heads,
                    q: mat(nq, heads * dh, q),
                    k: mat(nk, heads * dh, k),
                    wide: mat(nk, heads * w, wide),
                    narrow: mat(nk, heads * 2, narrow),
                })
        })
}

impl Case {
    fn head_dim(&self) -> usize {
        self.q.cols() / self.heads
    }

    fn outputs(&self) -> [Mat; 2] {
        [
            Mat::zeros(self.q.rows(), self.wide.cols()),
            Mat::zeros(self.q.rows(), self.narrow.cols()),
        ]
    }

    fn run(&self, backend: Bf16Backend, scratch: &mut AttentionScratch, par: Par) -> [Mat; 2] {
        let mut outs = self.outputs();
        let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
        let params =
            GaussianParams::for_head_dim(self.heads, self.head_dim()).with_bf16(Some(backend));
        gaussian_attention(
            self.q.as_ref(),
            self.k.as_ref(),
            &[self.wide.as_ref(), self.narrow.as_ref()],
            &mut views,
            params,
            scratch,
            par,
        )
        .expect("a valid problem");
        outs
    }

    /// The f32 reference on the rounded queries, keys and wide values.
    fn reference(&self) -> [Mat; 2] {
        let mut outs = self.outputs();
        let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
        let (q, k, wide) = (rounded(&self.q), rounded(&self.k), rounded(&self.wide));
        gaussian_attention_reference(
            q.as_ref(),
            k.as_ref(),
            &[wide.as_ref(), self.narrow.as_ref()],
            &mut views,
            GaussianParams::for_head_dim(self.heads, self.head_dim()),
        )
        .expect("a valid problem");
        outs
    }

    /// What rounding the softmax weights to bf16 costs a weighted average of values up to
    /// `max|v|` (a relative 2⁻⁸ per weight), plus the f32 budget of the cancelling logit form
    /// `2q·k − ‖k‖²` (as the f32 property tests allow).
    fn tolerance(&self, values: &Mat, weights_rounded: bool) -> f32 {
        let max_v = values.data().iter().fold(0.0f32, |m, x| m.max(x.abs()));
        let sq = |m: &Mat| {
            (0..m.rows())
                .map(|i| m.row(i).iter().map(|x| x * x).sum::<f32>())
                .fold(0.0, f32::max)
        };
        let logit_scale = 2.0 * (sq(&self.q) + sq(&self.k)) / self.head_dim() as f32;
        let terms = (self.head_dim() + 2) as f32 * (1.0 + logit_scale) + self.k.rows() as f32;
        let f32_budget = 4.0 * f32::EPSILON * (1.0 + max_v) * terms;
        let weights = if weights_rounded { max_v / 256.0 } else { 0.0 };
        f32_budget + weights * 1.01
    }
}

fn assert_within(got: &Mat, want: &Mat, tol: f32, label: &str) -> Result<(), TestCaseError> {
    for (i, (a, b)) in got.data().iter().zip(want.data()).enumerate() {
        prop_assert!(
            (a - b).abs() <= tol,
            "{label}, element {i}: {a} vs {b} (tolerance {tol})"
        );
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Each backend against the reference on the rounded inputs; the narrow stream keeps
    /// f32 weights, the wide one pays for their rounding.
    #[test]
    fn gaussian_bf16_matches_the_reference_on_rounded_inputs(c in case()) {
        let want = c.reference();
        for backend in backends() {
            let mut scratch = AttentionScratch::with_block_sizes(40, 64).unwrap();
            let got = c.run(backend, &mut scratch, Par::Seq);
            assert_within(&got[0], &want[0], c.tolerance(&c.wide, true), &format!("{backend} wide"))?;
            assert_within(&got[1], &want[1], c.tolerance(&c.narrow, false), &format!("{backend} narrow"))?;
        }
    }

    /// Two threads give one thread's result, and a prepared memory met by query chunks
    /// gives one call's, bit for bit, on each backend.
    #[test]
    fn threads_and_chunks_change_nothing(c in case(), chunk in 1..=40usize) {
        for backend in backends() {
            let mut scratch = AttentionScratch::with_block_sizes(40, 64).unwrap();
            let one = c.run(backend, &mut scratch, Par::Seq);
            let two = c.run(backend, &mut scratch, Par::threads(2));
            prop_assert_eq!(one[0].data(), two[0].data());
            prop_assert_eq!(one[1].data(), two[1].data());
            let params = GaussianParams::for_head_dim(c.heads, c.head_dim()).with_bf16(Some(backend));
            let values = [c.wide.as_ref(), c.narrow.as_ref()];
            let memory = GaussianMemory::prepare(c.k.as_ref(), &values, params, &mut scratch, Par::Seq).unwrap();
            let mut chunked = c.outputs();
            for start in (0..c.q.rows()).step_by(chunk) {
                let n = chunk.min(c.q.rows() - start);
                let [wide, narrow] = &mut chunked;
                let (mut wide, mut narrow) = (wide.as_mut(), narrow.as_mut());
                let mut outs = [wide.row_block_mut(start, n).unwrap(), narrow.row_block_mut(start, n).unwrap()];
                let q = c.q.as_ref().row_block(start, n).unwrap();
                memory.attend(q, &mut outs, &mut scratch, Par::Seq).unwrap();
            }
            prop_assert_eq!(one[0].data(), chunked[0].data());
            prop_assert_eq!(one[1].data(), chunked[1].data());
        }
    }

    /// SDPA in bf16 against its reference on the rounded inputs, q, k, v sliced from one
    /// fused matrix.
    #[test]
    fn sdpa_bf16_matches_the_reference_on_rounded_inputs(
        heads in 1..=3usize,
        dh in 1..=48usize,
        n in 1..=80usize,
        seed in vec(-1.0f32..1.0, 80 * (3 * 3 * 48 + 1)),
    ) {
        let width = heads * dh;
        let stride = 3 * width + 1;
        let fused = mat(n, stride, seed[..n * stride].to_vec());
        let fused_rounded = rounded(&fused);
        let slice = |m: &Mat, i: usize| -> Mat { m.as_ref().columns(i * width, width).unwrap().to_mat() };
        let (q, k, v) = (slice(&fused, 0), slice(&fused, 1), slice(&fused, 2));
        let (qr, kr, vr) = (slice(&fused_rounded, 0), slice(&fused_rounded, 1), slice(&fused_rounded, 2));
        let params = SdpaParams::for_head_dim(heads, dh);
        let mut want = Mat::zeros(n, width);
        sdpa_reference(qr.as_ref(), kr.as_ref(), vr.as_ref(), want.as_mut(), params).unwrap();
        for backend in backends() {
            let mut got = Mat::zeros(n, width);
            let mut scratch = AttentionScratch::new();
            let (q, k, v): (MatRef<'_>, MatRef<'_>, MatRef<'_>) = (q.as_ref(), k.as_ref(), v.as_ref());
            sdpa(q, k, v, got.as_mut(), params.with_bf16(Some(backend)), &mut scratch, Par::threads(2)).unwrap();
            // |q·k·scale| ≤ √dh: f32 budget of that, plus the rounded weights (|v| ≤ 1).
            let tol = 1.01 / 256.0 + 8.0 * f32::EPSILON * (dh as f32 + n as f32) * (1.0 + (dh as f32).sqrt());
            assert_within(&got, &want, tol, backend.name())?;
        }
    }
}

/// Backends agree with each other within twice the weights' rounding.
#[test]
fn backends_agree_on_a_decoder_sized_tile() {
    let (heads, dh, nq, nk) = (1, 64, 100, 700);
    let mut s = 0x2545_f491_u32;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        (s >> 8) as f32 / (1u32 << 23) as f32 - 1.0
    };
    let mut random = |r: usize, c: usize| mat(r, c, (0..r * c).map(|_| next()).collect());
    let c = Case {
        heads,
        q: random(nq, dh),
        k: random(nk, dh),
        wide: random(nk, 64),
        narrow: random(nk, 2),
    };
    let results: Vec<(Bf16Backend, [Mat; 2])> = backends()
        .into_iter()
        .map(|b| (b, c.run(b, &mut AttentionScratch::new(), Par::threads(2))))
        .collect();
    let tol = 2.0 * c.tolerance(&c.wide, true);
    for (a, ra) in &results {
        for (b, rb) in &results {
            for (x, y) in ra[0].data().iter().zip(rb[0].data()) {
                assert!((x - y).abs() <= tol, "{a} vs {b}: {x} vs {y}");
            }
        }
    }
    println!(
        "backends compared: {:?}",
        results.iter().map(|(b, _)| b.name()).collect::<Vec<_>>()
    );
}
