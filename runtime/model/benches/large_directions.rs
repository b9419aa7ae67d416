//! The LARGE stage-2 model end to end, with random weights for every key of the official
//! state dict: seconds per direction and the process's peak RSS.
//!
//! * img2img: two 512×384 images, 5000 queries on a pixel grid.
//! * img2pcd: a 512×384 image into a 20 000-point cloud, 5000 pixel queries.
//! * pcd2pcd: two 20 000-point clouds, 5000 queries on source points.
//!
//! `cargo bench -p unicorrn-model --bench large_directions` (prints figures; no criterion:
//! one pass takes seconds). `UNICORRN_BENCH_DIRECTION` picks one direction (`img2img`,
//! `img2pcd`, `pcd2pcd`; default all three — the peak RSS is then the largest of them),
//! `UNICORRN_BENCH_THREADS` the threads (default 2), `UNICORRN_BENCH_REPS` the timed
//! repetitions (default 1), `UNICORRN_BENCH_CHUNK` the query chunk (default 1024).

use std::time::Instant;

use unicorrn_model::{ForwardOptions, Input, Preset, UniCorrn, large_stage2_shapes};
use unicorrn_nn::{MemoryWeights, NoProbe};
use unicorrn_ptv3::PointBatch;
use unicorrn_tensor::{Mat, Par};
use unicorrn_vit::Image;

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Peak resident set size so far (`VmHWM`), in MiB.
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// A deterministic pseudo-random image in about [-1, 1].
fn image(h: usize, w: usize, seed: u32) -> Image {
    let data = (0..3 * h * w)
        .map(|i| {
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) >> 16) as f32 / 32768.0 - 1.0
        })
        .collect();
    Image::new(data, h, w).expect("finite image")
}

/// `n` points on a sphere of radius 0.59 (a closed surface, like a scan), grid-sampled at
/// 2 cm with the official truncation toward zero, shifted to start at 0 (as the PTv3 bench).
fn cloud(n: usize, seed: u64) -> PointBatch {
    let mut state = 0x1234_5678_9abc_def0u64 ^ seed;
    let mut uniform = move || {
        state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    };
    let coord: Vec<[f32; 3]> = (0..n)
        .map(|_| {
            let z = 2.0 * uniform() - 1.0;
            let phi = 2.0 * core::f64::consts::PI * uniform();
            let rho = (1.0 - z * z).sqrt();
            [rho * phi.cos(), rho * phi.sin(), z].map(|v| (0.59 * v) as f32)
        })
        .collect();
    let cells: Vec<[i32; 3]> = coord
        .iter()
        .map(|p| p.map(|v| (f64::from(v) / 0.02).trunc() as i32))
        .collect();
    let min = cells.iter().fold([i32::MAX; 3], |m, c| {
        [m[0].min(c[0]), m[1].min(c[1]), m[2].min(c[2])]
    });
    let grid = cells
        .iter()
        .map(|c| [c[0] - min[0], c[1] - min[1], c[2] - min[2]])
        .collect();
    PointBatch::from_points(coord, grid, vec![n]).expect("a valid cloud")
}

/// `n` pixel queries on a regular grid over a `w × h` image (cell centres).
fn pixel_grid(w: usize, h: usize, n: usize) -> Mat {
    let cols = ((n as f64 * w as f64 / h as f64).sqrt().ceil() as usize).max(1);
    let rows = n.div_ceil(cols);
    let data = (0..n)
        .flat_map(|i| {
            let (r, c) = (i / cols, i % cols);
            [
                (c as f32 + 0.5) * w as f32 / cols as f32,
                (r as f32 + 0.5) * h as f32 / rows as f32,
            ]
        })
        .collect();
    Mat::from_vec(data, n, 2).expect("n rows of 2")
}

/// `n` point queries: every `len / n`-th source point.
fn point_queries(cloud: &PointBatch, n: usize) -> Mat {
    let step = (cloud.len() / n).max(1);
    let data: Vec<f32> = cloud
        .coord()
        .iter()
        .step_by(step)
        .take(n)
        .flatten()
        .copied()
        .collect();
    let rows = data.len() / 3;
    Mat::from_vec(data, rows, 3).expect("rows of 3")
}

fn main() {
    let threads = env("UNICORRN_BENCH_THREADS", 2);
    let reps = env("UNICORRN_BENCH_REPS", 1).max(1);
    let chunk = env("UNICORRN_BENCH_CHUNK", 1024).max(1);
    let only = std::env::var("UNICORRN_BENCH_DIRECTION").ok();
    let config = Preset::LargeStage2.config().expect("preset parses");
    let t = Instant::now();
    let weights = MemoryWeights::random(&large_stage2_shapes(), 7);
    let (model, report) = UniCorrn::load(&config, &weights).expect("random weights fit LARGE");
    println!(
        "built LARGE UniCorrn ({} tensors) with random weights in {:.1} s; peak RSS {:.0} MiB",
        report.loaded(),
        t.elapsed().as_secs_f64(),
        peak_rss_mib()
    );

    let (h, w, n_points, n_queries) = (384, 512, 20_000, 5000);
    let options = ForwardOptions {
        par: Par::threads(threads),
        query_chunk: chunk,
        ..ForwardOptions::default()
    };
    let (img_a, img_b) = (image(h, w, 1), image(h, w, 2));
    let (pcd_a, pcd_b) = (cloud(n_points, 1), cloud(n_points, 2));
    let pixels = pixel_grid(w, h, n_queries);
    let points = point_queries(&pcd_a, n_queries);
    let directions: [(&str, Input<'_>, Input<'_>, &Mat); 3] = [
        (
            "img2img",
            Input::Image(&img_a),
            Input::Image(&img_b),
            &pixels,
        ),
        (
            "img2pcd",
            Input::Image(&img_a),
            Input::Cloud(&pcd_b),
            &pixels,
        ),
        (
            "pcd2pcd",
            Input::Cloud(&pcd_a),
            Input::Cloud(&pcd_b),
            &points,
        ),
    ];
    for (name, src, tgt, queries) in directions {
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let mut times = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let out = model
                .forward(src, tgt, queries.as_ref(), &options, &mut NoProbe)
                .expect("forward");
            times.push(t.elapsed().as_secs_f64());
            assert_eq!(out.info.len(), queries.rows());
        }
        times.sort_by(f64::total_cmp);
        println!(
            "LARGE {name}, {} queries, {threads} thread(s), chunk {chunk}: median {:.2} s over \
             {reps} run(s) (min {:.2}, max {:.2}); peak RSS so far {:.0} MiB",
            queries.rows(),
            times[times.len() / 2],
            times[0],
            times[times.len() - 1],
            peak_rss_mib()
        );
    }
}
