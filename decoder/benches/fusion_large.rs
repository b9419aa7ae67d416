//! LARGE feature fusion (12 blocks, width 768) and the 2D upsampler for img2img: two
//! 512 × 384 images' worth of backbone tokens (24 × 32 = 768 each), random weights with the
//! LARGE shapes, 2 threads. Prints seconds per run (no criterion: one run takes seconds).
#![allow(
    clippy::std_instead_of_core,
    clippy::unwrap_used,
    reason = "a benchmark binary"
)]

use std::time::Instant;

use unicorrn_decoder::fusion::{FusionConfig, FusionEncoder, FusionScratch, FusionSide};
use unicorrn_decoder::large_stage2_shapes;
use unicorrn_decoder::upsample::{ImageTokens, ImageUpsampler, ImageUpsamplerConfig};
use unicorrn_nn::{Loader, MemoryWeights, NoProbe};
use unicorrn_tensor::{Mat, Par};

fn main() {
    let fusion_config = FusionConfig::LARGE;
    let up_config = ImageUpsamplerConfig::LARGE;
    let shapes: Vec<_> = large_stage2_shapes()
        .into_iter()
        .filter(|(k, _)| {
            k.starts_with("feat_encoder.") && !k.starts_with("feat_encoder.pcd_upsampler.")
        })
        .collect();
    let weights = MemoryWeights::random(&shapes, 7);
    let loader = Loader::new(&weights);
    let root = loader.root().at("feat_encoder");
    let fusion = FusionEncoder::load(&root, &fusion_config).expect("fusion loads");
    let upsampler = ImageUpsampler::load(&root.at("img_upsampler"), &up_config).expect("upsampler");
    let report = loader
        .finish(&["feat_encoder"])
        .expect("random LARGE weights fit");
    println!("fusion_large: {report}");

    let (h, w) = (384 / 16, 512 / 16);
    let c = fusion_config.image_channels;
    let tokens = |seed: u32| {
        let data = (0..h * w * c)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 2000) as f32 / 1000.0
                    - 1.0
            })
            .collect();
        Mat::from_vec(data, h * w, c).expect("token shape")
    };
    let (src, tgt) = (tokens(1), tokens(2));
    let par = Par::threads(2);
    let mut scratch = FusionScratch::new();
    for run in 0..3 {
        let start = Instant::now();
        let fused = fusion
            .forward(
                FusionSide::Image {
                    tokens: src.as_ref(),
                    height: h,
                    width: w,
                },
                FusionSide::Image {
                    tokens: tgt.as_ref(),
                    height: h,
                    width: w,
                },
                &mut scratch,
                par,
                &mut NoProbe,
            )
            .expect("fusion runs");
        let fused_s = start.elapsed().as_secs_f64();
        for (backbone, f) in [(&src, &fused.src), (&tgt, &fused.tgt)] {
            upsampler
                .forward(
                    ImageTokens {
                        backbone: backbone.as_ref(),
                        fused: f.as_ref(),
                        height: h,
                        width: w,
                    },
                    par,
                    &mut NoProbe,
                    "img_up",
                )
                .expect("upsampler runs");
        }
        let total = start.elapsed().as_secs_f64();
        println!(
            "fusion_large img2img run {run}: fusion {fused_s:.3} s, fusion + 2 upsamplers {total:.3} s"
        );
    }
}
