//! Properties of the fusion encoder and the 2D upsampler's pixel shuffle, on small random
//! weights and inputs.
#![allow(clippy::unwrap_used, reason = "tests")]

use proptest::prelude::*;
use unicorrn_decoder::fusion::{Fused, FusionConfig, FusionEncoder, FusionScratch, FusionSide};
use unicorrn_decoder::upsample::{UpsamplerConfigs, pixel_shuffle};
use unicorrn_nn::{Loader, MemoryWeights, NoProbe};
use unicorrn_ptv3::{EncodedCloud, IDENTITY, Level, PositionCache};
use unicorrn_serialize::{CURVES, serialize};
use unicorrn_tensor::{Mat, Par};

const CONFIG: FusionConfig = FusionConfig {
    image_channels: 8,
    point_channels: 6,
    dim: 16,
    depth: 2,
    heads: 2,
    mlp_hidden: 24,
    qkv_bias: true,
    order_rows: 4,
    patch_size: 64,
    image_patch: 16,
    modal_norm: true,
};

/// Every `feat_encoder` key of the fusion part of [`CONFIG`] with its shape.
fn shapes() -> Vec<(String, Vec<usize>)> {
    let (d, h) = (CONFIG.dim, CONFIG.mlp_hidden);
    let mut s = Vec::new();
    let mut lin = |k: String, o: usize, i: usize| {
        s.push((format!("{k}.weight"), vec![o, i]));
        s.push((format!("{k}.bias"), vec![o]));
    };
    lin("decoder_embed_img.0".into(), d, CONFIG.image_channels);
    lin("decoder_embed_pcd.0".into(), d, CONFIG.point_channels);
    for i in 0..CONFIG.depth {
        let b = format!("dec_blocks.{i}.decoder_block");
        lin(format!("{b}.self_attn.qkv"), 3 * d, d);
        lin(format!("{b}.self_attn.proj"), d, d);
        for p in ["projq", "projk", "projv", "proj"] {
            lin(format!("{b}.cross_attn.{p}"), d, d);
        }
        lin(format!("{b}.mlp.fc1"), h, d);
        lin(format!("{b}.mlp.fc2"), d, h);
    }
    let mut norms = vec![
        "decoder_embed_img.1".to_string(),
        "decoder_embed_pcd.1".into(),
        "dec_norm".into(),
    ];
    for i in 0..CONFIG.depth {
        for n in ["norm1", "norm2", "norm3", "norm_tgt"] {
            norms.push(format!("dec_blocks.{i}.decoder_block.{n}"));
        }
    }
    for n in norms {
        s.push((format!("{n}.weight"), vec![d]));
        s.push((format!("{n}.bias"), vec![d]));
    }
    s
}

fn encoder(seed: u64) -> FusionEncoder {
    let weights = MemoryWeights::random(&shapes(), seed);
    let loader = Loader::new(&weights);
    let enc = FusionEncoder::load(&loader.root(), &CONFIG).unwrap();
    loader.finish(&[]).unwrap();
    enc
}

fn mat(values: &[f32], rows: usize, cols: usize) -> Mat {
    Mat::from_vec(values[..rows * cols].to_vec(), rows, cols).unwrap()
}

/// A one-level encoded cloud with unique grid cells and no caches.
fn cloud(cells: &[[i32; 3]], feat: &[f32], perm: [usize; 4]) -> EncodedCloud {
    let n = cells.len();
    let mut serialization = serialize(cells, &[n], &CURVES).unwrap();
    serialization.permute_rows(&perm).unwrap();
    EncodedCloud {
        levels: vec![Level {
            feat: mat(feat, n, CONFIG.point_channels),
            coord: cells
                .iter()
                .map(|g| g.map(|v| v as f32 * 0.05 - 0.3))
                .collect(),
            grid: cells.to_vec(),
            offsets: vec![n],
            serialization,
            permutation: perm,
            pooling_inverse: None,
            patches: None,
            neighbours: None,
        }],
        positions: PositionCache::new(),
    }
}

fn max_diff(a: &Mat, b: &Mat) -> f32 {
    assert_eq!((a.rows(), a.cols()), (b.rows(), b.cols()));
    a.data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

fn fuse(enc: &FusionEncoder, src: FusionSide<'_>, tgt: FusionSide<'_>) -> Fused {
    enc.forward(src, tgt, &mut FusionScratch::new(), Par::Seq, &mut NoProbe)
        .unwrap()
}

fn values(n: usize) -> impl Strategy<Value = Vec<f32>> {
    prop::collection::vec(-2.0f32..2.0, n)
}

/// Distinct grid cells in a 6³ box.
fn cells(max: usize) -> impl Strategy<Value = Vec<[i32; 3]>> {
    prop::collection::btree_set((0i32..6, 0i32..6, 0i32..6), 2..max)
        .prop_map(|s| s.into_iter().map(|(x, y, z)| [x, y, z]).collect())
}

/// An image side: `m`'s rows as `height × width` tokens.
fn image(m: &Mat, height: usize, width: usize) -> FusionSide<'_> {
    FusionSide::Image {
        tokens: m.as_ref(),
        height,
        width,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    /// Both directions of a block read the layer's *old* inputs with the same weights, so
    /// exchanging the images exchanges the fused outputs exactly.
    #[test]
    fn swapping_two_images_swaps_the_outputs(
        h in 1usize..4, w in 1usize..4, a in values(9 * 8), b in values(9 * 8), seed in 0u64..100,
    ) {
        let enc = encoder(seed);
        let (x, y) = (mat(&a, h * w, 8), mat(&b, h * w, 8));
        let xy = fuse(&enc, image(&x, h, w), image(&y, h, w));
        let yx = fuse(&enc, image(&y, h, w), image(&x, h, w));
        prop_assert_eq!(&xy.src, &yx.tgt);
        prop_assert_eq!(&xy.tgt, &yx.src);
        // Self-attention and cross-attention really mix the other image in.
        prop_assume!(max_diff(&x, &y) > 0.1);
        let xx = fuse(&enc, image(&x, h, w), image(&x, h, w));
        prop_assert!(max_diff(&xy.src, &xx.src) > 0.0);
    }

    /// img2pcd and pcd2img run the same two updates: exchanging the roles exchanges the
    /// outputs.
    #[test]
    fn image_and_cloud_roles_exchange(
        c in cells(20), f in values(20 * 6), t in values(4 * 8), seed in 0u64..100,
    ) {
        let enc = encoder(seed);
        let img = mat(&t, 4, 8);
        let image = || FusionSide::Image { tokens: img.as_ref(), height: 2, width: 2 };
        let mut p1 = cloud(&c, &f, IDENTITY);
        let mut p2 = p1.clone();
        let ip = fuse(&enc, image(), FusionSide::Points(&mut p1));
        let pi = fuse(&enc, FusionSide::Points(&mut p2), image());
        prop_assert!(max_diff(&ip.src, &pi.tgt) <= 1e-5);
        prop_assert!(max_diff(&ip.tgt, &pi.src) <= 1e-5);
        // The fusion wrote float positions for both rows it used (first writer).
        prop_assert!(p1.positions.get(0, 0).is_some() && p1.positions.get(0, 1).is_some());
        prop_assert!(p1.positions.get(0, 2).is_none());
    }

    /// With the whole cloud in one patch, the point self-attention is full attention with
    /// positions travelling with their features: img2pcd does not depend on which curve
    /// each serialization row follows (spec §3.2 step 6).
    #[test]
    fn one_patch_img2pcd_ignores_the_curve_choice(
        c in cells(30), f in values(30 * 6), t in values(6 * 8), seed in 0u64..100,
    ) {
        let enc = encoder(seed);
        let img = mat(&t, 6, 8);
        let image = || FusionSide::Image { tokens: img.as_ref(), height: 2, width: 3 };
        let mut a = cloud(&c, &f, IDENTITY);
        let mut b = cloud(&c, &f, [2, 3, 1, 0]);
        let fa = fuse(&enc, image(), FusionSide::Points(&mut a));
        let fb = fuse(&enc, image(), FusionSide::Points(&mut b));
        let tol = 1e-4 * fa.tgt.data().iter().fold(1.0f32, |m, v| m.max(v.abs()));
        prop_assert!(max_diff(&fa.src, &fb.src) <= tol);
        prop_assert!(max_diff(&fa.tgt, &fb.tgt) <= tol);
    }

    /// `pixel_shuffle` is a bijection with the documented index map.
    #[test]
    fn pixel_shuffle_moves_every_element_once(
        h in 1usize..4, w in 1usize..4, r in 1usize..4, c in 1usize..3,
    ) {
        let n = h * w * c * r * r;
        let x = Mat::from_vec((0..n).map(|i| i as f32).collect(), h * w, c * r * r).unwrap();
        let out = pixel_shuffle(x.as_ref(), h, w, r).unwrap();
        prop_assert_eq!((out.rows(), out.cols()), (h * w * r * r, c));
        for y in 0..h * r {
            for xx in 0..w * r {
                for ch in 0..c {
                    let (u, v) = (y % r, xx % r);
                    let src = x.row((y / r) * w + xx / r)[ch * r * r + u * r + v];
                    prop_assert_eq!(out.row(y * w * r + xx)[ch], src);
                }
            }
        }
        let mut sorted = out.into_vec();
        sorted.sort_by(f32::total_cmp);
        prop_assert_eq!(sorted, (0..n).map(|i| i as f32).collect::<Vec<_>>());
    }
}

#[test]
fn mismatched_inputs_are_named_errors() {
    let enc = encoder(1);
    let t = Mat::zeros(4, 8);
    let bad = image(&t, 3, 2);
    let ok = image(&t, 2, 2);
    assert!(
        enc.forward(bad, ok, &mut FusionScratch::new(), Par::Seq, &mut NoProbe)
            .is_err()
    );
    let wide = Mat::zeros(4, 9);
    let wrong_width = image(&wide, 2, 2);
    let ok = image(&t, 2, 2);
    assert!(
        enc.forward(
            ok,
            wrong_width,
            &mut FusionScratch::new(),
            Par::Seq,
            &mut NoProbe
        )
        .is_err()
    );
    let mut bad_config = CONFIG;
    bad_config.heads = 4; // head width 4 is fine; 3 heads is not
    assert!(bad_config.check().is_ok());
    bad_config.heads = 3;
    assert!(bad_config.check().is_err());
    // An empty cloud (no levels) is refused, not a panic.
    let mut empty = EncodedCloud {
        levels: Vec::new(),
        positions: PositionCache::new(),
    };
    let ok = image(&t, 2, 2);
    assert!(
        enc.forward(
            ok,
            FusionSide::Points(&mut empty),
            &mut FusionScratch::new(),
            Par::Seq,
            &mut NoProbe
        )
        .is_err()
    );
}

#[test]
fn large_configs_agree_with_the_spec() {
    let f = FusionConfig::LARGE;
    f.check().unwrap();
    assert_eq!(
        (
            f.image_channels,
            f.point_channels,
            f.dim,
            f.depth,
            f.heads,
            f.mlp_hidden
        ),
        (1024, 512, 768, 12, 16, 3072)
    );
    assert_eq!(
        (f.order_rows, f.patch_size, f.image_patch, f.head_dim()),
        (4, 1024, 16, 48)
    );
    let up = UpsamplerConfigs::LARGE;
    let i = &up.image;
    assert_eq!(
        (
            i.backbone_channels,
            i.fused_channels,
            i.factor,
            i.out_channels,
            i.mlp_hidden
        ),
        (1024, 768, 4, 512, 7168)
    );
    let p = &up.points;
    assert_eq!(
        (
            p.backbone_channels,
            p.fused_channels,
            p.channels,
            p.depth,
            p.heads,
            p.mlp_hidden
        ),
        (128, 768, 512, 3, 32, 2048)
    );
    assert_eq!((p.patch_size, p.order_rows, p.qkv_bias), (1024, 4, true));
}
