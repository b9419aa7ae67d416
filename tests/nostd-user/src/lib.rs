//! A `no_std` user of the UniCorrn kernels: one small point-cloud front end built from every
//! reusable crate, without the standard library.
//!
//! [`describe_cloud`] serializes a cloud (z-order and Hilbert), pools features at queries
//! with Gaussian kNN, runs Gaussian attention from the queries to the points, rotates the
//! queries with the 3D RoPE, encodes and decodes positions, normalises the features with
//! LayerNorm, registers the cloud against a moved copy with rigid RANSAC, and lays out and
//! validates a service request for it. `cargo test` runs it.
#![no_std]
#![forbid(unsafe_code)]

extern crate alloc;

use alloc::vec::Vec;

use unicorrn_abspe::BijectivePosEncoding;
use unicorrn_attention::{AttentionScratch, GaussianParams, gaussian_attention};
use unicorrn_bf16_gemm::{Backend, F32View, F32ViewMut, PackedBf16, linear_bf16};
use unicorrn_geometry::{RansacOptions, rigid_ransac};
use unicorrn_knn::{GaussianKnn, KnnIndex};
use unicorrn_protocol::{Limits, QueryShape, SideShape, layout_request, validate_request};
use unicorrn_rope::Rope3d;
use unicorrn_serialize::{Curve, serialize};
use unicorrn_tensor::{Mat, MatRef, Par, layer_norm};

/// What [`describe_cloud`] found.
#[derive(Debug)]
pub struct Summary {
    /// The cloud's points in Hilbert order.
    pub hilbert_order: Vec<usize>,
    /// The points in z-order.
    pub z_order: Vec<usize>,
    /// Per query: the kNN-pooled feature, then the attention-pooled one (one channel each).
    pub pooled: Vec<[f32; 2]>,
    /// Largest `|decode(encode(x)) − x|` over the queries.
    pub round_trip_error: f32,
    /// Largest relative change of the attended positions through a bf16 identity Linear
    /// (≤ 2⁻⁹, the bf16 rounding).
    pub bf16_error: f32,
    /// Mean of the LayerNorm-ed attention outputs (≈ 0).
    pub normalized_mean: f32,
    /// Inliers of the rigid registration against the moved copy.
    pub inliers: usize,
    /// The translation it found.
    pub translation: [f64; 3],
    /// Response rows of the laid-out pcd2pcd request.
    pub request_rows: usize,
}

/// Why [`describe_cloud`] failed: the first crate that refused, with its message.
#[derive(Debug)]
pub struct Error(pub &'static str);

fn fail<E>(what: &'static str) -> impl FnOnce(E) -> Error {
    move |_| Error(what)
}

/// Runs every kernel once on `points` (voxel size 1: the grid is the integer part) with one
/// feature per point, at `queries`.
///
/// # Errors
/// The name of the first crate that refused its input.
pub fn describe_cloud(
    points: &[[f32; 3]],
    features: &[f32],
    queries: &[[f32; 3]],
) -> Result<Summary, Error> {
    let n = points.len();
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    let cloud = MatRef::new(&flat, n, 3).map_err(fail("tensor: points"))?;
    let feats = MatRef::new(features, n, 1).map_err(fail("tensor: features"))?;
    let qflat: Vec<f32> = queries.iter().flatten().copied().collect();
    let q = MatRef::new(&qflat, queries.len(), 3).map_err(fail("tensor: queries"))?;

    // unicorrn-serialize: z-order and Hilbert order of the voxel grid.
    let grid: Vec<[i32; 3]> = points.iter().map(|p| p.map(|v| v as i32)).collect();
    let s = serialize(&grid, &[n], &[Curve::Z, Curve::Hilbert]).map_err(fail("serialize"))?;
    let pooling = s.pool();
    debug_assert!(pooling.clusters() <= n);

    // unicorrn-knn: Gaussian kNN pooling of the features at the queries (brute force here).
    let index = KnnIndex::new(cloud).map_err(fail("knn: index"))?;
    let mut knn = Mat::zeros(queries.len(), 1);
    GaussianKnn::new(2, 0.5)
        .and_then(|g| g.pool(&index, feats, q, knn.as_mut(), None, Par::Seq))
        .map_err(fail("knn: pool"))?;

    // unicorrn-rope: rotate the queries and the points (as keys) by their own positions.
    let rope = Rope3d::new(2).map_err(fail("rope: new"))?;
    let mut q_rot = Mat::from_vec(qflat[..queries.len() * 2].to_vec(), queries.len(), 2)
        .map_err(fail("tensor: q"))?;
    let mut k_rot = Mat::from_vec(flat[..n * 2].to_vec(), n, 2).map_err(fail("tensor: k"))?;
    let q_table = rope.table(queries, Par::Seq).map_err(fail("rope: table"))?;
    let k_table = rope.table(points, Par::Seq).map_err(fail("rope: table"))?;
    q_table
        .apply(q_rot.as_mut(), 1, Par::Seq)
        .map_err(fail("rope: apply"))?;
    k_table
        .apply(k_rot.as_mut(), 1, Par::Seq)
        .map_err(fail("rope: apply"))?;

    // unicorrn-attention: Gaussian attention from the queries to the points, two streams.
    let mut attended = Mat::zeros(queries.len(), 1);
    let mut where_ = Mat::zeros(queries.len(), 3);
    gaussian_attention(
        q,
        cloud,
        &[feats, cloud],
        &mut [attended.as_mut(), where_.as_mut()],
        GaussianParams::for_head_dim(1, 3),
        &mut AttentionScratch::new(),
        Par::Seq,
    )
    .map_err(fail("attention"))?;

    // unicorrn-abspe: encode the attended positions into 6-D codes and decode them back.
    let w = [
        1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 1.0,
    ];
    let pe = MatRef::new(&w, 6, 3)
        .map_err(fail("tensor: weight"))
        .and_then(|w| BijectivePosEncoding::new(w, &[0.5; 6]).map_err(fail("abspe: new")))?;
    let mut codes = Mat::zeros(queries.len(), 6);
    let mut back = Mat::zeros(queries.len(), 3);
    pe.encode(where_.as_ref(), codes.as_mut())
        .map_err(fail("abspe: encode"))?;
    pe.decode(codes.as_ref(), back.as_mut())
        .map_err(fail("abspe: decode"))?;
    let round_trip_error = back
        .data()
        .iter()
        .zip(where_.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);

    // unicorrn-tensor: LayerNorm over the three attended coordinates.
    let mut normalized = Mat::zeros(queries.len(), 3);
    layer_norm(
        where_.as_ref(),
        &[1.0; 3],
        &[0.0; 3],
        1e-5,
        normalized.as_mut(),
    )
    .map_err(fail("tensor: layer_norm"))?;
    let normalized_mean = normalized.data().iter().sum::<f32>() / normalized.data().len() as f32;

    // unicorrn-bf16-gemm: the same coordinates through a bf16 Linear (the identity, so the
    // output is the input rounded to bf16), on the portable backend (the only one without std).
    let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let packed = PackedBf16::from_f32(&identity, 3, 3).map_err(fail("bf16-gemm: pack"))?;
    let mut through_bf16 = alloc::vec![0.0f32; queries.len() * 3];
    linear_bf16(
        F32View::new(where_.data(), queries.len(), 3).map_err(fail("bf16-gemm: x"))?,
        &packed,
        None,
        F32ViewMut::new(&mut through_bf16, queries.len(), 3).map_err(fail("bf16-gemm: out"))?,
        false,
        Backend::Portable,
    )
    .map_err(fail("bf16-gemm: linear"))?;
    let bf16_error = through_bf16
        .iter()
        .zip(where_.data())
        .map(|(a, b)| (a - b).abs() / b.abs().max(1e-30))
        .fold(0.0f32, f32::max);

    // unicorrn-geometry: register the cloud against a copy moved by (1, 2, 3).
    let moved: Vec<[f32; 3]> = points
        .iter()
        .map(|p| [p[0] + 1.0, p[1] + 2.0, p[2] + 3.0])
        .collect();
    let rigid =
        rigid_ransac(points, &moved, &RansacOptions::new(0.01)).map_err(fail("geometry"))?;

    // unicorrn-protocol: lay out a pcd2pcd request for the cloud and validate it.
    let count = u32::try_from(n).map_err(fail("protocol: count"))?;
    let layout = layout_request(
        1,
        SideShape::Cloud { points: count },
        SideShape::Cloud { points: count },
        QueryShape::Grid { step: 1 },
    )
    .map_err(fail("protocol: layout"))?;
    // An 8-byte aligned payload, as iceoryx2 hands out (all zeros: the points are not read).
    let words = alloc::vec![0u64; layout.payload_len.div_ceil(8)];
    let payload = &bytemuck::cast_slice::<u64, u8>(&words)[..layout.payload_len];
    let request = validate_request(&layout.header, payload, &Limits::default())
        .map_err(fail("protocol: validate"))?;

    Ok(Summary {
        z_order: s.rows()[0].order().to_vec(),
        hilbert_order: s.rows()[1].order().to_vec(),
        pooled: (0..queries.len())
            .map(|i| [knn.row(i)[0], attended.row(i)[0]])
            .collect(),
        round_trip_error,
        bf16_error,
        normalized_mean,
        inliers: rigid.inliers.len(),
        translation: rigid.model.translation.to_array(),
        request_rows: request.row_count,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kernel_runs_without_std() {
        let points = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 0.0],
            [2.0, 1.0, 1.0],
        ];
        let features = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let queries = [[0.1, 0.0, 0.0], [1.9, 1.0, 1.0]];
        let s = describe_cloud(&points, &features, &queries).expect("valid input");
        let mut sorted = s.hilbert_order.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, [0, 1, 2, 3, 4, 5]);
        assert_eq!(s.z_order.len(), 6);
        assert!(
            s.pooled[0][0] < s.pooled[1][0],
            "the second query sits on point 5"
        );
        assert!(s.round_trip_error < 1e-4, "{}", s.round_trip_error);
        assert!(
            s.bf16_error > 0.0 && s.bf16_error <= 1.0 / 512.0,
            "{}",
            s.bf16_error
        );
        assert!(s.normalized_mean.abs() < 1e-4);
        assert_eq!(s.inliers, 6);
        for (t, want) in s.translation.iter().zip([1.0, 2.0, 3.0]) {
            assert!((t - want).abs() < 1e-5);
        }
        assert_eq!(s.request_rows, 6);
    }
}
