//! The LARGE stage-2 image encoder (ViT-L, 24 blocks) on two 512×384 images with random
//! weights of the official shapes: seconds per image pair and achieved GFLOP/s.
//!
//! `cargo bench -p unicorrn-model --bench large_image_encoder` (prints figures; no criterion:
//! one pass takes seconds). `UNICORRN_BENCH_THREADS` sets the threads (default 2),
//! `UNICORRN_BENCH_REPS` the timed repetitions (default 3).

use std::time::Instant;

use unicorrn_model::{Preset, large_stage2_shapes};
use unicorrn_nn::{Loader, MemoryWeights, NoProbe};
use unicorrn_tensor::Par;
use unicorrn_vit::{Image, ImageEncoder, VitConfig, VitScratch};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Multiply-adds ×2 of one image through the encoder.
fn flops(c: &VitConfig, tokens: usize) -> f64 {
    let (n, d, h) = (tokens as f64, c.dim as f64, c.mlp_hidden as f64);
    let patch = 2.0 * n * d * (3 * c.patch_size * c.patch_size) as f64;
    let block =
        2.0 * n * d * 3.0 * d + 2.0 * n * d * d + 2.0 * 2.0 * n * d * h + 2.0 * 2.0 * n * n * d;
    patch + c.depth as f64 * block
}

fn main() {
    let threads = env("UNICORRN_BENCH_THREADS", 2);
    let reps = env("UNICORRN_BENCH_REPS", 3).max(1);
    let config = Preset::LargeStage2
        .config()
        .expect("preset parses")
        .vit()
        .expect("preset has a ViT");
    let shapes: Vec<_> = large_stage2_shapes()
        .into_iter()
        .filter(|(k, _)| k.starts_with("patch_embed.") || k.starts_with("img_encoder."))
        .collect();
    let t = Instant::now();
    let weights = MemoryWeights::random(&shapes, 7);
    let loader = Loader::new(&weights);
    let encoder = ImageEncoder::load(
        &loader.root().at("patch_embed"),
        &loader.root().at("img_encoder"),
        &config,
    )
    .expect("LARGE config is consistent");
    let report = loader
        .finish(&["patch_embed", "img_encoder"])
        .expect("random weights have the official shapes");
    println!(
        "built LARGE image encoder ({} tensors) with random weights in {:.1} s",
        report.loaded(),
        t.elapsed().as_secs_f64()
    );

    let (h, w) = (384, 512);
    let image = |seed: u32| {
        let data = (0..3 * h * w)
            .map(|i| {
                ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 16) as f32 / 32768.0
                    - 1.0
            })
            .collect();
        Image::new(data, h, w).expect("finite image")
    };
    let (a, b) = (image(1), image(2));
    let par = Par::threads(threads);
    let mut scratch = VitScratch::new();
    let per_pair = 2.0 * flops(&config, (h / 16) * (w / 16));
    // Warm-up (grows the scratch, faults in the weights).
    encoder
        .forward(&a, &mut scratch, par, &mut NoProbe)
        .expect("forward");
    let mut times = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        encoder
            .forward(&a, &mut scratch, par, &mut NoProbe)
            .expect("forward");
        encoder
            .forward(&b, &mut scratch, par, &mut NoProbe)
            .expect("forward");
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "LARGE image encoder, two 512x384 images, {threads} thread(s): median {median:.2} s over {reps} runs \
         (min {:.2}, max {:.2}); {:.0} GFLOP per pair -> {:.1} GFLOP/s",
        times[0],
        times[times.len() - 1],
        per_pair / 1e9,
        per_pair / median / 1e9
    );
    println!("reference PyTorch (f32, 2 threads, this machine class): 6.1 s for this step");
}
