//! The position encoding at the sizes of the LARGE decoder: building `W⁺` for `W (256, 3)`,
//! encoding the image memory positions, decoding the queries' hidden states.

use core::hint::black_box;
use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_abspe::BijectivePosEncoding;
use unicorrn_tensor::Mat;

fn filled(rows: usize, cols: usize, seed: u32) -> Mat {
    let mut m = Mat::zeros(rows, cols);
    let mut s = seed;
    for v in m.data_mut() {
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        *v = (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5;
    }
    m
}

fn bench(c: &mut Criterion) {
    let w = filled(256, 3, 1);
    let b = filled(1, 256, 2).into_vec();
    c.bench_function("build (pinv) 256x3", |bench| {
        bench.iter(|| BijectivePosEncoding::new(black_box(w.as_ref()), &b).expect("valid weight"))
    });

    let enc = BijectivePosEncoding::new(w.as_ref(), &b).expect("valid weight");
    let coords = filled(12_288, 3, 3);
    let mut codes = Mat::zeros(12_288, 256);
    c.bench_function("encode 12288x3 -> 12288x256", |bench| {
        bench.iter(|| {
            enc.encode(black_box(coords.as_ref()), codes.as_mut())
                .expect("shapes agree")
        })
    });

    let hidden = filled(5_000, 256, 4);
    let mut decoded = Mat::zeros(5_000, 3);
    c.bench_function("decode 5000x256 -> 5000x3", |bench| {
        bench.iter(|| {
            enc.decode(black_box(hidden.as_ref()), decoded.as_mut())
                .expect("shapes agree")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
