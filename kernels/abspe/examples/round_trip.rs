//! The decoder's bijective position encoding on your own points: encode 3-D coordinates
//! into 8-dimensional codes `p = W x + b`, decode them back with the pseudo-inverse
//! `x = W⁺ (p − b)`, and check the two identities the decoder relies on.
//!
//! Run with `cargo run -p unicorrn-abspe --example round_trip`.

use unicorrn_abspe::{AbsPeError, BijectivePosEncoding, pseudo_inverse};
use unicorrn_tensor::{Mat, MatRef};

fn main() -> Result<(), AbsPeError> {
    // A Linear(3 → 8) as torch stores it: weight (8, 3), bias (8).
    let weight: Vec<f32> = (0..24).map(|i| ((i * 7 % 11) as f32 - 5.0) / 5.0).collect();
    let weight = MatRef::new(&weight, 8, 3)?;
    let bias: Vec<f32> = (0..8).map(|i| i as f32 * 0.1 - 0.4).collect();
    let pe = BijectivePosEncoding::new(weight, &bias)?;
    println!(
        "W is {}×{}, full column rank: {}",
        pe.code_dim(),
        pe.coord_dim(),
        pe.is_bijective()
    );

    // Your points, N × 3.
    let points = [
        [0.0f32, 0.0, 0.0],
        [1.0, 2.0, 3.0],
        [-0.5, 0.25, 4.0],
        [10.0, -3.0, 0.5],
        [0.1, 0.2, 0.3],
    ];
    let x = Mat::from_vec(points.concat(), points.len(), 3)?;

    let mut codes = Mat::zeros(points.len(), 8);
    pe.encode(x.as_ref(), codes.as_mut())?;
    let mut back = Mat::zeros(points.len(), 3);
    pe.decode(codes.as_ref(), back.as_mut())?;
    for (i, p) in points.iter().enumerate() {
        println!(
            "{p:?} → code[..3] = {:.3?} … → {:?}",
            &codes.row(i)[..3],
            back.row(i)
        );
    }
    println!(
        "max |decode(encode(x)) − x| = {:.1e}",
        max_diff(back.data(), x.data())
    );

    // Attention weights sum to one, so pooling codes equals encoding the pooled point:
    // Σ a_i (W x_i + b) = W (Σ a_i x_i) + b.
    let a = [0.1f32, 0.2, 0.3, 0.15, 0.25];
    let pooled_codes: Vec<f32> = (0..8)
        .map(|r| (0..points.len()).map(|i| a[i] * codes.row(i)[r]).sum())
        .collect();
    let pooled_point: Vec<f32> = (0..3)
        .map(|c| (0..points.len()).map(|i| a[i] * points[i][c]).sum())
        .collect();
    let mut encoded = Mat::zeros(1, 8);
    pe.encode(MatRef::new(&pooled_point, 1, 3)?, encoded.as_mut())?;
    println!(
        "max |Σ a·encode(x) − encode(Σ a·x)| = {:.1e}",
        max_diff(&pooled_codes, encoded.data())
    );

    // The pseudo-inverse on its own: W⁺ W = I₃ for a full-column-rank W.
    let pinv = pseudo_inverse(weight)?;
    let mut product = [0.0f32; 9];
    for i in 0..3 {
        for j in 0..3 {
            product[3 * i + j] = (0..8).map(|r| pinv.row(i)[r] * weight.row(r)[j]).sum();
        }
    }
    let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    println!("max |W⁺ W − I| = {:.1e}", max_diff(&product, &identity));
    Ok(())
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}
