//! Times one decoder attention call at the model's size (5000 queries × 12288 keys, D = 256,
//! one head, value streams appearance 256 + coordinates 4), as the decoder makes it with the
//! position stream pooled from coordinates (a `GaussianMemory` prepared from the keys and
//! values, then attended by the queries), and prints GFLOP/s.
//!
//! `cargo run --release -p unicorrn-attention --example decoder_attention [threads] [reps]
//! [--queries N] [--keys N] [--blocks QUERY_BLOCK KEY_BLOCK] [--bf16 amx|avx512bf16|avx2|portable]`
//!
//! Defaults: 2 threads, best of 3, 5000 queries, 12288 keys, the default blocks, f32. With
//! `--bf16` it also prints how far the outputs moved from the f32 ones.
use std::time::Instant;

use unicorrn_attention::{AttentionScratch, Bf16Backend, GaussianMemory, GaussianParams};
use unicorrn_tensor::{Mat, MatMut, Par};

fn filled(rows: usize, cols: usize, seed: u32, amplitude: f32) -> Mat {
    let mut m = Mat::pseudo_random(rows, cols, seed);
    m.data_mut().iter_mut().for_each(|v| *v *= amplitude);
    m
}

/// The options after `[threads] [reps]`.
struct Options {
    queries: usize,
    keys: usize,
    blocks: Option<(usize, usize)>,
    bf16: Option<Bf16Backend>,
}

fn options(mut args: impl Iterator<Item = String>) -> Options {
    let mut o = Options {
        queries: 5000,
        keys: 12288,
        blocks: None,
        bf16: None,
    };
    let number = |v: Option<String>, what: &str| -> usize {
        v.and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("{what} takes a number"))
    };
    while let Some(flag) = args.next() {
        match flag.as_str() {
            "--queries" => o.queries = number(args.next(), "--queries"),
            "--keys" => o.keys = number(args.next(), "--keys"),
            "--blocks" => {
                let qb = number(args.next(), "--blocks");
                o.blocks = Some((qb, number(args.next(), "--blocks")));
            }
            "--bf16" => {
                let name = args.next().unwrap_or_default();
                o.bf16 = Some(name.parse().unwrap_or_else(|e| panic!("--bf16: {e}")));
            }
            other => panic!("unknown option {other}; see the doc comment at the top"),
        }
    }
    o
}

fn main() {
    let mut args = std::env::args().skip(1).peekable();
    let mut positional = || {
        args.next_if(|a| !a.starts_with("--"))
            .and_then(|v| v.parse::<usize>().ok())
    };
    let threads = positional().unwrap_or(2);
    let reps = positional().unwrap_or(3);
    let Options {
        queries: nq,
        keys: nk,
        blocks,
        bf16,
    } = options(args);
    let d = 256;
    let q = filled(nq, d, 1, 2.0);
    let k = filled(nk, d, 2, 2.0);
    let (appearance, coords) = (filled(nk, 256, 3, 2.0), filled(nk, 4, 5, 1.0));
    let values = [appearance.as_ref(), coords.as_ref()];
    let params = GaussianParams::for_head_dim(1, d);
    let mut scratch = match blocks {
        Some((qb, kb)) => AttentionScratch::with_block_sizes(qb, kb).expect("nonzero blocks"),
        None => AttentionScratch::new(),
    };
    let par = if threads > 1 {
        Par::threads(threads)
    } else {
        Par::Seq
    };
    let flops = 2.0 * (nq * nk * (d + 256 + 4)) as f64;
    let mut run = |params: GaussianParams, reps: usize| {
        let mut outs = [Mat::zeros(nq, 256), Mat::zeros(nq, 4)];
        let mut best = f64::INFINITY;
        for _ in 0..reps {
            let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
            let t = Instant::now();
            // As the decoder does: the memory (keys and values) prepared once per layer,
            // then met by its queries (here all of them at once).
            let memory = GaussianMemory::prepare(k.as_ref(), &values, params, &mut scratch, par)
                .expect("keys and values agree");
            memory
                .attend(q.as_ref(), &mut views, &mut scratch, par)
                .expect("shapes agree");
            best = best.min(t.elapsed().as_secs_f64());
        }
        (best, outs)
    };
    let (best, outs) = run(params.with_bf16(bf16), reps);
    let precision = bf16.map_or("f32".to_string(), |b| format!("bf16 ({b})"));
    println!(
        "gaussian {nq}x{nk}, D={d}, values 256+4, {threads} thread(s), {precision}: best {:.3} s, {:.0} GFLOP/s",
        best,
        flops / best / 1e9
    );
    if bf16.is_some() {
        // How far the bf16 products move the outputs from the f32 ones.
        let (_, exact) = run(params, 1);
        for (name, (a, b)) in ["appearance", "coordinates"]
            .iter()
            .zip(outs.iter().zip(&exact))
        {
            let diff = a
                .data()
                .iter()
                .zip(b.data())
                .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
            let scale = b.data().iter().fold(0.0f32, |m, x| m.max(x.abs()));
            println!("  {name}: max |bf16 − f32| {diff:.2e} (max |f32| {scale:.2e})");
        }
    }
}
