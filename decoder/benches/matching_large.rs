//! The LARGE matching decoder (8 blocks, descriptor 256, position code 256) for img2img:
//! 5000 pixel queries over the 96 × 128 = 12288 upsampled target cells of a 512 × 384 image,
//! random weights with the official shapes, 2 threads. Prints seconds per run for both ways
//! of evaluating the position stream, and the process's peak memory (Linux `VmHWM`). No
//! criterion: one run takes seconds.
//!
//! `UNICORRN_BENCH_THREADS` sets the threads (default 2), `UNICORRN_BENCH_REPS` the timed
//! repetitions (default 3), `UNICORRN_BENCH_QUERIES` the query count (default 5000).
#![allow(
    clippy::std_instead_of_core,
    clippy::unwrap_used,
    reason = "a benchmark binary"
)]

use std::time::Instant;

use unicorrn_decoder::large_stage2_shapes;
use unicorrn_decoder::matching::{
    DecoderInputs, MatchingConfig, Memory, PositionStream, QueryDecoder, RunOptions, Source,
};
use unicorrn_nn::{Loader, MemoryWeights, NoProbe};
use unicorrn_tensor::{Mat, Par};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Peak resident memory in MiB, if the platform tells.
fn peak_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Deterministic values in [-1, 1).
fn pseudo(n: usize, seed: u32) -> Vec<f32> {
    (0..n)
        .map(|i| {
            ((i as u32).wrapping_mul(2_654_435_761).wrapping_add(seed) % 2000) as f32 / 1000.0 - 1.0
        })
        .collect()
}

fn main() {
    let threads = env("UNICORRN_BENCH_THREADS", 2);
    let reps = env("UNICORRN_BENCH_REPS", 3).max(1);
    let nq = env("UNICORRN_BENCH_QUERIES", 5000);
    let config = MatchingConfig::LARGE;
    let shapes: Vec<_> = large_stage2_shapes()
        .into_iter()
        .filter(|(k, _)| k.starts_with("decoder."))
        .collect();
    let weights = MemoryWeights::random(&shapes, 7);
    let loader = Loader::new(&weights);
    let decoder = QueryDecoder::load(&loader.root().at("decoder"), &config).expect("decoder");
    let report = loader
        .finish(&["decoder"])
        .expect("random weights have the official shapes");
    println!("matching_large: {report}");

    let (h, w, c) = (
        384 / config.cell_size,
        512 / config.cell_size,
        config.in_dim,
    );
    let src = Mat::from_vec(pseudo(h * w * c, 1), h * w, c).expect("source shape");
    let tgt = Mat::from_vec(pseudo(h * w * c, 2), h * w, c).expect("memory shape");
    let mut coord = Mat::zeros(h * w, 2);
    for row in 0..h {
        for col in 0..w {
            coord
                .row_mut(row * w + col)
                .copy_from_slice(&[(col as f32 + 0.5) / w as f32, (row as f32 + 0.5) / h as f32]);
        }
    }
    let queries: Vec<f32> = pseudo(nq * 2, 3)
        .chunks(2)
        .flat_map(|p| [(p[0] + 1.0) * 256.0, (p[1] + 1.0) * 192.0])
        .collect();
    let queries = Mat::from_vec(queries, nq, 2).expect("query shape");
    let par = Par::threads(threads);
    for stream in [PositionStream::Values, PositionStream::FromCoordinates] {
        let options = RunOptions {
            position_stream: stream,
            ..RunOptions::default()
        };
        for run in 0..=reps {
            let start = Instant::now();
            let matches = decoder
                .forward(
                    DecoderInputs {
                        source: Source::Image {
                            feat: src.as_ref(),
                            height: h,
                            width: w,
                        },
                        memory: Memory::Image {
                            feat: tgt.as_ref(),
                            coord: coord.as_ref(),
                            height: h,
                            width: w,
                        },
                        queries: queries.as_ref(),
                    },
                    &options,
                    &mut NoProbe,
                    par,
                )
                .expect("decoder runs");
            let secs = start.elapsed().as_secs_f64();
            let label = if run == 0 { "warm-up" } else { "run" };
            println!(
                "{stream:?} {label} {run}: {secs:.3} s for {nq} queries × {} memory tokens, \
                 {} layers, {threads} threads (corr[0] = {:?})",
                h * w,
                config.depth,
                matches.corr.row(0)
            );
        }
    }
    if let Some(mib) = peak_mib() {
        println!("peak resident memory: {mib:.0} MiB (weights and inputs included)");
    }
}
