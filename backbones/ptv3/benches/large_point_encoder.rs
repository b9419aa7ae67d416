//! The LARGE stage-2 PTv3 encoder (3 stages, 32/128/512 channels, 1024-point patches) on one
//! 20 000-point cloud (about 9 800 occupied 2 cm voxels) with random weights of the official
//! shapes: seconds per forward.
//!
//! `cargo bench -p unicorrn-ptv3 --bench large_point_encoder` (prints figures; no criterion:
//! one pass takes seconds). `UNICORRN_BENCH_THREADS` sets the threads (default 2),
//! `UNICORRN_BENCH_REPS` the timed repetitions (default 3), `UNICORRN_BENCH_PRECISION=bf16`
//! loads the Linear layers and sparse convolutions in bf16 (on `UNICORRN_BF16_BACKEND`, else
//! the fastest backend).

use std::time::Instant;

use unicorrn_nn::{Bf16Backend, Loader, MemoryWeights, NoProbe, Param, Precision};
use unicorrn_ptv3::{
    ConvScratch, NeighbourMap, OrderSchedule, PointBatch, PtConfig, PtEncoder, PtScratch,
    SparseConv3d, large_stage2_shapes,
};
use unicorrn_tensor::{Mat, Par};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let threads = env("UNICORRN_BENCH_THREADS", 2);
    let reps = env("UNICORRN_BENCH_REPS", 3).max(1);
    let config = PtConfig::large();
    let shapes: Vec<_> = large_stage2_shapes()
        .into_iter()
        .filter(|(k, _)| k.starts_with("pcd_encoder."))
        .collect();
    let t = Instant::now();
    let weights = MemoryWeights::random(&shapes, 7);
    let precision: Precision = std::env::var("UNICORRN_BENCH_PRECISION")
        .map_or(Ok(Precision::F32), |v| v.parse())
        .expect("UNICORRN_BENCH_PRECISION is f32 or bf16");
    let bf16 = (precision == Precision::Bf16)
        .then(|| Bf16Backend::selected().expect("a bf16 backend runs here"));
    let loader = match bf16 {
        Some(backend) => Loader::bf16(&weights, backend),
        None => Loader::new(&weights),
    };
    let encoder = PtEncoder::load(&loader.root().at("pcd_encoder"), &config)
        .expect("LARGE config is consistent");
    let report = loader
        .finish(&["pcd_encoder"])
        .expect("random weights have the official shapes");
    println!(
        "built LARGE point encoder ({} tensors, {precision}{}) with random weights in {:.1} s",
        report.loaded(),
        bf16.map_or(String::new(), |b| format!(" on {b}")),
        t.elapsed().as_secs_f64()
    );

    let batch = PointBatch::sphere(20_000, 0).expect("a valid cloud");
    let mut voxels = batch.grid().to_vec();
    voxels.sort_unstable();
    voxels.dedup();
    let par = Par::threads(threads);
    let schedule = OrderSchedule::Seeded(0);
    let mut scratch = PtScratch::new();
    // Warm-up (grows the scratch, faults in the weights).
    let out = encoder
        .forward(&batch, &schedule, &mut scratch, par, &mut NoProbe)
        .expect("forward");
    let sizes: Vec<usize> = out.levels.iter().map(|l| l.grid.len()).collect();
    let mut times = Vec::new();
    for _ in 0..reps {
        let t = Instant::now();
        encoder
            .forward(&batch, &schedule, &mut scratch, par, &mut NoProbe)
            .expect("forward");
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!(
        "LARGE point encoder, {} points ({} occupied voxels; levels {sizes:?}), {threads} \
         thread(s): median {median:.2} s over {reps} runs (min {:.2}, max {:.2})",
        batch.len(),
        voxels.len(),
        times[0],
        times[times.len() - 1],
    );
    println!("reference PyTorch (f32, this machine class): about 2.5 s for this step");

    // The sparse convolution on its own: a 3x3x3 CPE conv (C -> C, bias) on each level's sites.
    for (level, l) in out.levels.iter().enumerate() {
        let c = l.feat.cols();
        let map = NeighbourMap::build(&l.grid, &l.offsets, 3).expect("valid level");
        let pairs: usize = l.grid.len() + map.taps().iter().map(|t| t.input.len()).sum::<usize>();
        let weight = Param::owned(
            vec![c, 3, 3, 3, c],
            (0..27 * c * c)
                .map(|i| ((i % 97) as f32 - 48.0) * 1e-3)
                .collect(),
        )
        .expect("shape matches");
        let bias = Param::owned(vec![c], vec![0.01; c]).expect("shape matches");
        let conv = SparseConv3d::from_params(weight, Some(bias)).expect("KRSC weight");
        let conv = match bf16 {
            Some(backend) => conv.into_bf16(backend).expect("packs"),
            None => conv,
        };
        let mut y = Mat::zeros(l.grid.len(), c);
        let mut conv_scratch = ConvScratch::default();
        conv.forward(l.feat.as_ref(), &map, y.as_mut(), &mut conv_scratch, par)
            .expect("conv");
        let t = Instant::now();
        let conv_reps = 5;
        for _ in 0..conv_reps {
            conv.forward(l.feat.as_ref(), &map, y.as_mut(), &mut conv_scratch, par)
                .expect("conv");
        }
        let secs = t.elapsed().as_secs_f64() / f64::from(conv_reps);
        let t = Instant::now();
        let _ = NeighbourMap::build(&l.grid, &l.offsets, 3).expect("valid level");
        let build = t.elapsed().as_secs_f64();
        let gflop = 2.0 * pairs as f64 * (c * c) as f64 / 1e9;
        println!(
            "sparse conv 3x3x3, level {level}: {} sites, {c} -> {c} channels, {pairs} active pairs: \
             {:.2} ms ({:.1} GFLOP/s); neighbour map {:.2} ms",
            l.grid.len(),
            secs * 1e3,
            gflop / secs,
            build * 1e3
        );
    }
}
