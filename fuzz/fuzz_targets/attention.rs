//! Attention with arbitrary shapes and values, in f32 or with bf16 products (portable, or
//! the best backend here): never a panic; on success every output is finite, and the
//! streaming kernel agrees with its reference twin.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use unicorrn_attention::{
    AttentionScratch, Bf16Backend, GaussianParams, SdpaParams, gaussian_attention, gaussian_attention_reference,
    sdpa,
};
use unicorrn_tensor::{Mat, MatRef, Par};

#[derive(Arbitrary, Debug)]
struct Input {
    queries: u8,
    keys: u8,
    heads: u8,
    width: u8,
    value_width: u8,
    gaussian: bool,
    factor: f32,
    query_block: u8,
    key_block: u8,
    threads: u8,
    /// 0: f32; 1: bf16 products on the portable backend; 2: on the best backend here.
    precision: u8,
    values: Vec<f32>,
}

fn fill(values: &[f32], offset: &mut usize, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let v = values.get(*offset % values.len().max(1)).copied().unwrap_or(0.5);
            *offset += 1;
            v
        })
        .collect()
}

fuzz_target!(|input: Input| {
    let (nq, nk) = (usize::from(input.queries % 24), usize::from(input.keys % 24));
    let (w, vw) = (usize::from(input.width % 12), usize::from(input.value_width % 12));
    let mut offset = 0;
    let q = fill(&input.values, &mut offset, nq * w);
    let k = fill(&input.values, &mut offset, nk * w);
    let v = fill(&input.values, &mut offset, nk * vw);
    let (Ok(qm), Ok(km), Ok(vm)) = (MatRef::new(&q, nq, w), MatRef::new(&k, nk, w), MatRef::new(&v, nk, vw)) else {
        return;
    };
    let Ok(mut scratch) =
        AttentionScratch::with_block_sizes(usize::from(input.query_block % 9), usize::from(input.key_block % 9))
    else {
        return;
    };
    let par = Par::threads(usize::from(input.threads % 3));
    let heads = usize::from(input.heads % 4);
    let bf16 = match input.precision % 3 {
        0 => None,
        1 => Some(Bf16Backend::Portable),
        _ => Some(Bf16Backend::detect()),
    };
    let mut out = Mat::zeros(nq, vw);
    let finite_input = q.iter().chain(&k).chain(&v).all(|x| x.is_finite());
    let result = if input.gaussian {
        let params = GaussianParams::new(heads, input.factor).with_bf16(bf16);
        let r = gaussian_attention(qm, km, &[vm], &mut [out.as_mut()], params, &mut scratch, par);
        if r.is_ok() {
            let mut twin = Mat::zeros(nq, vw);
            gaussian_attention_reference(qm, km, &[vm], &mut [twin.as_mut()], params.with_bf16(None))
                .expect("the reference accepts what the streaming kernel accepted");
            let scale = v.iter().fold(1.0f32, |m, x| m.max(x.abs()));
            for (a, b) in out.data().iter().zip(twin.data()) {
                // Both are convex combinations of the same values; they may differ by rounding
                // (and more where logits cancel), never by more than the values' range.
                assert!((a - b).abs() <= 2.0 * scale, "streaming {a} vs reference {b}");
            }
        }
        r
    } else {
        let params = SdpaParams::new(heads, input.factor).with_bf16(bf16);
        sdpa(qm, km, vm, out.as_mut(), params, &mut scratch, par)
    };
    if result.is_ok() {
        assert!(finite_input);
        assert!(out.data().iter().all(|x| x.is_finite()), "non-finite output for accepted input");
    }
});
