//! Gaussian kNN pooling at the decoder's size: 5000 queries over 20 000 points, k = 4,
//! 256 feature channels; brute force against the k-d tree, and the tree build on its own.

use core::hint::black_box;
use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_knn::{GaussianKnn, KnnIndex, pool_reference};
use unicorrn_tensor::{Mat, Par};

fn bench(c: &mut Criterion) {
    let points = Mat::pseudo_random(20_000, 3, 1);
    let features = Mat::pseudo_random(20_000, 256, 2);
    let queries = Mat::pseudo_random(5_000, 3, 3);
    let sampler = GaussianKnn::new(4, 0.05).expect("valid parameters");
    let mut out = Mat::zeros(5_000, 256);

    c.bench_function("knn tree build 20000", |b| {
        b.iter(|| KnnIndex::new(black_box(points.as_ref())).expect("valid points"))
    });

    let index = KnnIndex::new(points.as_ref()).expect("valid points");
    for (name, par) in [("seq", Par::Seq), ("2 threads", Par::threads(2))] {
        c.bench_function(
            &format!("knn pool tree 5000q x 20000p k4 c256 {name}"),
            |b| {
                b.iter(|| {
                    sampler
                        .pool(
                            &index,
                            features.as_ref(),
                            black_box(queries.as_ref()),
                            out.as_mut(),
                            None,
                            par,
                        )
                        .expect("shapes agree")
                })
            },
        );
    }

    let mut group = c.benchmark_group("brute force");
    group.sample_size(10);
    group.bench_function("knn pool brute force 5000q x 20000p k4 c256", |b| {
        b.iter(|| {
            pool_reference(
                &sampler,
                points.as_ref(),
                features.as_ref(),
                black_box(queries.as_ref()),
                out.as_mut(),
                None,
            )
            .expect("shapes agree")
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
