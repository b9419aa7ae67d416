//! Image pre-processing against the official fixtures: the raw u8 images normalised and
//! resized with our pipeline must give the recorded network inputs (spec §8.1).

use unicorrn_model::{RgbImage, decode_image, normalize_imagenet, resize_bilinear};
use unicorrn_tests::parity::FixtureDir;

#[test]
fn image_pipeline_matches_the_official_preprocessing() {
    let dir = FixtureDir::from_env();
    let fixture = dir.direction("img2img").expect("img2img fixture");
    for side in ["src", "tgt"] {
        let raw = fixture.u8(&format!("input.{side}_img_raw_u8"));
        let [h, w, 3] = raw.shape[..] else {
            panic!("{side}: raw shape {:?}", raw.shape)
        };
        let reference = fixture.f32(&format!("input.{side}_img"));
        let [1, 3, out_h, out_w] = reference.shape[..] else {
            panic!("{side}: input shape {:?}", reference.shape)
        };
        let img = RgbImage::new(w, h, raw.data).unwrap();
        let ours = resize_bilinear(&normalize_imagenet(&img), out_h, out_w).unwrap();
        assert_eq!(ours.data.len(), reference.data.len());
        let worst = ours
            .data
            .iter()
            .zip(&reference.data)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1.0))
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-6, "{side}: worst relative difference {worst:e}");
        ours.into_vit().unwrap();
    }
}

#[test]
fn the_shared_asset_png_decodes() {
    let path = unicorrn_tests::repo_root().join("../shared/assets/image_a.png");
    let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let img = decode_image(&bytes).unwrap();
    assert!(img.width > 0 && img.height > 0);
    assert_eq!(img.data.len(), img.width * img.height * 3);
    // Truncated data is refused by name, not a panic.
    assert!(decode_image(&bytes[..bytes.len() / 2]).is_err());
}
