//! Parity of the feature-fusion encoder and both upsamplers with the official fixtures:
//! every recorded `fenc.*` (embeddings, block outputs, block-0 branches, `dec_norm`, the two
//! coordinate maps), `fenc.img_up.*`, `pcd_*.up.*` and the fusion-written position cache, for
//! all seven fixture files. Inputs are the recorded backbone outputs (images) and our PTv3
//! encoder run in reference mode (points; its caches are the fusion's input too).

#![allow(
    clippy::unwrap_used,
    reason = "a parity test: any failure should stop it"
)]

use unicorrn_decoder::fusion::{FusionEncoder, FusionScratch, FusionSide, cell_centres};
use unicorrn_decoder::upsample::{
    ImageTokens, ImageUpsampler, PointUpsampler, PointUpsamplerScratch,
};
use unicorrn_nn::{Loader, Probe};
use unicorrn_ptv3::{EncodedCloud, Positions, PtEncoder, PtScratch};
use unicorrn_tensor::{Mat, MatRef, Par};
use unicorrn_tests::parity::{Fixture, FixtureDir, ParityTable, Recorded, assert_all_pass};

/// Collects every intermediate under `prefix` + its name.
#[derive(Default)]
struct Recorder {
    prefix: String,
    tensors: Vec<(String, Vec<f32>)>,
}

impl Probe for Recorder {
    fn record(&mut self, name: &str, tensor: MatRef<'_>) {
        self.tensors
            .push((format!("{}{name}", self.prefix), tensor.to_mat().into_vec()));
    }
}

struct Modules {
    encoder: PtEncoder,
    stages: usize,
    fusion: FusionEncoder,
    image_up: ImageUpsampler,
    point_up: PointUpsampler,
    patch: usize,
}

fn load(dir: &FixtureDir, config_file: &str) -> Modules {
    let config = dir.model_config(config_file);
    let pt = config.ptv3().unwrap();
    let fusion_config = config.fusion().unwrap();
    let up = config.upsamplers().unwrap();
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let fe = loader.root().at("feat_encoder");
    let modules = Modules {
        encoder: PtEncoder::load(&loader.root().at("pcd_encoder"), &pt).unwrap(),
        stages: pt.stages(),
        fusion: FusionEncoder::load(&fe, &fusion_config).unwrap(),
        image_up: ImageUpsampler::load(&fe.at("img_upsampler"), &up.image).unwrap(),
        point_up: PointUpsampler::load(&fe.at("pcd_upsampler"), &up.points).unwrap(),
        patch: fusion_config.image_patch,
    };
    // Every feature-encoder tensor is used, none is missing.
    loader
        .finish(&["feat_encoder", "pcd_encoder"])
        .expect("feature encoder weights load cleanly");
    modules
}

/// `(height, width)` of the model input image.
fn image_hw(fx: &Fixture) -> (usize, usize) {
    let hw: Vec<usize> = serde_json::from_str(fx.meta("img_hw").expect("img_hw metadata")).unwrap();
    (hw[0], hw[1])
}

/// One side's input: the recorded ViT output, or our encoded cloud.
enum Input {
    Image(Mat),
    Cloud(EncodedCloud),
}

fn f32_of(values: Vec<f32>) -> Recorded<f32> {
    Recorded {
        shape: vec![values.len()],
        data: values,
    }
}

/// Runs fusion and upsamplers on one fixture and compares everything it records; returns the
/// number of tensors compared.
fn check(fx: &Fixture, m: &Modules, table: &mut ParityTable) -> usize {
    let direction = fx.meta("direction").expect("direction metadata");
    let (src_kind, tgt_kind) = direction.split_once('2').expect("a direction");
    let (h, w) = image_hw(fx);
    let (th, tw) = (h / m.patch, w / m.patch);
    let mut pt_scratch = PtScratch::new();
    let mut inputs: Vec<Input> = [("src", src_kind), ("tgt", tgt_kind)]
        .into_iter()
        .map(|(side, kind)| {
            if kind == "img" {
                let t = fx.f32(&format!("img_{side}.enc.out"));
                let c = *t.shape.last().unwrap();
                Input::Image(
                    Mat::from_vec(t.data, t.shape.iter().product::<usize>() / c, c).unwrap(),
                )
            } else {
                let prefix = format!("pcd_{side}");
                Input::Cloud(
                    m.encoder
                        .forward(
                            &fx.cloud(side),
                            &fx.schedule(&prefix, m.stages),
                            &mut pt_scratch,
                            Par::Seq,
                            &mut unicorrn_nn::NoProbe,
                        )
                        .unwrap(),
                )
            }
        })
        .collect();

    // pcd2pcd's double permutation (§4.4.1) only shows where a fusion layer's curve order is
    // not the identity; make sure the fixture exercises it.
    if direction == "pcd2pcd" {
        let depth = m.fusion.config().depth;
        let exercised = inputs.iter().all(|i| match i {
            Input::Cloud(c) => c.levels.last().is_some_and(|l| {
                l.serialization.rows()[..depth.min(4)]
                    .iter()
                    .any(|r| r.order().iter().enumerate().any(|(j, &p)| j != p))
            }),
            Input::Image(_) => false,
        });
        assert!(
            exercised,
            "{}: every fusion row is the identity order",
            fx.name()
        );
    }

    let mut rec = Recorder::default();
    let fused = {
        let (a, b) = inputs.split_at_mut(1);
        fn side(i: &mut Input, height: usize, width: usize) -> FusionSide<'_> {
            match i {
                Input::Image(t) => FusionSide::Image {
                    tokens: t.as_ref(),
                    height,
                    width,
                },
                Input::Cloud(c) => FusionSide::Points(c),
            }
        }
        m.fusion
            .forward(
                side(&mut a[0], th, tw),
                side(&mut b[0], th, tw),
                &mut FusionScratch::new(),
                Par::Seq,
                &mut rec,
            )
            .unwrap()
    };

    let mut compared = 0;
    for (side, input) in ["src", "tgt"].into_iter().zip(inputs.iter_mut()) {
        let fused_side = if side == "src" {
            &fused.src
        } else {
            &fused.tgt
        };
        match input {
            Input::Image(tokens) => {
                let up = m
                    .image_up
                    .forward(
                        ImageTokens {
                            backbone: tokens.as_ref(),
                            fused: fused_side.as_ref(),
                            height: th,
                            width: tw,
                        },
                        Par::Seq,
                        &mut rec,
                        &format!("fenc.img_up.{side}"),
                    )
                    .unwrap();
                let key = format!("fenc.img_up.{side}.HW");
                if fx.has(&key) {
                    table.compare_exact(
                        format!("{}/{key}", fx.name()),
                        &[up.height as i64, up.width as i64],
                        &fx.i64(&key),
                    );
                    compared += 1;
                }
                let key = "fenc.upscale_patch_coord_map";
                if fx.has(key) {
                    let cell = m.patch / m.image_up.config().factor;
                    let map: Vec<f32> = cell_centres(up.height, up.width, cell)
                        .into_iter()
                        .flatten()
                        .collect();
                    table.compare(format!("{}/{key} ({side})", fx.name()), &map, &fx.f32(key));
                    compared += 1;
                }
            }
            Input::Cloud(cloud) => {
                let prefix = format!("pcd_{side}");
                let last = cloud.levels.len() - 1;
                // The position cache after the fusion (encoder- or fusion-written).
                for r in 0..4 {
                    let key = format!("{prefix}.stage{last}.cache.pos_{r}");
                    if !fx.has(&key) {
                        continue;
                    }
                    let tag = format!("{}/{key}", fx.name());
                    match cloud.positions.get(last, r) {
                        Some(Positions::Grid(g)) => {
                            let ours: Vec<i64> =
                                g.iter().flatten().map(|&v| i64::from(v)).collect();
                            table.compare_exact(tag, &ours, &fx.i64(&key));
                        }
                        Some(Positions::Coord(c)) => {
                            assert!(fx.f32(&key).shape.len() == 2, "{key}");
                            let ours: Vec<f32> = c.iter().flatten().copied().collect();
                            table.compare(format!("{tag} (float)"), &ours, &fx.f32(&key));
                        }
                        None => table.compare(tag, &[], &f32_of(vec![f32::NAN])),
                    }
                    compared += 1;
                }
                let mut up_rec = Recorder {
                    prefix: format!("{prefix}."),
                    tensors: Vec::new(),
                };
                let feat = m
                    .point_up
                    .forward(
                        fused_side.as_ref(),
                        cloud,
                        &mut PointUpsamplerScratch::new(),
                        Par::Seq,
                        &mut up_rec,
                    )
                    .unwrap();
                assert_eq!(up_rec.tensors.last().map(|t| &t.1), Some(&feat.into_vec()));
                rec.tensors.extend(up_rec.tensors);
                let parent = &cloud.levels[last - 1];
                let key = format!("{prefix}.up.out.coord");
                if fx.has(&key) {
                    let coord: Vec<f32> = parent.coord.iter().flatten().copied().collect();
                    table.compare(format!("{}/{key}", fx.name()), &coord, &fx.f32(&key));
                    let key = format!("{prefix}.up.out.offset");
                    let off: Vec<i64> = parent.offsets.iter().map(|&o| o as i64).collect();
                    table.compare_exact(format!("{}/{key}", fx.name()), &off, &fx.i64(&key));
                    compared += 2;
                }
                let key = format!("{prefix}.up.dec.dec0.block0.attn.K");
                if fx.has(&key) {
                    let k = parent.patches.as_ref().map_or(0, |p| p.size()) as i64;
                    table.compare_exact(format!("{}/{key}", fx.name()), &[k], &fx.i64(&key));
                    compared += 1;
                }
            }
        }
    }
    for (name, ours) in &rec.tensors {
        if fx.has(name) {
            table.compare(format!("{}/{name}", fx.name()), ours, &fx.f32(name));
            compared += 1;
        }
    }
    compared
}

#[test]
fn fusion_and_upsamplers_match_the_official_fixtures() {
    let dir = FixtureDir::from_env();
    let mut table = ParityTable::new();
    let mut files = 0;
    for (config_file, suffix) in [("config.json", ""), ("config_noshuffle.json", "_noshuffle")] {
        let modules = load(&dir, config_file);
        for direction in ["img2img", "img2pcd", "pcd2img", "pcd2pcd"] {
            let Some(fx) = dir.direction(&format!("{direction}{suffix}")) else {
                continue;
            };
            let n = check(&fx, &modules, &mut table);
            // Lite files still record fenc.norm.*, the upsampler outputs and the cache.
            assert!(n >= 4, "{}: only {n} tensors compared", fx.name());
            files += 1;
        }
    }
    assert_eq!(files, 7, "expected all seven fixture files");
    assert_all_pass(&table);
}
