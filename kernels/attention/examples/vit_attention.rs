//! Times one ViT self-attention call at the model's size (768 tokens, 16 heads × 64, q, k and v
//! sliced from one fused `qkv` matrix) and prints GFLOP/s.
//!
//! `cargo run --release -p unicorrn-attention --example vit_attention [threads] [reps]
//! [--bf16 amx|avx512bf16|avx2|portable]`
use std::time::Instant;

use unicorrn_attention::{AttentionScratch, Bf16Backend, SdpaParams, sdpa};
use unicorrn_tensor::{Mat, Par};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number =
        |i: usize, default: usize| args.get(i).and_then(|v| v.parse().ok()).unwrap_or(default);
    let (threads, reps) = (number(0, 2), number(1, 20));
    let bf16: Option<Bf16Backend> = args.iter().position(|a| a == "--bf16").map(|i| {
        args.get(i + 1)
            .map_or("", String::as_str)
            .parse()
            .expect("a bf16 backend")
    });
    let (n, heads, dh) = (768, 16, 64);
    let width = heads * dh;
    let mut qkv = Mat::pseudo_random(n, 3 * width, 1);
    qkv.data_mut().iter_mut().for_each(|v| *v *= 2.0);
    let qkv = qkv.as_ref();
    let (q, k, v) = (
        qkv.columns(0, width).expect("q"),
        qkv.columns(width, width).expect("k"),
        qkv.columns(2 * width, width).expect("v"),
    );
    let params = SdpaParams::for_head_dim(heads, dh).with_bf16(bf16);
    let mut out = Mat::zeros(n, width);
    let mut scratch = AttentionScratch::new();
    let par = if threads > 1 {
        Par::threads(threads)
    } else {
        Par::Seq
    };
    let mut best = f64::INFINITY;
    for _ in 0..reps {
        let t = Instant::now();
        sdpa(q, k, v, out.as_mut(), params, &mut scratch, par).expect("shapes agree");
        best = best.min(t.elapsed().as_secs_f64());
    }
    let flops = 4.0 * (n * n * width) as f64;
    let precision = bf16.map_or("f32".to_string(), |b| format!("bf16 ({b})"));
    println!(
        "sdpa {n}x{n}, {heads} heads × {dh}, {threads} thread(s), {precision}: best {:.2} ms, {:.0} GFLOP/s",
        best * 1e3,
        flops / best / 1e9
    );
}
