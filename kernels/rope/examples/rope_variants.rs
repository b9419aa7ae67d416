//! Each of UniCorrn's three RoPEs applied to the same queries and keys, with the properties
//! that make a rotary embedding one, checked numerically:
//!
//! * a rotation keeps every head's norm;
//! * `⟨R(p) q, R(p') k⟩` depends only on `p − p'`: shifting all positions changes nothing;
//! * `apply_inverse` undoes `apply`.
//!
//! Run with `cargo run -p unicorrn-rope --example rope_variants`.

use unicorrn_rope::{Rope3d, RopeContinuous2d, RopeTable, RopeVit2d};
use unicorrn_tensor::{Mat, Par, TensorError};

const TOKENS: usize = 4;
const HEADS: usize = 2;
const HEAD_DIM: usize = 16;

fn main() -> Result<(), TensorError> {
    // Your tensors: q and k, TOKENS × HEADS·HEAD_DIM, heads side by side.
    let q = filled(1.0);
    let k = filled(2.0);

    // CroCo ViT: integer (row, col) patch indices, base 100, halves rotated "rotate-half".
    let vit = RopeVit2d::new(HEAD_DIM)?;
    let patches = [[0u32, 0], [0, 1], [1, 0], [3, 2]];
    let shifted = patches.map(|[r, c]| [r + 5, c + 7]);
    report(
        "RopeVit2d: integer (row, col), base 100, half-split pairs",
        &vit.table(&patches, Par::Seq)?,
        &vit.table(&shifted, Par::Seq)?,
        &q,
        &k,
    )?;

    // Fusion and decoder, image side: float (x, y), base 10000, interleaved pairs.
    let cont = RopeContinuous2d::new(HEAD_DIM)?;
    let xy = [[0.0f32, 0.0], [0.1, 0.2], [-0.5, 0.3], [0.9, -0.9]];
    let shifted = xy.map(|[x, y]| [x + 0.25, y - 0.5]);
    report(
        "RopeContinuous2d: float (x, y), base 10000, interleaved pairs",
        &cont.table(&xy, Par::Seq)?,
        &cont.table(&shifted, Par::Seq)?,
        &q,
        &k,
    )?;

    // PTv3, fusion and decoder, point side: float (x, y, z) blocks truncated to the head.
    let r3 = Rope3d::new(HEAD_DIM)?;
    let xyz = [
        [0.0f32, 0.0, 0.0],
        [0.5, 0.1, -0.2],
        [1.0, 1.0, 1.0],
        [-0.3, 0.7, 0.2],
    ];
    let shifted = xyz.map(|[x, y, z]| [x + 0.1, y + 0.2, z - 0.3]);
    report(
        "Rope3d: float (x, y, z), base 10000, interleaved pairs in x | y | z blocks",
        &r3.table(&xyz, Par::Seq)?,
        &r3.table(&shifted, Par::Seq)?,
        &q,
        &k,
    )?;
    println!(
        "Rope3d({HEAD_DIM}) turns dims {:?} by x, y and z (z keeps 2 of its 3 frequencies)",
        r3.axis_dims()
    );
    Ok(())
}

/// A deterministic TOKENS × HEADS·HEAD_DIM matrix.
fn filled(seed: f32) -> Mat {
    let data = (0..TOKENS * HEADS * HEAD_DIM)
        .map(|i| ((i as f32 * 0.37 + seed).sin() * 10.0).round() / 10.0)
        .collect();
    Mat::from_vec(data, TOKENS, HEADS * HEAD_DIM).expect("the shape matches the data")
}

/// Rotates copies of `q` and `k` by `table` and by `shifted` and prints the three checks.
fn report(
    name: &str,
    table: &RopeTable,
    shifted: &RopeTable,
    q: &Mat,
    k: &Mat,
) -> Result<(), TensorError> {
    let rotate = |x: &Mat, t: &RopeTable| -> Result<Mat, TensorError> {
        let mut x = x.clone();
        t.apply(x.as_mut(), HEADS, Par::Seq)?;
        Ok(x)
    };
    let (qr, kr) = (rotate(q, table)?, rotate(k, table)?);
    let (qs, ks) = (rotate(q, shifted)?, rotate(k, shifted)?);

    let mut norm_change = 0.0f32;
    let mut shift_change = 0.0f32;
    for m in 0..TOKENS {
        for h in 0..HEADS {
            let head = |x: &Mat, t: usize| x.row(t)[h * HEAD_DIM..(h + 1) * HEAD_DIM].to_vec();
            norm_change = norm_change.max(
                (dot(&head(q, m), &head(q, m)).sqrt() - dot(&head(&qr, m), &head(&qr, m)).sqrt())
                    .abs(),
            );
            for n in 0..TOKENS {
                let a = dot(&head(&qr, m), &head(&kr, n));
                let b = dot(&head(&qs, m), &head(&ks, n));
                shift_change = shift_change.max((a - b).abs());
            }
        }
    }
    let mut back = qr.clone();
    table.apply_inverse(back.as_mut(), HEADS, Par::Seq)?;
    let round_trip = back
        .data()
        .iter()
        .zip(q.data())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    // Not the identity: the score of token 0's query with token 3's key (head 0) moves.
    let score = |q: &Mat, k: &Mat| dot(&q.row(0)[..HEAD_DIM], &k.row(3)[..HEAD_DIM]);
    println!("{name}");
    println!(
        "  q0·k3 = {:+.4} unrotated, {:+.4} rotated, {:+.4} rotated at the shifted positions",
        score(q, k),
        score(&qr, &kr),
        score(&qs, &ks)
    );
    println!(
        "  max |change of a head's norm| = {norm_change:.1e}, max |change of q·k under the shift| = {shift_change:.1e}, max |inverse(apply(q)) − q| = {round_trip:.1e}"
    );
    Ok(())
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
