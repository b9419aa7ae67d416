//! RoPE tables and rotations at the model's sizes: the decoder's 12288 keys with one head of
//! 256 (continuous 2D and 3D), and the ViT's 768 tokens with 16 heads of 64. Table building
//! and application are timed separately, since one table serves q, k and every head.
#![allow(missing_docs, reason = "criterion generates the bench entry points")]

use core::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use unicorrn_rope::{Rope3d, RopeContinuous2d, RopeVit2d};
use unicorrn_tensor::{Mat, Par};

const DECODER_TOKENS: usize = 96 * 128;
const DECODER_DIM: usize = 256;

/// Cell centres of the 96 × 128 decoder map, normalised to (0, 1) (`coord_map4`).
fn coord_map() -> Vec<[f32; 2]> {
    (0..DECODER_TOKENS)
        .map(|i| {
            let (row, col) = (i / 128, i % 128);
            [(col as f32 + 0.5) / 128.0, (row as f32 + 0.5) / 96.0]
        })
        .collect()
}

fn decoder(c: &mut Criterion) {
    let mut x = Mat::pseudo_random(DECODER_TOKENS, DECODER_DIM, 1);

    let rope2 = RopeContinuous2d::new(DECODER_DIM).expect("head dim");
    let pos2 = coord_map();
    let mut group = c.benchmark_group("continuous2d_12288x256");
    group.sample_size(20);
    for (name, par) in [("seq", Par::Seq), ("2_threads", Par::threads(2))] {
        group.bench_function(format!("table_{name}"), |b| {
            b.iter(|| rope2.table(black_box(&pos2), par).expect("table"))
        });
    }
    let table2 = rope2.table(&pos2, Par::Seq).expect("table");
    for (name, par) in [("seq", Par::Seq), ("2_threads", Par::threads(2))] {
        group.bench_function(format!("apply_{name}"), |b| {
            b.iter(|| table2.apply(x.as_mut(), 1, par).expect("apply"))
        });
    }
    group.finish();

    let rope3 = Rope3d::new(DECODER_DIM).expect("head dim");
    let pos3: Vec<[f32; 3]> = Mat::pseudo_random(DECODER_TOKENS, 3, 2)
        .data()
        .chunks_exact(3)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let mut group = c.benchmark_group("rope3d_12288x256");
    group.sample_size(20);
    for (name, par) in [("seq", Par::Seq), ("2_threads", Par::threads(2))] {
        group.bench_function(format!("table_{name}"), |b| {
            b.iter(|| rope3.table(black_box(&pos3), par).expect("table"))
        });
    }
    let table3 = rope3.table(&pos3, Par::Seq).expect("table");
    group.bench_function("apply_seq", |b| {
        b.iter(|| table3.apply(x.as_mut(), 1, Par::Seq).expect("apply"))
    });
    group.finish();
}

fn vit(c: &mut Criterion) {
    const HEADS: usize = 16;
    const DIM: usize = 64;
    let positions: Vec<[u32; 2]> = (0..24u32 * 32).map(|i| [i / 32, i % 32]).collect();
    let rope = RopeVit2d::new(DIM).expect("head dim");
    let mut x = Mat::pseudo_random(positions.len(), HEADS * DIM, 3);
    let mut group = c.benchmark_group("vit2d_768x16x64");
    group.bench_function("table_seq", |b| {
        b.iter(|| rope.table(black_box(&positions), Par::Seq).expect("table"))
    });
    let table = rope.table(&positions, Par::Seq).expect("table");
    for (name, par) in [("seq", Par::Seq), ("2_threads", Par::threads(2))] {
        group.bench_function(format!("apply_{name}"), |b| {
            b.iter(|| table.apply(x.as_mut(), HEADS, par).expect("apply"))
        });
    }
    group.finish();
}

criterion_group!(benches, decoder, vit);
criterion_main!(benches);
