//! GFLOP/s of `linear` at one shape: `cargo run --release -p unicorrn-tensor --example
//! gemm_rate -- ROWS IN OUT [THREADS] [SECONDS]` (defaults: 1536 1024 3072 1 1.0).
use std::time::Instant;

use unicorrn_tensor::{Mat, Par, linear};

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .filter_map(|v| v.parse().ok())
        .collect();
    let arg = |i: usize, default: f64| args.get(i).copied().unwrap_or(default);
    let (n, k, m) = (
        arg(0, 1536.0) as usize,
        arg(1, 1024.0) as usize,
        arg(2, 3072.0) as usize,
    );
    let threads = arg(3, 1.0) as usize;
    let secs = arg(4, 1.0);
    let (x, w, b) = (
        Mat::pseudo_random(n, k, 1),
        Mat::pseudo_random(m, k, 2),
        vec![0.1; m],
    );
    let mut out = Mat::zeros(n, m);
    let par = if threads > 1 {
        Par::threads(threads)
    } else {
        Par::Seq
    };
    let mut run = || linear(x.as_ref(), w.as_ref(), Some(&b), out.as_mut(), par).expect("shapes");
    run();
    let (start, mut best, mut reps) = (Instant::now(), f64::INFINITY, 0);
    while start.elapsed().as_secs_f64() < secs || reps < 3 {
        let t = Instant::now();
        run();
        best = best.min(t.elapsed().as_secs_f64());
        reps += 1;
    }
    let flops = 2.0 * (n * k * m) as f64;
    println!(
        "{n}x{k}x{m}, {threads} thread(s): {:.0} GFLOP/s (best of {reps})",
        flops / best / 1e9
    );
}
