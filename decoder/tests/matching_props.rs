//! Properties of the matching decoder: chunking and memory order do not matter, the
//! appearance-only layer pulls a query to the memory token that matches it, and the position
//! stream from pooled coordinates equals the reference's pooled embedding for any head count.
#![allow(
    clippy::unwrap_used,
    clippy::std_instead_of_core,
    clippy::std_instead_of_alloc,
    reason = "tests"
)]

use proptest::prelude::*;
use unicorrn_decoder::matching::{
    DecoderInputs, MatchingConfig, Memory, PositionStream, QueryDecoder, RunOptions, Source,
};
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
    let inputs = DecoderInputs {
        source: Source::Image {
            feat: src.as_ref(),
            height: 3,
            width: 4,
        },
        memory: Memory::Points {
            feat: mem.as_ref(),
            coord: coord.as_ref(),
        },
        queries: queries.as_ref(),
    };
    corr_and_info(d, inputs, options)
}

/// One decoder call without a probe: its correspondences and confidences.
fn corr_and_info(
    d: &QueryDecoder,
    inputs: DecoderInputs<'_>,
    options: &RunOptions,
) -> (Vec<f32>, Vec<f32>) {
    let m = d.forward(inputs, options, &mut NoProbe, Par::Seq).unwrap();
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
                DecoderInputs {
                    source: Source::Points { feat: feat.as_ref(), coord: coord.as_ref() },
                    memory: Memory::Points { feat: feat.as_ref(), coord: coord.as_ref() },
                    queries: queries.as_ref(),
                },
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
    let r = c.pos_dim;
    let mut w = readable_block_weights(c);
    // Rows (x, y, z) patterns with zero mean over the code: [1, −1, 0, 0, …] etc.
    let mut code = vec![0.0f32; r * 3];
    for axis in 0..3 {
        code[(2 * axis) * 3 + axis] = 1e-5;
        code[(2 * axis + 1) * 3 + axis] = -1e-5;
    }
    insert_encoding(&mut w, "3d", r, 3, code);
    w
}

/// `learnable_pos_encoder_{dim}` = `code (r, c)`, no bias.
fn insert_encoding(w: &mut MemoryWeights, dim: &str, r: usize, c: usize, code: Vec<f32>) {
    let key = format!("decoder.learnable_pos_encoder_{dim}.position_encoder");
    w.insert(
        format!("{key}.weight"),
        Param::owned(vec![r, c], code).unwrap(),
    );
    w.insert(
        format!("{key}.bias"),
        Param::owned(vec![r], vec![0.0; r]).unwrap(),
    );
}

/// The weights of [`attraction_weights`] but the position embeddings (left random): identity
/// descriptors, projections and `proj_res`, a sharp kernel, a zero hidden Mlp, a final
/// hidden LayerNorm that passes tiny codes through, and a sharp kNN.
fn readable_block_weights(c: &MatchingConfig) -> MemoryWeights {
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
    for modality in ["2d", "3d"] {
        w.insert(format!("decoder.descriptor_{modality}.weight"), eye(d));
        w.insert(
            format!("decoder.descriptor_{modality}.bias"),
            zeros(vec![d]),
        );
    }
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
        let queries = q.as_ref();
        let inputs = DecoderInputs {
            source,
            memory,
            queries,
        };
        d.forward(inputs, o, &mut NoProbe, Par::Seq)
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
fn the_large_shape_is_the_spec() {
    let large = MatchingConfig::LARGE;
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
    assert!(large.check().is_ok());
}

/// A decoder shape that takes 1, 2 or 4 heads (head dim 16 / H, a multiple of 4 down to 4).
fn multi_head_config(heads: usize, depth: usize) -> MatchingConfig {
    MatchingConfig {
        query_dim: 16,
        pos_dim: 16,
        heads,
        ..tiny_config(depth)
    }
}

fn decode_with(
    d: &QueryDecoder,
    source: Source<'_>,
    memory: Memory<'_>,
    queries: &Mat,
    position_stream: PositionStream,
) -> (Vec<f32>, Vec<f32>) {
    let options = RunOptions {
        position_stream,
        ..RunOptions::default()
    };
    let inputs = DecoderInputs {
        source,
        memory,
        queries: queries.as_ref(),
    };
    corr_and_info(d, inputs, &options)
}

/// Largest `|a − b|` over `max(1, max |b|)`.
fn relative_error(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(1.0f32, |m, v| m.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs() / scale))
}

/// Pooling the coordinates and encoding them equals pooling the embedding up to rounding
/// (measured ≤ 4e-7 relative on these scenes, 1, 2 and 4 heads).
const POOLED_TOLERANCE: f32 = 4e-6;

prop_compose! {
    /// Both modalities on both sides: a 3 × 4 image grid with its (random) cell positions, a
    /// cloud of `n` points, pixel queries and 3D queries.
    fn two_modality_scene()(
        n in 3usize..16,
        nq in 1usize..12,
        seed in any::<u64>(),
    )(
        grid in prop::collection::vec(-1.0f32..1.0, 12 * 8),
        grid_coord in prop::collection::vec(0.0f32..1.0, 12 * 2),
        cloud in prop::collection::vec(-1.0f32..1.0, n * 8),
        cloud_coord in prop::collection::vec(-1.0f32..1.0, n * 3),
        pixels in prop::collection::vec(0.0f32..16.0, nq * 2),
        points in prop::collection::vec(-1.0f32..1.0, nq * 3),
        n in Just(n), nq in Just(nq), seed in Just(seed),
    ) -> ([Mat; 6], u64) {
        (
            [
                mat(12, 8, &grid),
                mat(12, 2, &grid_coord),
                mat(n, 8, &cloud),
                mat(n, 3, &cloud_coord),
                mat(nq, 2, &pixels),
                mat(nq, 3, &points),
            ],
            seed,
        )
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// Head `h` pools its own copy of the memory coordinates and encodes it with its rows of
    /// `W` and `b`: for 1, 2 and 4 heads, every direction (2D and 3D queries, 2D and 3D
    /// memory positions), the outputs equal the reference's pooled embedding.
    #[test]
    fn pooled_coordinates_equal_the_pooled_embedding_for_any_head_count(
        ([grid, grid_coord, cloud, cloud_coord, pixels, points], seed) in two_modality_scene(),
    ) {
        let image = Source::Image { feat: grid.as_ref(), height: 3, width: 4 };
        let cloud_src = Source::Points { feat: cloud.as_ref(), coord: cloud_coord.as_ref() };
        let grid_mem = Memory::Image {
            feat: grid.as_ref(),
            coord: grid_coord.as_ref(),
            height: 3,
            width: 4,
        };
        let cloud_mem = Memory::Points { feat: cloud.as_ref(), coord: cloud_coord.as_ref() };
        for heads in [1, 2, 4] {
            let d = random_decoder(&multi_head_config(heads, 3), seed);
            for (source, queries) in [(image, &pixels), (cloud_src, &points)] {
                for memory in [grid_mem, cloud_mem] {
                    let values = decode_with(&d, source, memory, queries, PositionStream::Values);
                    let pooled =
                        decode_with(&d, source, memory, queries, PositionStream::FromCoordinates);
                    let (corr, info) = (
                        relative_error(&pooled.0, &values.0),
                        relative_error(&pooled.1, &values.1),
                    );
                    prop_assert!(
                        corr <= POOLED_TOLERANCE && info <= POOLED_TOLERANCE,
                        "{heads} heads, {:?} → {:?}: corr {corr:e}, info {info:e}",
                        source.modality(),
                        memory.modality(),
                    );
                }
            }
        }
    }
}

/// Two heads that attend to different memory tokens, so that a head given another head's
/// coordinates (or its share of the 4-wide `gm` stream) decodes to a different answer.
///
/// The query's features are `[a | a]`, token A's `[a | a']` and token B's `[a' | a]`, so
/// head 0 (the first half of the columns) matches A and head 1 matches B; every row is
/// zero-mean with the same variance, so the LayerNorms keep that structure. Head 0's rows of the position
/// embedding encode only `x`, head 1's only `y` (and `z`), so the decoded correspondence is
/// `(x_A, y_B, z_B)`; one pooled position for both heads would give A's or B's point, and
/// coordinates taken from `gm` would give head 1 `(z, 0)` or zeros.
#[test]
fn each_head_pools_its_own_coordinates() {
    let c = MatchingConfig {
        heads: 2,
        ..tiny_config(1)
    };
    let (a, a2) = ([2.0f32, -2.0, 0.0, 0.0], [0.0f32, 0.0, 2.0, -2.0]);
    let features = |first: [f32; 4], second: [f32; 4]| [first, second].concat();
    // Tokens A and B, and the query's own token Q.
    let (tok_a, tok_b, tok_q) = (features(a, a2), features(a2, a), features(a, a));
    let memory_feat = mat(2, 8, &[tok_a.clone(), tok_b.clone()].concat());
    // The source cloud holds Q (sampled exactly) and two far-away tokens.
    let source_feat = mat(3, 8, &[tok_q, tok_a, tok_b].concat());
    let source_coord = mat(3, 3, &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
    let source = Source::Points {
        feat: source_feat.as_ref(),
        coord: source_coord.as_ref(),
    };
    let query = mat(1, 3, &[0.0, 0.0, 0.0]);
    let r = c.pos_dim;
    // Zero-mean `±1e-5` rows, `r / 2` per head.
    let code = |axes: &[usize], dims: usize| {
        let mut code = vec![0.0f32; r * dims];
        for (row, &axis) in axes.iter().enumerate() {
            code[row * dims + axis] = if row % 2 == 0 { 1e-5 } else { -1e-5 };
        }
        code
    };
    let mut w = readable_block_weights(&c);
    insert_encoding(&mut w, "2d", r, 2, code(&[0, 0, 0, 0, 1, 1, 1, 1], 2));
    insert_encoding(&mut w, "3d", r, 3, code(&[0, 0, 0, 0, 1, 1, 2, 2], 3));
    let d = build(&w, &c);

    let points = mat(2, 3, &[0.5, -0.3, 0.2, -0.4, 0.6, -0.5]);
    let pixels = mat(2, 2, &[0.3, 0.7, 0.8, 0.1]);
    let memories = [
        (
            Memory::Points {
                feat: memory_feat.as_ref(),
                coord: points.as_ref(),
            },
            vec![0.5, 0.6, -0.5],
        ),
        (
            Memory::Image {
                feat: memory_feat.as_ref(),
                coord: pixels.as_ref(),
                height: 1,
                width: 2,
            },
            vec![0.3, 0.1],
        ),
    ];
    for (memory, expected) in memories {
        for stream in [PositionStream::Values, PositionStream::FromCoordinates] {
            let (corr, _) = decode_with(&d, source, memory, &query, stream);
            let err = relative_error(&corr, &expected);
            assert!(
                err < 1e-3,
                "{stream:?}, {:?} memory: {corr:?}, expected {expected:?}",
                memory.modality()
            );
        }
    }
}
