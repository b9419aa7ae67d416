//! Gaussian kNN pooling of point features at query positions, as UniCorrn's decoder samples
//! 3-D descriptors: for each query, the `k` nearest points weighted by `exp(−d² / (2σ²))`.
//!
//! Run with `cargo run -p unicorrn-knn --example pooling`.

use unicorrn_knn::{GaussianKnn, KnnError, KnnIndex, pool_reference};
use unicorrn_tensor::{Mat, Par};

fn main() -> Result<(), KnnError> {
    // Your cloud: the 27 points of a 3 × 3 × 3 grid with spacing 1.
    let mut points = Vec::new();
    for x in 0..3 {
        for y in 0..3 {
            for z in 0..3 {
                points.extend([x as f32, y as f32, z as f32]);
            }
        }
    }
    let points = Mat::from_vec(points, 27, 3)?;
    // Its features: two channels, the point's x and a constant 1.
    let features: Vec<f32> = points.data().chunks(3).flat_map(|p| [p[0], 1.0]).collect();
    let features = Mat::from_vec(features, 27, 2)?;

    // Queries: on a grid point, between two grid points along x, and far outside the cloud.
    let queries = Mat::from_vec(vec![1.0, 1.0, 1.0, 0.5, 0.0, 0.0, 40.0, 0.0, 0.0], 3, 3)?;

    let index = KnnIndex::new(points.as_ref())?; // a k-d tree under `std`, built once
    let sampler = GaussianKnn::new(4, 0.5)?; // k = 4, σ = 0.5
    let k = sampler.neighbours(index.num_points());

    let mut pooled = Mat::zeros(3, 2);
    let mut indices = vec![0u32; 3 * k];
    sampler.pool(
        &index,
        features.as_ref(),
        queries.as_ref(),
        pooled.as_mut(),
        Some(&mut indices),
        Par::Seq,
    )?;

    for (q, name) in ["on (1, 1, 1)", "at (0.5, 0, 0)", "at (40, 0, 0)"]
        .iter()
        .enumerate()
    {
        let neighbours = &indices[q * k..(q + 1) * k];
        // The same by hand: w_i = exp(−d_i² / (2σ²)), ŵ_i = w_i / (Σ w + 1e-8), Σ ŵ_i x_i.
        let query = queries.row(q);
        let weights: Vec<f64> = neighbours
            .iter()
            .map(|&i| {
                let p = points.row(i as usize);
                let d2: f64 = (0..3).map(|a| f64::from(query[a] - p[a]).powi(2)).sum();
                (-d2 / (2.0 * 0.5 * 0.5)).exp()
            })
            .collect();
        let norm = weights.iter().sum::<f64>() + 1e-8;
        let hand: f64 = neighbours
            .iter()
            .zip(&weights)
            .map(|(&i, w)| w / norm * f64::from(points.row(i as usize)[0]))
            .sum();
        println!(
            "query {name:>14}: neighbours {neighbours:?}, pooled [x, Σŵ] = [{:.4}, {:.4}], x by hand {hand:.4}",
            pooled.row(q)[0],
            pooled.row(q)[1],
        );
    }
    println!(
        "  (far from every point the weights underflow and the +1e-8 keeps the result at 0, not NaN)"
    );

    // The brute-force twin gives the same indices and the same bits.
    let mut reference = Mat::zeros(3, 2);
    pool_reference(
        &sampler,
        points.as_ref(),
        features.as_ref(),
        queries.as_ref(),
        reference.as_mut(),
        None,
    )?;
    println!(
        "k-d tree and brute force agree bit for bit: {}",
        reference == pooled
    );

    // Plain kNN: indices and distances, nearest first, ties by the lower index.
    let (mut nearest, mut distances) = (vec![0u32; 2], vec![0.0f32; 2]);
    index.nearest(
        queries.as_ref().row_block(1, 1)?,
        2,
        sampler.distance(),
        &mut nearest,
        &mut distances,
        Par::Seq,
    )?;
    println!("2 nearest of (0.5, 0, 0): points {nearest:?} at distances {distances:?}");
    Ok(())
}
