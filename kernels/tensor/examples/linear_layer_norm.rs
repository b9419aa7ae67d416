//! A small MLP block with the kernels of `unicorrn-tensor`: `Linear`, LayerNorm, GELU and a
//! softmax, each checked against the formula written out by hand.
//!
//! Run with `cargo run -p unicorrn-tensor --example linear_layer_norm`.

use unicorrn_tensor::{
    Mat, MatRef, Par, TensorError, gelu, gelu_inplace, layer_norm, linear, softmax_inplace,
};

fn main() -> Result<(), TensorError> {
    // Two tokens of 3 features, a Linear(3 → 4) stored as torch stores it: weight (out, in).
    let x = Mat::from_vec(vec![1.0, 2.0, 3.0, -1.0, 0.5, 0.0], 2, 3)?;
    let weight = [
        0.1, 0.2, 0.3, //
        -0.4, 0.5, -0.6, //
        0.7, -0.8, 0.9, //
        1.0, 1.0, 1.0,
    ];
    let weight = MatRef::new(&weight, 4, 3)?;
    let bias = [0.5, -0.5, 0.0, 1.0];

    // y = x Wᵀ + b.
    let mut y = Mat::zeros(2, 4);
    linear(x.as_ref(), weight, Some(&bias), y.as_mut(), Par::Seq)?;
    let mut worst = 0.0f32;
    for i in 0..2 {
        for (o, b) in bias.iter().enumerate() {
            let dot: f32 = (0..3).map(|k| x.row(i)[k] * weight.row(o)[k]).sum();
            worst = worst.max((y.row(i)[o] - (dot + b)).abs());
        }
    }
    println!("linear:     y = x Wᵀ + b = {:?}", y.data());
    println!("            max |y − hand-computed| = {worst:e} (f32 rounding only)");

    // LayerNorm over the 4 features: biased variance, eps inside the square root, so a
    // normalised row has mean 0 and variance var / (var + eps).
    let (gamma, beta, eps) = ([1.0; 4], [0.0; 4], 1e-5);
    let mut z = Mat::zeros(2, 4);
    layer_norm(y.as_ref(), &gamma, &beta, eps, z.as_mut())?;
    for i in 0..2 {
        let (input, row) = (y.row(i), z.row(i));
        let var_in = variance(input);
        println!(
            "layer_norm: row {i} = {row:?}\n            mean {:+.1e}, variance {:.6} (expected {:.6})",
            mean(row),
            variance(row),
            var_in / (var_in + eps),
        );
    }

    // Exact (erf) GELU: GELU(0) = 0, GELU(x) − GELU(−x) = x.
    let mut g = [-2.0f32, -0.5, 0.0, 0.5, 2.0];
    gelu_inplace(&mut g);
    println!("gelu:       {g:?}");
    println!(
        "            gelu(2) − gelu(−2) = {} (must be 2)",
        gelu(2.0) - gelu(-2.0)
    );

    // Softmax of one row: the largest logit wins, the row sums to one, huge logits are fine.
    let mut logits = [1.0f32, 2.0, 3.0, 1.0e30];
    softmax_inplace(&mut logits);
    println!("softmax:    softmax([1, 2, 3, 1e30]) = {logits:?}");
    let mut small = [1.0f32, 2.0, 3.0];
    softmax_inplace(&mut small);
    println!(
        "            softmax([1, 2, 3]) = {small:?}, sum {}",
        small.iter().sum::<f32>()
    );
    Ok(())
}

fn mean(row: &[f32]) -> f32 {
    row.iter().sum::<f32>() / row.len() as f32
}

/// The biased variance, as LayerNorm uses it.
fn variance(row: &[f32]) -> f32 {
    let m = mean(row);
    row.iter().map(|v| (v - m) * (v - m)).sum::<f32>() / row.len() as f32
}
