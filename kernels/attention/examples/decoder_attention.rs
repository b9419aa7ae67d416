//! Times one decoder attention call at the model's size (5000 queries × 12288 keys, D = 256,
//! one head, value streams appearance 256 + coordinates 4), as the decoder makes it with the
//! position stream pooled from coordinates, and prints GFLOP/s.
//!
//! `cargo run --release -p unicorrn-attention --example decoder_attention [threads] [reps]
//! [query_block key_block]`
use std::time::Instant;

use unicorrn_attention::{AttentionScratch, GaussianParams, gaussian_attention};
use unicorrn_tensor::{Mat, MatMut, Par};

fn filled(rows: usize, cols: usize, seed: u32, amplitude: f32) -> Mat {
    let mut m = Mat::zeros(rows, cols);
    let mut s = seed;
    for v in m.data_mut() {
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *v = amplitude * ((s >> 8) as f32 / (1u32 << 24) as f32 - 0.5);
    }
    m
}

fn main() {
    let mut args = std::env::args().skip(1);
    let threads: usize = args.next().and_then(|v| v.parse().ok()).unwrap_or(2);
    let reps: usize = args.next().and_then(|v| v.parse().ok()).unwrap_or(3);
    let nq: usize = std::env::var("NQ")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5000);
    let nk: usize = std::env::var("NK")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(12288);
    let d = 256;
    let q = filled(nq, d, 1, 2.0);
    let k = filled(nk, d, 2, 2.0);
    let (appearance, coords) = (filled(nk, 256, 3, 2.0), filled(nk, 4, 5, 1.0));
    let values = [appearance.as_ref(), coords.as_ref()];
    let mut outs = [Mat::zeros(nq, 256), Mat::zeros(nq, 4)];
    let params = GaussianParams::for_head_dim(1, d);
    let qb: usize = args.next().and_then(|v| v.parse().ok()).unwrap_or(0);
    let kb: usize = args.next().and_then(|v| v.parse().ok()).unwrap_or(0);
    let mut scratch = if qb > 0 && kb > 0 {
        AttentionScratch::with_block_sizes(qb, kb).expect("nonzero blocks")
    } else {
        AttentionScratch::new()
    };
    let par = if threads > 1 {
        Par::threads(threads)
    } else {
        Par::Seq
    };
    let flops = 2.0 * (nq * nk * (d + 256 + 4)) as f64;
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
        let t = Instant::now();
        gaussian_attention(
            q.as_ref(),
            k.as_ref(),
            &values,
            &mut views,
            params,
            &mut scratch,
            par,
        )
        .expect("shapes agree");
        best = best.min(t.elapsed().as_secs_f64());
    }
    println!(
        "gaussian {nq}x{nk}, D={d}, values 256+4, {threads} thread(s): best {:.3} s, {:.0} GFLOP/s",
        best,
        flops / best / 1e9
    );
}
