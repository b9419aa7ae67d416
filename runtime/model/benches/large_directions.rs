//! The LARGE stage-2 model end to end, with random weights for every key of the official
//! state dict: seconds per direction and stage, and the process's peak RSS.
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
//! `unicorrn bench` runs the same setup with more reporting.

use std::time::Instant;

use unicorrn_model::bench::{BenchInputs, Direction, random_large_model};
use unicorrn_model::{ForwardOptions, STAGE_NAMES};
use unicorrn_tensor::Par;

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

fn main() {
    let threads = env("UNICORRN_BENCH_THREADS", 2);
    let reps = env("UNICORRN_BENCH_REPS", 1).max(1);
    let chunk = env("UNICORRN_BENCH_CHUNK", 1024).max(1);
    let only = std::env::var("UNICORRN_BENCH_DIRECTION").ok();
    let t = Instant::now();
    let model = random_large_model(7).expect("random weights fit LARGE");
    println!(
        "built LARGE UniCorrn with random weights in {:.1} s; peak RSS {:.0} MiB",
        t.elapsed().as_secs_f64(),
        peak_rss_mib()
    );
    let options = ForwardOptions {
        par: Par::threads(threads),
        query_chunk: chunk,
        ..ForwardOptions::default()
    };
    let inputs = BenchInputs::new().expect("bench inputs");
    for direction in Direction::ALL {
        let name = direction.name();
        if only.as_deref().is_some_and(|o| o != name) {
            continue;
        }
        let (src, tgt, queries) = inputs.direction(direction);
        let mut runs = Vec::new();
        for _ in 0..reps {
            let t = Instant::now();
            let (out, stages) = model
                .forward_timed(src, tgt, queries.as_ref(), &options, None)
                .expect("forward");
            runs.push((t.elapsed().as_secs_f64(), stages));
            assert_eq!(out.info.len(), queries.rows());
        }
        runs.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (median, stages) = &runs[runs.len() / 2];
        let breakdown: Vec<String> = STAGE_NAMES
            .iter()
            .zip(stages.as_array())
            .filter(|(_, t)| !t.is_zero())
            .map(|(n, t)| format!("{n} {:.2}", t.as_secs_f64()))
            .collect();
        println!(
            "LARGE {name}, {} queries, {threads} thread(s), chunk {chunk}: median {median:.2} s \
             over {reps} run(s) (min {:.2}, max {:.2}); [{}]; peak RSS so far {:.0} MiB",
            queries.rows(),
            runs[0].0,
            runs[runs.len() - 1].0,
            breakdown.join(", "),
            peak_rss_mib()
        );
    }
}
