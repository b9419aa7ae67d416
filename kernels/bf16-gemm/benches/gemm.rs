//! GFLOP/s of `linear_bf16` at the model's shapes, for every backend this machine supports,
//! on one and two threads.
//!
//! `cargo bench -p unicorrn-bf16-gemm` runs everything (AMX, AVX512-BF16, AVX2 and the
//! portable backend, those this CPU has); a word after `--` keeps only the lines containing
//! it (`cargo bench -p unicorrn-bf16-gemm -- amx`, `-- 5000×`). Each figure is the best of
//! several timed calls (the machines are shared; the best is the least noisy), counting
//! `2 · rows · in · out` flops: GFLOP/s of the best wall time, and GFLOP per CPU-second of
//! the process's threads over all the timed calls (Linux; `-` elsewhere), which other load
//! on the machine disturbs less. On two threads the CPU-seconds add up (rayon's waiting
//! workers spin a little too), so a perfect split shows about the one-thread figure.

use core::hint::black_box;
use core::time::Duration;
use std::time::Instant;

use unicorrn_bf16_gemm::{Backend, F32View, F32ViewMut, PackedBf16, linear_bf16, linear_bf16_par};

/// `(rows, in, out)`: the ViT / fusion token counts with the Linear sizes of ViT-L (qkv
/// 1024 → 3072, proj 1024 → 1024, fc1 1024 → 4096, fc2 4096 → 1024), and the decoder's 5000
/// queries at width 256.
const SHAPES: [(usize, usize, usize); 9] = [
    (768, 1024, 3072),
    (768, 1024, 1024),
    (768, 1024, 4096),
    (768, 4096, 1024),
    (1536, 1024, 3072),
    (1536, 1024, 1024),
    (1536, 1024, 4096),
    (1536, 4096, 1024),
    (5000, 256, 256),
];

/// Deterministic values in `[-1, 1)`.
fn pseudo_random(n: usize, seed: u64) -> Vec<f32> {
    let mut state = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    (0..n)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            (state >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        })
        .collect()
}

/// CPU seconds used so far by this process's live threads, from
/// `/proc/self/task/*/schedstat` (nanoseconds on a CPU; rayon's workers live for the whole
/// process). `None` where there is no such file.
fn cpu_seconds() -> Option<f64> {
    let tasks = std::fs::read_dir("/proc/self/task").ok()?;
    let mut ns = 0u64;
    for task in tasks.flatten() {
        let stat = std::fs::read_to_string(task.path().join("schedstat")).ok()?;
        ns += stat.split_whitespace().next()?.parse::<u64>().ok()?;
    }
    Some(ns as f64 * 1e-9)
}

/// The best wall time of repeated calls (at least 3 calls and 0.4 s, at most 50), and
/// their mean CPU time: the kernel counts a running thread's time at scheduler ticks, so
/// only a total over many calls is accurate.
fn best_time(mut f: impl FnMut()) -> (Duration, Option<f64>) {
    f(); // warm-up: page faults, caches, the AMX permission
    let start = Instant::now();
    let cpu_start = cpu_seconds();
    let mut best = Duration::MAX;
    let mut calls = 0u32;
    while calls < 3 || (start.elapsed() < Duration::from_millis(400) && calls < 50) {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed());
        calls += 1;
    }
    let cpu = cpu_start
        .zip(cpu_seconds())
        .map(|(before, after)| (after - before) / f64::from(calls));
    (best, cpu.filter(|&c| c > 0.0))
}

fn main() {
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let backends: Vec<Backend> = Backend::ALL
        .into_iter()
        .filter(|b| match b.check() {
            Ok(()) => true,
            Err(e) => {
                println!("skipping {b}: {e}");
                false
            }
        })
        .collect();
    println!(
        "{:<22} {:<11} {:>7} {:>10} {:>9} {:>11}",
        "shape (rows×in→out)", "backend", "threads", "time", "GFLOP/s", "GFLOP/CPU-s"
    );
    for &(rows, k, n) in &SHAPES {
        let x = pseudo_random(rows * k, 1);
        let w = PackedBf16::from_f32(&pseudo_random(n * k, 2), n, k).expect("weight");
        let bias = pseudo_random(n, 3);
        let mut out = vec![0.0f32; rows * n];
        let flops = 2.0 * (rows * k * n) as f64;
        for &backend in &backends {
            for threads in [1, 2] {
                let label = format!("{rows}×{k}→{n}");
                let line = format!("{label:<22} {:<11} {threads:>7}", backend.name());
                if !filter.is_empty() && !filter.iter().any(|f| line.contains(f.as_str())) {
                    continue;
                }
                let xv = F32View::new(&x, rows, k).expect("x");
                let (time, cpu) = best_time(|| {
                    let o = F32ViewMut::new(&mut out, rows, n).expect("out");
                    if threads == 1 {
                        linear_bf16(black_box(xv), &w, Some(&bias), o, false, backend)
                    } else {
                        linear_bf16_par(black_box(xv), &w, Some(&bias), o, false, backend, threads)
                    }
                    .expect("linear");
                    black_box(&mut out);
                });
                let per_cpu =
                    cpu.map_or_else(|| "-".to_string(), |c| format!("{:.1}", flops / c / 1e9));
                println!(
                    "{line} {:>8.2}ms {:>9.1} {per_cpu:>11}",
                    time.as_secs_f64() * 1e3,
                    flops / time.as_secs_f64() / 1e9
                );
            }
        }
    }
}
