//! Linear and LayerNorm at the sizes the LARGE model uses.

use core::hint::black_box;
use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_tensor::{Mat, Par, layer_norm_inplace, linear};

fn bench(c: &mut Criterion) {
    // ViT-L qkv projection on one 512×384 image: 768 tokens, 1024 → 3072.
    let x = Mat::pseudo_random(768, 1024, 1);
    let w = Mat::pseudo_random(3072, 1024, 2);
    let b = vec![0.1; 3072];
    let mut out = Mat::zeros(768, 3072);
    let flops = 2.0 * 768.0 * 1024.0 * 3072.0;
    for (name, par) in [("seq", Par::Seq), ("2 threads", Par::threads(2))] {
        c.bench_function(&format!("linear 768x1024->3072 {name}"), |bench| {
            bench.iter(|| {
                linear(x.as_ref(), w.as_ref(), Some(&b), out.as_mut(), par).expect("shapes agree")
            })
        });
    }
    let start = std::time::Instant::now();
    let reps = 10;
    for _ in 0..reps {
        linear(
            x.as_ref(),
            w.as_ref(),
            Some(&b),
            out.as_mut(),
            Par::threads(2),
        )
        .expect("shapes agree");
    }
    let secs = start.elapsed().as_secs_f64() / f64::from(reps);
    println!(
        "linear 768x1024->3072, 2 threads: {:.1} GFLOP/s",
        flops / secs / 1e9
    );

    let mut tokens = Mat::pseudo_random(768, 1024, 3);
    let (lw, lb) = (vec![1.0; 1024], vec![0.0; 1024]);
    c.bench_function("layer_norm 768x1024", |bench| {
        bench.iter(|| {
            layer_norm_inplace(black_box(tokens.as_mut()), &lw, &lb, 1e-6).expect("shapes agree")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
