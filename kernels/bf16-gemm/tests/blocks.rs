//! Blocks of a product from packed rows ([`product_bf16`]) against the full product of the
//! same block ([`linear_bf16`] over the weight cut to it), bit for bit on each backend this
//! CPU supports; and the strided packers against [`PackedBf16::from_f32`].

use proptest::prelude::*;
use unicorrn_bf16_gemm::{
    Backend, Bf16Error, F32View, F32ViewMut, PackedBf16, PackedRows, bf16, linear_bf16,
    product_bf16, round_to_bf16,
};

fn supported() -> Vec<Backend> {
    Backend::ALL
        .into_iter()
        .filter(|b| b.is_supported())
        .collect()
}

/// `rows × cols` values in `[-1, 1)` from a seed (xorshift), reproducible.
fn values(len: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.max(1);
    (0..len)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 8) as f32 / (1u32 << 23) as f32 - 1.0
        })
        .collect()
}

/// The block `W[cols, depth]` as its own row-major matrix.
fn cut(
    w: &[f32],
    k: usize,
    cols: &core::ops::Range<usize>,
    depth: &core::ops::Range<usize>,
) -> Vec<f32> {
    cols.clone()
        .flat_map(|o| w[o * k + depth.start..o * k + depth.end].to_vec())
        .collect()
}

/// A block of an `n × k` weight: `cols` and `depth` start on multiples of 32, and `depth`
/// ends on one or at `k`.
fn block() -> impl Strategy<
    Value = (
        usize,
        usize,
        usize,
        core::ops::Range<usize>,
        core::ops::Range<usize>,
    ),
> {
    (1usize..=80, 1usize..=6, 1usize..=6)
        .prop_flat_map(|(rows, n_blocks, k_blocks)| {
            (
                Just(rows),
                (n_blocks * 32 - 31)..=(n_blocks * 32),
                (k_blocks * 32 - 31)..=(k_blocks * 32),
            )
        })
        .prop_flat_map(|(rows, n, k)| {
            let cols = (0..n.div_ceil(32)).prop_flat_map(move |c0| {
                let start = c0 * 32;
                ((start + 1)..=n).prop_map(move |end| start..end)
            });
            let depth = (0..k.div_ceil(32)).prop_flat_map(move |d0| {
                let start = d0 * 32;
                let ends: Vec<usize> = ((start + 32)..k).step_by(32).chain([k]).collect();
                prop::sample::select(ends).prop_map(move |end| start..end)
            });
            (Just(rows), Just(n), Just(k), cols, depth)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// The block product equals the product by the cut weight, bit for bit, with and
    /// without bias and accumulation, on every backend here.
    #[test]
    fn a_block_equals_the_product_by_the_cut_weight(
        (rows, n, k, cols, depth) in block(),
        seed in 1u32..1000,
        accumulate in any::<bool>(),
        with_bias in any::<bool>(),
    ) {
        let w = values(n * k, seed);
        let x = values(rows * depth.len(), seed + 1);
        let bias = with_bias.then(|| values(cols.len(), seed + 2));
        let start = values(rows * cols.len(), seed + 3);
        let packed = PackedBf16::from_f32(&w, n, k).unwrap();
        let cut_w = PackedBf16::from_f32(&cut(&w, k, &cols, &depth), cols.len(), depth.len()).unwrap();
        for backend in supported() {
            let xv = F32View::new(&x, rows, depth.len()).unwrap();
            let mut a = PackedRows::new();
            a.pack(xv, backend).unwrap();
            let (mut block_out, mut full_out) = (start.clone(), start.clone());
            product_bf16(
                &a, &packed, cols.clone(), depth.clone(), bias.as_deref(),
                F32ViewMut::new(&mut block_out, rows, cols.len()).unwrap(), accumulate, backend,
            ).unwrap();
            linear_bf16(
                xv, &cut_w, bias.as_deref(),
                F32ViewMut::new(&mut full_out, rows, cols.len()).unwrap(), accumulate, backend,
            ).unwrap();
            let same = block_out.iter().zip(&full_out).all(|(a, b)| a.to_bits() == b.to_bits());
            prop_assert!(same, "{backend}: {rows}x{k}x{n} cols {cols:?} depth {depth:?}");
        }
    }

    /// Packing strided rows, or the columns of a matrix, gives what packing the same
    /// weight from a contiguous row-major copy gives.
    #[test]
    fn strided_packers_match_from_f32(rows in 1usize..70, cols in 1usize..70, gap in 0usize..5, seed in 1u32..1000) {
        let stride = cols + gap;
        let mut data = values((rows - 1) * stride + cols, seed);
        // The rounding's edge cases, bit for bit as the scalar packer does them.
        for (d, x) in data.iter_mut().zip([1e-40, -1e-40, f32::NAN, f32::INFINITY, -0.0, 1.0 + 1.0 / 256.0, f32::MAX]) {
            *d = x;
        }
        let view = F32View::with_row_stride(&data, rows, cols, stride).unwrap();
        let dense: Vec<f32> = (0..rows).flat_map(|r| data[r * stride..r * stride + cols].to_vec()).collect();
        let transposed: Vec<f32> = (0..cols).flat_map(|c| (0..rows).map(|r| dense[r * cols + c]).collect::<Vec<_>>()).collect();
        // The expected packings through the scalar path: bf16 values packed as they are.
        let scalar = |m: &[f32], o, i| {
            let rounded: Vec<bf16> = m.iter().map(|&x| round_to_bf16(x)).collect();
            PackedBf16::from_bf16(&rounded, o, i).unwrap()
        };
        let (want_rows, want_columns) = (scalar(&dense, rows, cols), scalar(&transposed, cols, rows));
        prop_assert_eq!(&PackedBf16::from_rows(view).unwrap(), &want_rows);
        prop_assert_eq!(&PackedBf16::from_f32(&dense, rows, cols).unwrap(), &want_rows);
        prop_assert_eq!(&PackedBf16::from_columns(view).unwrap(), &want_columns);
        // Repacking over a weight of another shape leaves nothing of it behind.
        let mut reused = PackedBf16::from_f32(&values(71 * 33, seed), 71, 33).unwrap();
        reused.repack_columns(view).unwrap();
        prop_assert_eq!(&reused, &want_columns);
        reused.repack_rows(view).unwrap();
        prop_assert_eq!(&reused, &want_rows);
    }
}

/// Blocks deeper than one AVX2 k-slice (256) and taller than one AVX2 row chunk (192),
/// starting inside the weight: the slices count from the block's first k, so the block
/// still equals the product by the cut weight bit for bit.
#[test]
fn deep_blocks_equal_the_product_by_the_cut_weight() {
    let (rows, n, k) = (197, 100, 700);
    let w = values(n * k, 11);
    let packed = PackedBf16::from_f32(&w, n, k).unwrap();
    for (cols, depth) in [(32..100, 64..700), (0..47, 0..544), (64..96, 288..576)] {
        let cut_w =
            PackedBf16::from_f32(&cut(&w, k, &cols, &depth), cols.len(), depth.len()).unwrap();
        let x = values(rows * depth.len(), 12);
        let bias = values(cols.len(), 13);
        let start = values(rows * cols.len(), 14);
        for backend in supported() {
            for accumulate in [false, true] {
                let xv = F32View::new(&x, rows, depth.len()).unwrap();
                let mut a = PackedRows::new();
                a.pack(xv, backend).unwrap();
                let (mut block_out, mut full_out) = (start.clone(), start.clone());
                product_bf16(
                    &a,
                    &packed,
                    cols.clone(),
                    depth.clone(),
                    Some(&bias),
                    F32ViewMut::new(&mut block_out, rows, cols.len()).unwrap(),
                    accumulate,
                    backend,
                )
                .unwrap();
                linear_bf16(
                    xv,
                    &cut_w,
                    Some(&bias),
                    F32ViewMut::new(&mut full_out, rows, cols.len()).unwrap(),
                    accumulate,
                    backend,
                )
                .unwrap();
                assert!(
                    block_out
                        .iter()
                        .zip(&full_out)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{backend}: cols {cols:?} depth {depth:?} accumulate {accumulate}"
                );
            }
        }
    }
}

/// Repacking into a larger, then a smaller, then a larger `x` reuses the buffer without
/// leaking old rows into the results.
#[test]
fn packed_rows_are_reusable() {
    let (n, k) = (40, 64);
    let w = values(n * k, 7);
    let packed = PackedBf16::from_f32(&w, n, k).unwrap();
    for backend in supported() {
        let mut a = PackedRows::new();
        for (rows, seed) in [(50, 1), (3, 2), (37, 3)] {
            let x = values(rows * k, seed);
            let xv = F32View::new(&x, rows, k).unwrap();
            a.pack(xv, backend).unwrap();
            assert_eq!((a.rows(), a.cols()), (rows, k));
            let (mut got, mut want) = (vec![0.0; rows * n], vec![0.0; rows * n]);
            product_bf16(
                &a,
                &packed,
                0..n,
                0..k,
                None,
                F32ViewMut::new(&mut got, rows, n).unwrap(),
                false,
                backend,
            )
            .unwrap();
            linear_bf16(
                xv,
                &packed,
                None,
                F32ViewMut::new(&mut want, rows, n).unwrap(),
                false,
                backend,
            )
            .unwrap();
            assert_eq!(got, want, "{backend} rows {rows}");
        }
    }
}

/// Blocks that do not fit the weight or its alignment are refused by name.
#[test]
fn bad_blocks_are_refused() {
    let (n, k) = (64, 96);
    let packed = PackedBf16::from_f32(&values(n * k, 3), n, k).unwrap();
    let x = values(4 * 32, 4);
    let mut a = PackedRows::new();
    a.pack(F32View::new(&x, 4, 32).unwrap(), Backend::Portable)
        .unwrap();
    let mut out = vec![0.0; 4 * 32];
    let mut run = |cols: core::ops::Range<usize>, depth: core::ops::Range<usize>| {
        let width = cols.len();
        product_bf16(
            &a,
            &packed,
            cols,
            depth,
            None,
            F32ViewMut::new(&mut out[..4 * width], 4, width).unwrap(),
            false,
            Backend::Portable,
        )
    };
    let invalid = |r: Result<(), Bf16Error>, name: &str| {
        assert!(
            matches!(r, Err(Bf16Error::Invalid { param, .. }) if param == name),
            "{name}: {r:?}"
        );
    };
    invalid(run(16..48, 0..32), "cols"); // not on a multiple of 32
    invalid(run(48..80, 0..32), "cols"); // past the weight
    invalid(run(0..32, 16..48), "depth");
    invalid(run(0..32, 96..128), "depth");
    assert!(run(0..32, 32..64).is_ok());
    // `x` has 32 columns: a depth of 64 is a dimension mismatch, named `x`.
    let err = run(0..32, 32..96).unwrap_err();
    assert!(matches!(err, Bf16Error::Dim { tensor: "x", .. }), "{err:?}");
}
