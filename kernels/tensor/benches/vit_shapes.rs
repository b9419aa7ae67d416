//! `linear` at the ViT-L shapes (768 or 1536 tokens), one thread and two; the same product
//! from weights packed once (`PackedMat`, one thread, and two threads on halves of the rows
//! with no barrier between them); and faer's `matmul` with its own two-thread parallelism,
//! as `linear` ran before it had its own kernel.
//!
//! `cargo bench -p unicorrn-tensor --bench vit_shapes` (prints GFLOP/s; no criterion).
//! `VIT_SHAPES_SECS` sets the seconds spent per case (default 0.6), `VIT_SHAPES_ROWS` the
//! token counts (default `768,1536`; `0` for none). It also times the element-wise work of
//! a block (GELU, the attention's `exp`, LayerNorm) on one thread. The fusion, upsampler and
//! decoder shapes follow (`VIT_SHAPES_ONLY=1` skips them).

use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef};
use unicorrn_tensor::{
    Mat, Par, Store, gelu_inplace, layer_norm_inplace, linear, math, matmul_packed,
};

/// Fastest of the runs of `f` filling about `secs` seconds.
fn best_secs(secs: f64, mut f: impl FnMut()) -> f64 {
    f();
    let start = Instant::now();
    let mut best = f64::INFINITY;
    while best.is_infinite() || start.elapsed().as_secs_f64() < secs {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    best
}

/// CPU seconds used by this process's live threads, from `/proc/self/task/*/schedstat`
/// (nanoseconds on a CPU; rayon's workers live for the whole process).
fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    let mut ns = 0u64;
    for task in tasks.flatten() {
        let stat = std::fs::read_to_string(task.path().join("schedstat")).unwrap_or_default();
        ns += stat
            .split_whitespace()
            .next()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0);
    }
    ns as f64 * 1e-9
}

fn main() {
    let secs: f64 = std::env::var("VIT_SHAPES_SECS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.6);
    let rows: Vec<usize> = std::env::var("VIT_SHAPES_ROWS")
        .unwrap_or_else(|_| "768,1536".into())
        .split(',')
        .filter_map(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .collect();
    let shapes = [
        ("qkv", 1024, 3072),
        ("proj", 1024, 1024),
        ("fc1", 1024, 4096),
        ("fc2", 4096, 1024),
    ];
    let names = ["ours seq", "ours 2t", "packed seq", "packed 2t", "faer 2t"];
    // The element-wise work of one ViT-L block on one image, one thread (as the block runs it).
    // In-place ops start from the same input every run (repeated GELU would drift to zero and
    // repeated exp saturate); the copy is part of the time, as it is small next to the op.
    let hidden_input = Mat::pseudo_random(768, 4096, 7);
    let mut hidden = hidden_input.clone();
    let gelu = best_secs(secs, || {
        hidden.data_mut().copy_from_slice(hidden_input.data());
        for i in 0..hidden.rows() {
            gelu_inplace(hidden.row_mut(i));
        }
    });
    let logits_input = Mat::pseudo_random(768, 768, 8);
    let mut logits = logits_input.clone();
    let exp = best_secs(secs, || {
        logits.data_mut().copy_from_slice(logits_input.data());
        math::exp_inplace(logits.data_mut())
    });
    let mut tokens = Mat::pseudo_random(768, 1024, 9);
    let (lw, lb) = (vec![1.0; 1024], vec![0.0; 1024]);
    let norm = best_secs(secs, || {
        layer_norm_inplace(tokens.as_mut(), &lw, &lb, 1e-6).expect("shapes agree")
    });
    println!(
        "one thread: GELU 768x4096 {:.2} ms ({:.0} M/s); exp 768x768 {:.2} ms ({:.0} M/s); \
         LayerNorm 768x1024 {:.2} ms",
        gelu * 1e3,
        768.0 * 4096.0 / gelu / 1e6,
        exp * 1e3,
        768.0 * 768.0 / exp / 1e6,
        norm * 1e3
    );
    println!(
        "per image pair (48 blocks): GELU {:.2} s, attention exp (x16 heads) {:.2} s, \
         LayerNorm (x2) {:.2} s",
        48.0 * gelu,
        48.0 * 16.0 * exp,
        96.0 * norm
    );
    println!("GFLOP/s, best wall (GFLOP per CPU-second); variants run round-robin");
    println!("{:>26} {}", "", names.map(|n| format!("{n:>18}")).join(""));
    // The ViT shapes at each row count, then the model's other large products at their own
    // rows: fusion (dim 768, both sides of an image pair), the 2D upsampler's MLP (1792 ->
    // 7168 -> 8192 on one image's 768 tokens) and the decoder's projections (a 1024-query
    // chunk, and 5000 queries at once).
    let mut cases: Vec<(&str, usize, usize, usize)> = rows
        .iter()
        .flat_map(|&n| shapes.iter().map(move |&(name, k, m)| (name, n, k, m)))
        .collect();
    if std::env::var("VIT_SHAPES_ONLY").is_err() {
        cases.extend([
            ("fusion qkv", 1536, 768, 2304),
            ("fusion fc1", 1536, 768, 3072),
            ("fusion fc2", 1536, 3072, 768),
            ("up fc1", 768, 1792, 7168),
            ("up fc2", 768, 7168, 8192),
            ("dec proj", 1024, 256, 256),
            ("dec mlp", 1024, 256, 1024),
            ("dec proj", 5000, 256, 256),
        ]);
    }
    for (name, n, k, m) in cases {
        {
            let x = Mat::pseudo_random(n, k, 1);
            let w = Mat::pseudo_random(m, k, 2);
            let packed = unicorrn_tensor::PackedMat::transposed(w.as_ref());
            let b = vec![0.1; m];
            let mut out = Mat::zeros(n, m);
            let flops = 2.0 * (n * k * m) as f64;
            let two = faer::Par::rayon(2);
            let variant = |v: usize, out: &mut Mat| match v {
                0 | 1 => {
                    let par = if v == 0 { Par::Seq } else { Par::threads(2) };
                    linear(x.as_ref(), w.as_ref(), Some(&b), out.as_mut(), par)
                        .expect("shapes agree");
                }
                2 => {
                    matmul_packed(
                        x.as_ref(),
                        &packed,
                        0..k,
                        0..m,
                        out.as_mut(),
                        Store::Overwrite,
                    )
                    .expect("shapes agree");
                }
                3 => {
                    // Weights packed once: each thread takes half the rows, no barrier.
                    let half = (n / 2).next_multiple_of(12).min(n);
                    let (top, bottom) = out.data_mut().split_at_mut(half * m);
                    let (xt, xb) = x.data().split_at(half * k);
                    std::thread::scope(|s| {
                        for (xs, os) in [(xt, top), (xb, bottom)] {
                            let packed = &packed;
                            s.spawn(move || {
                                let rows = xs.len() / k;
                                let xs = unicorrn_tensor::MatRef::new(xs, rows, k).expect("shape");
                                let os = unicorrn_tensor::MatMut::new(os, rows, m).expect("shape");
                                matmul_packed(xs, packed, 0..k, 0..m, os, Store::Overwrite)
                                    .expect("shapes");
                            });
                        }
                    });
                }
                _ => {
                    // What `linear` did before: faer's own parallel matmul.
                    let dst = MatMut::from_column_major_slice_mut(out.data_mut(), m, n);
                    let rhs = MatRef::from_column_major_slice(x.data(), k, n);
                    let lhs = MatRef::from_column_major_slice(w.data(), k, m).transpose();
                    matmul(dst, Accum::Replace, lhs, rhs, 1.0f32, two);
                }
            };
            let mut best = vec![f64::INFINITY; names.len()];
            let mut cpu = vec![0.0; names.len()];
            let mut count = vec![0usize; names.len()];
            for v in 0..names.len() {
                variant(v, &mut out);
            }
            let start = Instant::now();
            while start.elapsed().as_secs_f64() < secs * names.len() as f64 || count[0] < 3 {
                for v in 0..names.len() {
                    let c0 = cpu_seconds();
                    let t = Instant::now();
                    variant(v, &mut out);
                    best[v] = best[v].min(t.elapsed().as_secs_f64());
                    cpu[v] += cpu_seconds() - c0;
                    count[v] += 1;
                }
            }
            let cells: Vec<String> = (0..names.len())
                .map(|v| {
                    format!(
                        "{:>9.0} ({:>4.0}/c)",
                        flops / best[v] / 1e9,
                        flops * count[v] as f64 / cpu[v] / 1e9
                    )
                })
                .collect();
            println!("{:>26} {}", format!("{name} {n}x{k}x{m}"), cells.join(""));
        }
    }
}
