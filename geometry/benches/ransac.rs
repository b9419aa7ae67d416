//! Each RANSAC at 5000 correspondences, half of them outliers, with light Gaussian noise.
//! The default options (confidence 0.999) stop adaptively; `rigid (official 50k)` runs the
//! 3DMatch protocol's fixed 50 000 iterations.

use core::hint::black_box;
use criterion::{Criterion, criterion_group, criterion_main};
use glam::{DMat3, DQuat, DVec2, DVec3};
use unicorrn_geometry::metrics::THREEDMATCH;
use unicorrn_geometry::{
    Intrinsics, RansacOptions, RigidTransform, SplitMix64, essential_ransac, fundamental_ransac,
    homography_ransac, pnp_ransac, rigid_ransac,
};

const N: usize = 5000;
const K: Intrinsics = Intrinsics {
    fx: 520.0,
    fy: 500.0,
    cx: 320.0,
    cy: 240.0,
};

fn gauss(rng: &mut SplitMix64) -> f64 {
    let (u1, u2) = (1.0 - rng.next_f64(), rng.next_f64());
    (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
}

fn pixel(rng: &mut SplitMix64) -> DVec2 {
    DVec2::new(rng.next_f64() * 640.0, rng.next_f64() * 480.0)
}

fn pose(rng: &mut SplitMix64, max_angle: f64) -> RigidTransform {
    let axis = DVec3::new(gauss(rng), gauss(rng), gauss(rng)).normalize();
    let rotation = DMat3::from_quat(DQuat::from_axis_angle(
        axis,
        max_angle * (rng.next_f64() - 0.5),
    ));
    RigidTransform::new(
        rotation,
        DVec3::new(gauss(rng), gauss(rng), gauss(rng)).normalize(),
    )
}

fn rigid_data(rng: &mut SplitMix64) -> (Vec<DVec3>, Vec<DVec3>) {
    let truth = pose(rng, 6.0);
    let cube = |rng: &mut SplitMix64| {
        DVec3::new(rng.next_f64(), rng.next_f64(), rng.next_f64()) * 2.0 - 1.0
    };
    (0..N)
        .map(|i| {
            let p = cube(rng);
            let q = if i % 2 == 0 {
                truth.apply(p) + DVec3::splat(0.01 * gauss(rng))
            } else {
                cube(rng)
            };
            (p, q)
        })
        .unzip()
}

fn pnp_data(rng: &mut SplitMix64) -> (Vec<DVec2>, Vec<DVec3>) {
    let truth = pose(rng, 6.0);
    (0..N)
        .map(|i| {
            let px = pixel(rng);
            let world = truth
                .inverse()
                .apply(K.normalize(px).extend(1.0) * (2.0 + 6.0 * rng.next_f64()));
            let observed = if i % 2 == 0 {
                px + DVec2::new(gauss(rng), gauss(rng))
            } else {
                pixel(rng)
            };
            (observed, world)
        })
        .unzip()
}

/// Two views of a random (or, with `plane`, planar) scene.
fn two_view_data(rng: &mut SplitMix64, plane: bool) -> (Vec<DVec2>, Vec<DVec2>) {
    let truth = pose(rng, 0.6);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    while a.len() < N {
        let px = pixel(rng);
        let ray = K.normalize(px).extend(1.0);
        let depth = if plane {
            6.0 / (ray.z + 0.1 * ray.x)
        } else {
            2.0 + 6.0 * rng.next_f64()
        };
        let Some(px2) = K.project(truth.apply(ray * depth)) else {
            continue;
        };
        let px2 = if a.len() % 2 == 0 {
            px2 + DVec2::new(gauss(rng), gauss(rng)) * 0.5
        } else {
            pixel(rng)
        };
        a.push(px);
        b.push(px2);
    }
    (a, b)
}

fn bench(c: &mut Criterion) {
    let mut rng = SplitMix64::new(2026);
    let (src, tgt) = rigid_data(&mut rng);
    c.bench_function("rigid_ransac 5000 (50% outliers)", |b| {
        b.iter(|| {
            rigid_ransac(black_box(&src), black_box(&tgt), &RansacOptions::new(0.05))
                .expect("rigid")
        })
    });
    let mut slow = c.benchmark_group("official protocol");
    slow.sample_size(10);
    slow.bench_function("rigid_ransac 5000 (official 50k iterations)", |b| {
        b.iter(|| {
            rigid_ransac(black_box(&src), black_box(&tgt), &THREEDMATCH.ransac).expect("rigid")
        })
    });
    slow.finish();

    let (px, world) = pnp_data(&mut rng);
    c.bench_function("pnp_ransac 5000 (50% outliers)", |b| {
        b.iter(|| {
            pnp_ransac(
                black_box(&px),
                black_box(&world),
                &K,
                &RansacOptions::new(4.0),
            )
            .expect("pnp")
        })
    });

    let (p1, p2) = two_view_data(&mut rng, false);
    c.bench_function("essential_ransac 5000 (50% outliers)", |b| {
        b.iter(|| {
            essential_ransac(
                black_box(&p1),
                black_box(&p2),
                &K,
                &K,
                &RansacOptions::new(1.5),
            )
            .expect("E")
        })
    });
    let mut eight = c.benchmark_group("eight-point");
    eight.sample_size(10);
    eight.bench_function("fundamental_ransac 5000 (50% outliers)", |b| {
        b.iter(|| {
            fundamental_ransac(black_box(&p1), black_box(&p2), &RansacOptions::new(1.5)).expect("F")
        })
    });
    eight.finish();

    let (h1, h2) = two_view_data(&mut rng, true);
    c.bench_function("homography_ransac 5000 (50% outliers)", |b| {
        b.iter(|| {
            homography_ransac(black_box(&h1), black_box(&h2), &RansacOptions::new(2.0)).expect("H")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
