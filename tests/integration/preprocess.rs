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

/// The official 2D-3D resize (torchvision v2's antialiased bilinear `Resize` on the uint8
/// image, then the normalisation), recorded by `../shared/fixtures/preprocess/` (or
/// `$UNICORRN_PREPROCESS_FIXTURE`) for a 640×480, a 333×251 (upscaled) and a 1600×1180
/// image: exact on the uint8, within 1e-6 after normalisation.
#[test]
fn the_2d3d_resize_matches_torchvision_bit_for_bit() {
    use unicorrn_model::{SafetensorsFile, prepare_2d3d_rgb8, resize_antialias_rgb8};

    let path = std::env::var_os("UNICORRN_PREPROCESS_FIXTURE").map_or_else(
        || {
            unicorrn_tests::repo_root()
                .join("../shared/fixtures/preprocess/resize_2d3d.safetensors")
        },
        std::path::PathBuf::from,
    );
    let file = SafetensorsFile::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (set UNICORRN_PREPROCESS_FIXTURE)", path.display()));
    let tensor = |key: String| {
        file.raw(&key)
            .unwrap_or_else(|| panic!("{}: no tensor {key}", path.display()))
    };
    let hwc = |chw: &[u8], h: usize, w: usize| -> Vec<u8> {
        (0..h * w)
            .flat_map(|p| (0..3).map(move |c| chw[c * h * w + p]))
            .collect()
    };
    for case in ["a640", "b333", "a1600"] {
        let raw = tensor(format!("{case}.raw_u8_chw"));
        let [3, h, w] = raw.shape[..] else {
            panic!("{case}: raw shape {:?}", raw.shape)
        };
        let image = RgbImage::new(w, h, hwc(raw.bytes, h, w)).unwrap();
        let want = tensor(format!("{case}.resized_u8_chw"));
        let [3, out_h, out_w] = want.shape[..] else {
            panic!("{case}: resized shape {:?}", want.shape)
        };
        let ours = resize_antialias_rgb8(&image, out_w, out_h).unwrap();
        let want_hwc = hwc(want.bytes, out_h, out_w);
        let differing = ours
            .data
            .iter()
            .zip(&want_hwc)
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differing,
            0,
            "{case}: {differing} of {} bytes differ",
            want_hwc.len()
        );
        let normalized = tensor(format!("{case}.normalized_f32_chw"));
        let planar = prepare_2d3d_rgb8(&image, out_w, out_h).unwrap();
        let reference: Vec<f32> = normalized
            .bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let worst = planar
            .data
            .iter()
            .zip(&reference)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst <= 1e-6, "{case}: normalised off by {worst:e}");
    }
}
