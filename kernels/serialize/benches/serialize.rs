//! Serialization of a realistic voxelised cloud of 100 000 points.
//!
//! The cloud: points sampled on 16 random spheres (radius 0.2–0.9 m) inside a 2 m box,
//! voxelised with a 2 cm grid (coordinates in `[0, 100)`, depth 7) and deduplicated, as the
//! grid sampling of the data pipeline would; the first 100 000 distinct voxels in sampling
//! order are kept, so the points arrive unsorted.
#![allow(
    missing_docs,
    reason = "criterion's macros generate undocumented items"
)]

use core::hint::black_box;
use std::collections::HashSet;

use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_serialize::{CURVES, serialize};

const POINTS: usize = 100_000;

/// A small deterministic generator (no extra dependency): uniform in `[0, 1)`.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn voxelised_spheres() -> Vec<[i32; 3]> {
    let mut rng = Lcg(0x5eed);
    let spheres: Vec<([f64; 3], f64)> = (0..16)
        .map(|_| {
            let r = 0.2 + 0.7 * rng.next();
            let centre = [0.0; 3].map(|_: f64| r + (2.0 - 2.0 * r) * rng.next());
            (centre, r)
        })
        .collect();
    let mut seen = HashSet::new();
    let mut grid = Vec::with_capacity(POINTS);
    while grid.len() < POINTS {
        let (centre, r) = spheres[(rng.next() * spheres.len() as f64) as usize];
        // A uniform direction by rejection from the cube.
        let d = [0.0; 3].map(|_: f64| 2.0 * rng.next() - 1.0);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        if !(0.1..=1.0).contains(&n) {
            continue;
        }
        let voxel = [0, 1, 2].map(|a| ((centre[a] + r * d[a] / n) / 0.02) as i32);
        if seen.insert(voxel) {
            grid.push(voxel);
        }
    }
    grid
}

fn bench(c: &mut Criterion) {
    let grid = voxelised_spheres();
    let offsets = [POINTS];
    c.bench_function("serialize/100k/4 curves", |b| {
        b.iter(|| serialize(black_box(&grid), &offsets, &CURVES).expect("valid cloud"));
    });
    let s = serialize(&grid, &offsets, &CURVES).expect("valid cloud");
    c.bench_function("pool/100k/4 curves", |b| b.iter(|| black_box(&s).pool()));
}

criterion_group!(benches, bench);
criterion_main!(benches);
