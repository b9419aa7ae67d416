//! Properties of the matching decoder: chunking and memory order do not matter, and the
//! appearance-only layer pulls a query to the memory token that matches it.
#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

use proptest::prelude::*;
use unicorrn_decoder::matching::{MatchingConfig, Memory, QueryDecoder, RunOptions, Source};
use unicorrn_nn::{Loader, MemoryWeights, NoProbe, Param, Probe};
use unicorrn_tensor::{Mat, MatRef, Par};

fn tiny_config(depth: usize) -> MatchingConfig {
    MatchingConfig {
        in_dim: 8,
        query_dim: 8,
        pos_dim: 8,
        depth,
        heads: 1,
        mlp_ratio: 2.0,
        k: 4,
        cell_size: 4,
    }
}

/// Every `decoder.*` key of `c` with its shape.
fn shapes(c: &MatchingConfig) -> Vec<(String, Vec<usize>)> {
    let (i, d, r) = (c.in_dim, c.query_dim, c.pos_dim);
    let (mt, mh) = (c.mlp_tgt_hidden(), c.mlp_hidden_hidden());
    let mut s: Vec<(String, Vec<usize>)> = Vec::new();
    let mut linear = |key: String, o: usize, inp: usize| {
        s.push((format!("{key}.weight"), vec![o, inp]));
        s.push((format!("{key}.bias"), vec![o]));
    };
    linear("decoder.descriptor_2d".into(), d, i);
    linear("decoder.descriptor_3d".into(), d, i);
    linear(
        "decoder.learnable_pos_encoder_2d.position_encoder".into(),
        r,
        2,
    );
    linear(
        "decoder.learnable_pos_encoder_3d.position_encoder".into(),
        r,
        3,
    );
    linear("decoder.info_embed.fc1".into(), d, d);
    linear("decoder.info_embed.fc2".into(), 1, d);
    for b in 0..c.depth {
        let p = format!("decoder.query_decoder_blocks.{b}");
        for n in ["projq", "projk", "projv", "proj"] {
            linear(format!("{p}.cross_attn.{n}"), d, d);
        }
        linear(format!("{p}.cross_attn.proj_res"), r, r);
        linear(format!("{p}.mlp_hidden.fc1"), mh, r);
        linear(format!("{p}.mlp_hidden.fc2"), r, mh);
        linear(format!("{p}.mlp_tgt.fc1"), mt, d);
        linear(format!("{p}.mlp_tgt.fc2"), d, mt);
    }
    for b in 0..c.depth {
        let p = format!("decoder.query_decoder_blocks.{b}");
        for (n, w) in [
            ("norm_tgt", d),
            ("norm_mem", d),
            ("norm_tgt_ca", d),
            ("norm_hidden_ca", r),
            ("norm_hidden_mlp", r),
        ] {
            s.push((format!("{p}.{n}.weight"), vec![w]));
            s.push((format!("{p}.{n}.bias"), vec![w]));
        }
    }
    s.push(("decoder.knn_sampler.sigma".into(), vec![]));
    s
}

fn build(weights: &MemoryWeights, c: &MatchingConfig) -> QueryDecoder {
    let loader = Loader::new(weights);
    let decoder = QueryDecoder::load(&loader.root().at("decoder"), c).unwrap();
    loader.finish(&["decoder"]).unwrap();
    decoder
}

fn random_decoder(c: &MatchingConfig, seed: u64) -> QueryDecoder {
    let mut w = MemoryWeights::random(&shapes(c), seed);
    w.insert(
        "decoder.knn_sampler.sigma",
        Param::owned(vec![], vec![0.3]).unwrap(),
    );
    build(&w, c)
}

fn mat(rows: usize, cols: usize, data: &[f32]) -> Mat {
    Mat::from_vec(data.to_vec(), rows, cols).unwrap()
}

fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol * scale)
}

/// Records one tensor by name.
struct Grab(&'static str, Vec<f32>);

impl Probe for Grab {
    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        if name == self.0 {
            self.1 = tensor.to_mat().into_vec();
        }
    }
}

prop_compose! {
    /// An image source grid (3 × 4 cells, 8 channels), a point memory and pixel queries.
    fn scene()(
        n in 3usize..20,
        nq in 1usize..24,
        seed in any::<u64>(),
    )(
        src in prop::collection::vec(-1.0f32..1.0, 12 * 8),
        mem in prop::collection::vec(-1.0f32..1.0, n * 8),
        coord in prop::collection::vec(-1.0f32..1.0, n * 3),
        queries in prop::collection::vec(0.0f32..16.0, nq * 2),
        n in Just(n), nq in Just(nq), seed in Just(seed),
    ) -> (Mat, Mat, Mat, Mat, u64) {
        (mat(12, 8, &src), mat(n, 8, &mem), mat(n, 3, &coord), mat(nq, 2, &queries), seed)
    }
}

fn decode(
    d: &QueryDecoder,
    (src, mem, coord, queries): (&Mat, &Mat, &Mat, &Mat),
    options: &RunOptions,
) -> (Vec<f32>, Vec<f32>) {
    let source = Source::Image {
        feat: src.as_ref(),
        height: 3,
        width: 4,
    };
    let memory = Memory::Points {
        feat: mem.as_ref(),
        coord: coord.as_ref(),
    };
    let m = d
        .forward(
            source,
            memory,
            queries.as_ref(),
            options,
            &mut NoProbe,
            Par::Seq,
        )
        .unwrap();
    (m.corr.into_vec(), m.info)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn corr_is_invariant_to_the_query_chunk((src, mem, coord, queries, seed) in scene(), chunk in 1usize..9) {
        let d = random_decoder(&tiny_config(3), seed);
        let whole = decode(&d, (&src, &mem, &coord, &queries), &RunOptions::default());
        let options = RunOptions { query_chunk: chunk, ..RunOptions::default() };
        let chunked = decode(&d, (&src, &mem, &coord, &queries), &options);
        prop_assert!(close(&chunked.0, &whole.0, 1e-5), "{:?} vs {:?}", chunked.0, whole.0);
        prop_assert!(close(&chunked.1, &whole.1, 1e-5));
    }

    #[test]
    fn permuting_the_memory_leaves_the_outputs_unchanged(
        (src, mem, coord, queries, seed) in scene(),
        shuffle in any::<u64>(),
    ) {
        let d = random_decoder(&tiny_config(3), seed);
        let n = mem.rows();
        // A permutation from a seeded Fisher–Yates.
        let mut perm: Vec<usize> = (0..n).collect();
        let mut state = shuffle;
        for i in (1..n).rev() {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            perm.swap(i, (state >> 33) as usize % (i + 1));
        }
        let gather = |m: &Mat| {
            let mut out = Mat::zeros(m.rows(), m.cols());
            for (i, &p) in perm.iter().enumerate() {
                out.row_mut(i).copy_from_slice(m.row(p));
            }
            out
        };
        let (pm, pc) = (gather(&mem), gather(&coord));
        let base = decode(&d, (&src, &mem, &coord, &queries), &RunOptions::default());
        let permuted = decode(&d, (&src, &pm, &pc, &queries), &RunOptions::default());
        prop_assert!(close(&permuted.0, &base.0, 1e-4), "{:?} vs {:?}", permuted.0, base.0);
        prop_assert!(close(&permuted.1, &base.1, 1e-4));
    }

    #[test]
    fn a_query_is_drawn_to_the_token_that_matches_it(
        cells in prop::collection::btree_set((0u8..6, 0u8..6, 0u8..6), 3..9),
        feat_seed in prop::collection::vec(-1.0f32..1.0, 12 * 8),
        pick in any::<prop::sample::Index>(),
    ) {
        let coord: Vec<f32> = cells
            .iter()
            .flat_map(|&(x, y, z)| [x, y, z].map(|v| f32::from(v) * 0.2 - 0.5))
            .collect();
        let n = cells.len();
        let coord = mat(n, 3, &coord);
        // Distinct appearances by construction (a one-hot channel per token plus a little
        // noise): random features alone can make two tokens nearly equal after LayerNorm, and
        // then "the token that matches best" is not well defined.
        let distinct: Vec<f32> = (0..n * 8)
            .map(|i| if i % 8 == i / 8 { 2.0 } else { 0.0 } + 0.1 * feat_seed[i])
            .collect();
        let feat = mat(n, 8, &distinct);
        let target = pick.index(n);
        let c = tiny_config(1);
        let d = build(&attraction_weights(&c), &c);
        // Source = memory = the same cloud; the query sits exactly on the target token.
        let queries = mat(1, 3, coord.row(target));
        let mut grab = Grab("out.gm_intermediates.0", Vec::new());
        let m = d
            .forward(
                Source::Points { feat: feat.as_ref(), coord: coord.as_ref() },
                Memory::Points { feat: feat.as_ref(), coord: coord.as_ref() },
                queries.as_ref(),
                &RunOptions::default(),
                &mut grab,
                Par::Seq,
            )
            .unwrap();
        let p = coord.row(target);
        let dist = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f32>().sqrt();
        let nearest_other = (0..n)
            .filter(|&j| j != target)
            .map(|j| dist(coord.row(j), p))
            .fold(f32::INFINITY, f32::min);
        // The pooled coordinate and the decoded correspondence both land on the token.
        prop_assert!(dist(&grab.1, p) < 0.25 * nearest_other, "gm {:?} vs {p:?}", grab.1);
        prop_assert!(dist(m.corr.row(0), p) < 0.25 * nearest_other, "corr {:?} vs {p:?}", m.corr.row(0));
    }
}

/// One appearance-only block built so that its answer can be read off: identity projections
/// and a sharp kernel (LayerNorm scale 4) make the attention pick the token whose features
/// equal the query's; `proj_res` is the identity and the hidden Mlp is zero, and the
/// position code is tiny (`1e-5 · W`, zero-mean rows) so that the final LayerNorm (weight
/// `1e-3`, eps 1e-6) acts as the identity to ~1e-4 — the decoded correspondence is then the
/// attention-weighted memory position.
fn attraction_weights(c: &MatchingConfig) -> MemoryWeights {
    let (d, r) = (c.query_dim, c.pos_dim);
    let mut w = MemoryWeights::random(&shapes(c), 7);
    let eye = |n: usize| {
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            m[i * n + i] = 1.0;
        }
        Param::owned(vec![n, n], m).unwrap()
    };
    let zeros = |shape: Vec<usize>| {
        let len = shape.iter().product();
        Param::owned(shape, vec![0.0; len]).unwrap()
    };
    let fill = |shape: Vec<usize>, v: f32| {
        let len = shape.iter().product();
        Param::owned(shape, vec![v; len]).unwrap()
    };
    w.insert("decoder.descriptor_3d.weight", eye(d));
    w.insert("decoder.descriptor_3d.bias", zeros(vec![d]));
    let p = "decoder.query_decoder_blocks.0";
    for n in ["projq", "projk", "projv", "proj"] {
        w.insert(format!("{p}.cross_attn.{n}.weight"), eye(d));
        w.insert(format!("{p}.cross_attn.{n}.bias"), zeros(vec![d]));
    }
    w.insert(format!("{p}.cross_attn.proj_res.weight"), eye(r));
    w.insert(format!("{p}.cross_attn.proj_res.bias"), zeros(vec![r]));
    for n in ["norm_tgt", "norm_mem"] {
        w.insert(format!("{p}.{n}.weight"), fill(vec![d], 4.0));
        w.insert(format!("{p}.{n}.bias"), zeros(vec![d]));
    }
    w.insert(
        format!("{p}.mlp_hidden.fc2.weight"),
        zeros(vec![r, c.mlp_hidden_hidden()]),
    );
    w.insert(format!("{p}.mlp_hidden.fc2.bias"), zeros(vec![r]));
    w.insert(format!("{p}.norm_hidden_mlp.weight"), fill(vec![r], 1e-3));
    w.insert(format!("{p}.norm_hidden_mlp.bias"), zeros(vec![r]));
    // Rows (x, y, z) patterns with zero mean over the code: [1, −1, 0, 0, …] etc.
    let mut code = vec![0.0f32; r * 3];
    for axis in 0..3 {
        code[(2 * axis) * 3 + axis] = 1e-5;
        code[(2 * axis + 1) * 3 + axis] = -1e-5;
    }
    w.insert(
        "decoder.learnable_pos_encoder_3d.position_encoder.weight",
        Param::owned(vec![r, 3], code).unwrap(),
    );
    w.insert(
        "decoder.learnable_pos_encoder_3d.position_encoder.bias",
        zeros(vec![r]),
    );
    w.insert(
        "decoder.knn_sampler.sigma",
        Param::owned(vec![], vec![1e-3]).unwrap(),
    );
    w
}

#[test]
fn bad_inputs_are_named_errors() {
    let c = tiny_config(2);
    let d = random_decoder(&c, 1);
    let src = Mat::zeros(12, 8);
    let mem = Mat::zeros(5, 8);
    let coord = Mat::zeros(5, 3);
    let q2 = Mat::zeros(3, 2);
    let run = |source: Source<'_>, memory: Memory<'_>, q: &Mat, o: &RunOptions| {
        d.forward(source, memory, q.as_ref(), o, &mut NoProbe, Par::Seq)
    };
    let image = Source::Image {
        feat: src.as_ref(),
        height: 3,
        width: 4,
    };
    let points = Memory::Points {
        feat: mem.as_ref(),
        coord: coord.as_ref(),
    };
    let ok = RunOptions::default();
    assert!(run(image, points, &q2, &ok).is_ok());
    // Wrong query width, grid that does not match the rows, short coordinates, chunk 0.
    assert!(run(image, points, &Mat::zeros(3, 3), &ok).is_err());
    let bad_grid = Source::Image {
        feat: src.as_ref(),
        height: 4,
        width: 4,
    };
    assert!(run(bad_grid, points, &q2, &ok).is_err());
    let short = Mat::zeros(4, 3);
    let bad_mem = Memory::Points {
        feat: mem.as_ref(),
        coord: short.as_ref(),
    };
    assert!(run(image, bad_mem, &q2, &ok).is_err());
    let zero_chunk = RunOptions {
        query_chunk: 0,
        ..ok
    };
    assert!(run(image, points, &q2, &zero_chunk).is_err());
    // Empty memory, NaN queries, wrong feature width.
    let empty = Mat::zeros(0, 8);
    let empty_c = Mat::zeros(0, 3);
    let no_mem = Memory::Points {
        feat: empty.as_ref(),
        coord: empty_c.as_ref(),
    };
    assert!(run(image, no_mem, &q2, &ok).is_err());
    let nan = mat(1, 2, &[f32::NAN, 0.0]);
    assert!(run(image, points, &nan, &ok).is_err());
    let narrow = Mat::zeros(12, 7);
    let bad_feat = Source::Image {
        feat: narrow.as_ref(),
        height: 3,
        width: 4,
    };
    assert!(run(bad_feat, points, &q2, &ok).is_err());
    // Point source with NaN coordinates; no queries at all is fine.
    let pc = mat(5, 3, &[f32::NAN; 15]);
    let bad_src = Source::Points {
        feat: mem.as_ref(),
        coord: pc.as_ref(),
    };
    assert!(run(bad_src, points, &Mat::zeros(2, 3), &ok).is_err());
    let none = run(image, points, &Mat::zeros(0, 2), &ok).unwrap();
    assert_eq!(none.corr.rows(), 0);
    assert!(none.info.is_empty());
}

#[test]
fn the_presets_read_as_the_spec_says() {
    use unicorrn_model::Preset;
    let large = Preset::LargeStage2.config().unwrap().decoder().unwrap();
    let tiny = Preset::Tiny.config().unwrap().decoder().unwrap();
    let dims = |c: &MatchingConfig| {
        (
            c.in_dim,
            c.query_dim,
            c.pos_dim,
            c.depth,
            c.heads,
            c.k,
            c.cell_size,
        )
    };
    assert_eq!(dims(&large), (512, 256, 256, 8, 1, 4, 4));
    assert_eq!(dims(&tiny), (24, 12, 16, 2, 1, 4, 4));
    assert!(large.check().is_ok() && tiny.check().is_ok());
}
