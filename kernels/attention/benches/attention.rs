//! Attention at the model's real sizes: the decoder's Gaussian attention (5000 queries ×
//! 12288 keys, D = 256, one head, value streams 256 + 256 + 4) and one ViT-L SDPA layer
//! (768 tokens, 16 heads of 64). Also prints the extra heap memory one call allocates.
#![allow(
    unsafe_code,
    reason = "a counting global allocator must implement the unsafe GlobalAlloc trait"
)]

use core::alloc::{GlobalAlloc, Layout};
use core::hint::black_box;
use core::sync::atomic::{AtomicUsize, Ordering};
use std::alloc::System;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use unicorrn_attention::{
    AttentionScratch, GaussianParams, SdpaParams, gaussian_attention, gaussian_attention_reference,
    sdpa, sdpa_reference,
};
use unicorrn_tensor::{Mat, MatMut, Par};

/// The system allocator, counting live and peak bytes.
struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(bytes: usize) {
    let live = LIVE.fetch_add(bytes, Ordering::Relaxed) + bytes;
    PEAK.fetch_max(live, Ordering::Relaxed);
}

fn shrank(bytes: usize) {
    LIVE.fetch_sub(bytes, Ordering::Relaxed);
}

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so the
// `GlobalAlloc` contract holds exactly as it does for `System`; the counters only observe.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller upholds `alloc`'s contract (non-zero size), passed on as is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            grew(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`, with this `layout`.
        unsafe { System.dealloc(ptr, layout) };
        shrank(layout.size());
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: `ptr` came from `System` with `layout`; the caller guarantees `new_size`.
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            shrank(layout.size());
            grew(new_size);
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak heap bytes `f` allocates beyond what was live when it started.
fn peak_extra_bytes(f: impl FnOnce()) -> usize {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    f();
    PEAK.load(Ordering::Relaxed).saturating_sub(base)
}

fn filled(rows: usize, cols: usize, seed: u32, amplitude: f32) -> Mat {
    let mut m = Mat::pseudo_random(rows, cols, seed);
    m.data_mut().iter_mut().for_each(|v| *v *= amplitude);
    m
}

/// The reference twin does `Nq · Nk · (256 + 516)` multiply-adds, the 256 of each logit as
/// one serial sum (~15 ms per query here), so the full 5000 queries would take over a
/// minute per iteration. It is timed on this fraction of the queries (250 of 5000); its
/// time is linear in the number of queries.
const REFERENCE_QUERY_FRACTION: usize = 20;

fn gaussian(c: &mut Criterion) {
    let (nq, nk, d) = (5000, 12288, 256);
    // Roughly LayerNorm-scaled features after a projection: logits spread over tens.
    let q = filled(nq, d, 1, 2.0);
    let k = filled(nk, d, 2, 2.0);
    let (appearance, position, coords) = (
        filled(nk, 256, 3, 2.0),
        filled(nk, 256, 4, 2.0),
        filled(nk, 4, 5, 1.0),
    );
    let values = [appearance.as_ref(), position.as_ref(), coords.as_ref()];
    let mut outs = [Mat::zeros(nq, 256), Mat::zeros(nq, 256), Mat::zeros(nq, 4)];
    let params = GaussianParams::for_head_dim(1, d);
    let nq_ref = nq / REFERENCE_QUERY_FRACTION;
    let q_ref = q.as_ref().row_block(0, nq_ref).expect("fraction fits");

    let run = |par: Par, scratch: &mut AttentionScratch, outs: &mut [Mat; 3]| {
        let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
        gaussian_attention(
            q.as_ref(),
            k.as_ref(),
            &values,
            &mut views,
            params,
            scratch,
            par,
        )
        .expect("shapes agree");
    };
    let run_reference = |outs: &mut [Mat; 3]| {
        let mut views: Vec<MatMut<'_>> = outs.iter_mut().map(Mat::as_mut).collect();
        gaussian_attention_reference(q_ref, k.as_ref(), &values, &mut views, params)
            .expect("shapes agree");
    };

    for (name, par) in [("seq", Par::Seq), ("2 threads", Par::threads(2))] {
        let mut scratch = AttentionScratch::new();
        let cold = peak_extra_bytes(|| run(par, &mut scratch, &mut outs));
        let warm = peak_extra_bytes(|| run(par, &mut scratch, &mut outs));
        println!(
            "gaussian streaming {name}: peak extra {cold} B on the first call (scratch holds \
             {} B), {warm} B once the scratch has grown",
            scratch.allocated_bytes()
        );
    }
    let mut ref_outs = [
        Mat::zeros(nq_ref, 256),
        Mat::zeros(nq_ref, 256),
        Mat::zeros(nq_ref, 4),
    ];
    let reference = peak_extra_bytes(|| run_reference(&mut ref_outs));
    println!(
        "gaussian reference ({nq_ref} of {nq} queries; its memory does not depend on the \
         number of queries): peak extra {reference} B"
    );

    let mut group = c.benchmark_group("gaussian 5000q x 12288k, D=256, values 256+256+4");
    group.sample_size(10);
    // Elements per second below are FLOP/s of the streaming kernel: logits (D = 256) and
    // the 516 value columns, 2 per multiply-add.
    group.throughput(Throughput::Elements(2 * 5000 * 12288 * (256 + 516)));
    for (name, par) in [
        ("streaming seq", Par::Seq),
        ("streaming 2 threads", Par::threads(2)),
    ] {
        let mut scratch = AttentionScratch::new();
        group.bench_function(name, |b| {
            b.iter(|| run(par, black_box(&mut scratch), &mut outs));
        });
    }
    group.bench_function(
        format!("reference on 1/{REFERENCE_QUERY_FRACTION} of the queries"),
        |b| b.iter(|| run_reference(black_box(&mut ref_outs))),
    );
    group.finish();
}

fn vit_sdpa(c: &mut Criterion) {
    // One ViT-L layer: q, k, v are the thirds of a fused 768 × 3072 qkv projection.
    let (n, heads, dh) = (768, 16, 64);
    let width = heads * dh;
    let qkv = filled(n, 3 * width, 6, 4.0);
    let qkv = qkv.as_ref();
    let (q, k, v) = (
        qkv.columns(0, width).expect("fits"),
        qkv.columns(width, width).expect("fits"),
        qkv.columns(2 * width, width).expect("fits"),
    );
    let params = SdpaParams::for_head_dim(heads, dh);
    let mut out = Mat::zeros(n, width);

    let mut scratch = AttentionScratch::new();
    let cold = peak_extra_bytes(|| {
        sdpa(q, k, v, out.as_mut(), params, &mut scratch, Par::Seq).expect("shapes agree");
    });
    let reference = peak_extra_bytes(|| {
        sdpa_reference(q, k, v, out.as_mut(), params).expect("shapes agree");
    });
    println!(
        "sdpa 768 tokens x 16 heads x 64: peak extra {cold} B (streaming, first call), {reference} B (reference)"
    );

    let mut group = c.benchmark_group("sdpa 768 tokens x 16 heads x 64 (ViT-L layer)");
    group.sample_size(10);
    // Elements per second below are FLOP/s: q·kᵀ and p·v, 2 per multiply-add.
    group.throughput(Throughput::Elements((2 * 2 * n * n * width) as u64));
    let mut blocks_256 = AttentionScratch::with_block_sizes(128, 256).expect("non-zero blocks");
    group.bench_function("streaming seq, 256-key blocks", |b| {
        b.iter(|| {
            sdpa(
                q,
                k,
                v,
                out.as_mut(),
                params,
                black_box(&mut blocks_256),
                Par::Seq,
            )
            .expect("shapes agree");
        });
    });
    for (name, par) in [
        ("streaming seq", Par::Seq),
        ("streaming 2 threads", Par::threads(2)),
    ] {
        group.bench_function(name, |b| {
            b.iter(|| {
                sdpa(q, k, v, out.as_mut(), params, black_box(&mut scratch), par)
                    .expect("shapes agree");
            });
        });
    }
    group.bench_function("reference", |b| {
        b.iter(|| sdpa_reference(q, k, v, black_box(out.as_mut()), params).expect("shapes agree"));
    });
    group.finish();
}

criterion_group!(benches, gaussian, vit_sdpa);
criterion_main!(benches);
