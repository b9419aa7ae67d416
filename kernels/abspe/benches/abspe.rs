//! The position encoding at the sizes of the LARGE decoder: building `W⁺` for `W (256, 3)`,
//! encoding the image memory positions, decoding the queries' hidden states.

use core::hint::black_box;
use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_abspe::BijectivePosEncoding;
use unicorrn_tensor::Mat;

fn bench(c: &mut Criterion) {
    let w = Mat::pseudo_random(256, 3, 1);
    let b = Mat::pseudo_random(1, 256, 2).into_vec();
    c.bench_function("build (pinv) 256x3", |bench| {
        bench.iter(|| BijectivePosEncoding::new(black_box(w.as_ref()), &b).expect("valid weight"))
    });

    let enc = BijectivePosEncoding::new(w.as_ref(), &b).expect("valid weight");
    let coords = Mat::pseudo_random(12_288, 3, 3);
    let mut codes = Mat::zeros(12_288, 256);
    c.bench_function("encode 12288x3 -> 12288x256", |bench| {
        bench.iter(|| {
            enc.encode(black_box(coords.as_ref()), codes.as_mut())
                .expect("shapes agree")
        })
    });

    let hidden = Mat::pseudo_random(5_000, 256, 4);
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
