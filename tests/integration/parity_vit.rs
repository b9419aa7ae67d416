//! Parity of the CroCo-v2 image encoder with the official fixtures: patch tokens and
//! positions, every block, `enc.out`, for every image of every direction that has one.

use unicorrn_model::ModelConfig;
use unicorrn_nn::Loader;
use unicorrn_tensor::Par;
use unicorrn_tests::parity::{FixtureDir, ParityTable, assert_all_pass};
use unicorrn_vit::{Image, ImageEncoder, PatchEmbed, VitConfig, VitScratch};

use crate::parity_ptv3::Recorder;

/// The image encoder's part of the fixture directory's `config.json`.
fn fixture_vit(dir: &FixtureDir) -> VitConfig {
    let text = std::fs::read_to_string(dir.path().join("config.json")).expect("config.json");
    let config = ModelConfig::from_json(&text).expect("config.json parses");
    config.vit().expect("config.json has an image encoder")
}

/// The image encoder, from `patch_embed` and `img_encoder` of `loader`.
fn load_encoder(loader: &Loader<'_>, vit: &VitConfig) -> ImageEncoder {
    ImageEncoder::load(
        &loader.root().at("patch_embed"),
        &loader.root().at("img_encoder"),
        vit,
    )
    .expect("image encoder weights")
}

#[test]
fn image_encoder_matches_the_official_fixtures() {
    let dir = FixtureDir::from_env();
    let vit = fixture_vit(&dir);
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let encoder = load_encoder(&loader, &vit);
    let report = loader
        .finish(&["patch_embed", "img_encoder"])
        .expect("image encoder weights load cleanly");
    assert_eq!(report.loaded(), 2 + 12 * vit.depth + 2, "{report}");

    let mut table = ParityTable::new();
    let mut scratch = VitScratch::new();
    let mut images = 0;
    for direction in ["img2img", "img2pcd", "pcd2img"] {
        let Some(fx) = dir.direction(direction) else {
            continue;
        };
        for side in ["src", "tgt"] {
            let key = format!("input.{side}_img");
            if !fx.has(&key) {
                continue;
            }
            let input = fx.f32(&key);
            let (h, w) = (input.shape[2], input.shape[3]);
            let image = Image::new(input.data.clone(), h, w).unwrap();
            let mut rec = Recorder {
                prefix: format!("img_{side}"),
                tensors: Vec::new(),
            };
            let out = encoder
                .forward(&image, &mut scratch, Par::Seq, &mut rec)
                .unwrap();
            for (name, ours) in &rec.tensors {
                table.compare(format!("{direction}/{name}"), ours, &fx.f32(name));
            }
            let pos: Vec<i64> = PatchEmbed::positions(out.rows, out.cols)
                .iter()
                .flat_map(|p| [i64::from(p[0]), i64::from(p[1])])
                .collect();
            table.compare_exact(
                format!("{direction}/img_{side}.patch_embed.pos"),
                &pos,
                &fx.i64(&format!("img_{side}.patch_embed.pos")),
            );
            images += 1;
        }
    }
    assert!(
        images >= 4,
        "expected the images of img2img, img2pcd and pcd2img, found {images}"
    );
    assert_all_pass(&table);
}

#[test]
fn two_threads_give_the_same_tokens() {
    let dir = FixtureDir::from_env();
    let vit = fixture_vit(&dir);
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let encoder = load_encoder(&loader, &vit);
    let fx = dir.direction("img2img").expect("img2img fixture");
    let input = fx.f32("input.src_img");
    let image = Image::new(input.data.clone(), input.shape[2], input.shape[3]).unwrap();
    let mut s = VitScratch::new();
    let seq = encoder
        .forward(&image, &mut s, Par::Seq, &mut unicorrn_nn::NoProbe)
        .unwrap();
    let par = encoder
        .forward(&image, &mut s, Par::threads(2), &mut unicorrn_nn::NoProbe)
        .unwrap();
    let diff = seq
        .tokens
        .data()
        .iter()
        .zip(par.tokens.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-5, "threads changed the output by {diff}");
}

#[test]
fn bad_images_are_named_errors() {
    assert!(Image::new(vec![0.0; 10], 2, 2).is_err());
    assert!(
        Image::new(vec![f32::NAN; 12], 2, 2)
            .unwrap_err()
            .to_string()
            .contains("channel 0, row 0, column 0")
    );
}

/// The pair batch (both images' tokens through each block as one GEMM) gives each image's
/// `enc.out` bit for bit as encoding it alone, on one and two threads, and so matches the
/// fixture too.
#[test]
fn the_pair_batch_encodes_each_image_as_alone() {
    let dir = FixtureDir::from_env();
    let vit = fixture_vit(&dir);
    let weights = dir.weights();
    let loader = Loader::new(&weights);
    let encoder = load_encoder(&loader, &vit);
    let fx = dir
        .direction("img2img")
        .expect("every fixture set has img2img");
    let images: Vec<Image> = ["src", "tgt"]
        .map(|side| {
            let input = fx.f32(&format!("input.{side}_img"));
            Image::new(input.data.clone(), input.shape[2], input.shape[3]).unwrap()
        })
        .into();
    let mut table = ParityTable::new();
    let mut scratch = VitScratch::new();
    for par in [Par::Seq, Par::threads(2)] {
        let pair = encoder
            .forward_pair([&images[0], &images[1]], &mut scratch, par)
            .unwrap();
        for (i, side) in ["src", "tgt"].into_iter().enumerate() {
            let alone = encoder
                .forward(&images[i], &mut scratch, par, &mut unicorrn_nn::NoProbe)
                .unwrap();
            assert_eq!(pair[i].tokens, alone.tokens, "{side} with {par:?}");
            assert_eq!((pair[i].rows, pair[i].cols), (alone.rows, alone.cols));
            table.compare(
                format!("img2img/img_{side}.enc.out ({par:?}, pair)"),
                pair[i].tokens.data(),
                &fx.f32(&format!("img_{side}.enc.out")),
            );
        }
    }
    assert_all_pass(&table);
}
