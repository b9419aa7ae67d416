//! Gaussian attention as the UniCorrn decoder runs it: one softmax `softmax(−‖q − k‖² / D)`
//! per query, shared by three value streams of different widths (appearance, position
//! code, raw coordinates), streaming and reference side by side.
//!
//! Run with `cargo run -p unicorrn-attention --example gaussian_three_streams`.

use unicorrn_attention::{
    AttentionError, AttentionScratch, GaussianParams, gaussian_attention,
    gaussian_attention_reference,
};
use unicorrn_tensor::{Mat, Par};

/// Head dimension (the decoder's is 256).
const DIM: usize = 8;

fn main() -> Result<(), AttentionError> {
    // Four keys on a line at x = 0, 1, 2, 3; each key's feature vector encodes its x.
    let key_x = [0.0f32, 1.0, 2.0, 3.0];
    let feature = |x: f32| -> Vec<f32> { (0..DIM).map(|d| x * (d as f32 + 1.0) / 4.0).collect() };
    let k = Mat::from_vec(key_x.iter().flat_map(|&x| feature(x)).collect(), 4, DIM)?;

    // Three value streams of widths 8, 8 and 4: appearance, a position code, and the raw
    // coordinates [x, y, z, 1] (the constant 1 shows that the weights sum to one).
    let appearance = Mat::from_vec((0..4 * DIM).map(|i| (i % 7) as f32).collect(), 4, DIM)?;
    let position = Mat::from_vec((0..4 * DIM).map(|i| (i / DIM) as f32).collect(), 4, DIM)?;
    let coords = Mat::from_vec(
        key_x.iter().flat_map(|&x| [x, 2.0 * x, -x, 1.0]).collect(),
        4,
        4,
    )?;

    // Two queries: one exactly on key 1, one half-way between keys 2 and 3.
    let q = Mat::from_vec([feature(1.0), feature(2.5)].concat(), 2, DIM)?;

    let params = GaussianParams::for_head_dim(1, DIM); // one head, D = DIM (not √DIM)
    let values = [appearance.as_ref(), position.as_ref(), coords.as_ref()];
    let mut outputs = [Mat::zeros(2, DIM), Mat::zeros(2, DIM), Mat::zeros(2, 4)];
    let mut reference = outputs.clone();

    let mut scratch = AttentionScratch::new(); // reuse it across calls
    // The calls write through one mutable view per output stream.
    gaussian_attention(
        q.as_ref(),
        k.as_ref(),
        &values,
        &mut outputs.each_mut().map(Mat::as_mut),
        params,
        &mut scratch,
        Par::Seq,
    )?;
    gaussian_attention_reference(
        q.as_ref(),
        k.as_ref(),
        &values,
        &mut reference.each_mut().map(Mat::as_mut),
        params,
    )?;

    for (i, (name, qx)) in [("on key 1", 1.0f32), ("between keys 2 and 3", 2.5)]
        .into_iter()
        .enumerate()
    {
        // The same weights by hand: w_j ∝ exp(−‖q − k_j‖² / D), in f64.
        let logits: Vec<f64> = (0..4)
            .map(|j| {
                let d2: f64 = q
                    .row(i)
                    .iter()
                    .zip(k.row(j))
                    .map(|(a, b)| f64::from(a - b).powi(2))
                    .sum();
                -d2 / DIM as f64
            })
            .collect();
        let total: f64 = logits.iter().map(|l| l.exp()).sum();
        let hand_x: f64 = logits
            .iter()
            .zip(key_x)
            .map(|(l, x)| l.exp() / total * f64::from(x))
            .sum();
        let c = outputs[2].row(i);
        println!(
            "query {i} at x = {qx} ({name}): pooled [x, y, z, 1] = [{:.4}, {:.4}, {:.4}, {:.4}], by hand x = {hand_x:.4}",
            c[0], c[1], c[2], c[3]
        );
    }
    println!(
        "  (one softmax for all three streams: y = 2x, z = −x, and the last column is Σ w = 1)"
    );
    for (s, name) in ["appearance", "position", "coordinates"].iter().enumerate() {
        let diff = outputs[s]
            .data()
            .iter()
            .zip(reference[s].data())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        println!(
            "stream {s} ({name}, width {:>2}): max |streaming − reference| = {diff:.1e}",
            outputs[s].cols()
        );
    }
    Ok(())
}
