//! A Linear layer in bf16 on every backend this CPU has, against the same layer in f64.
//!
//! `cargo run -p unicorrn-bf16-gemm --example bf16_linear` prints, per backend, the largest
//! error against the exact product of the bf16-rounded inputs (it stays within the bound in
//! the crate docs) and against the unrounded f32 inputs (about 2⁻⁸ relative: bf16's cost).

use unicorrn_bf16_gemm::{
    Backend, Bf16Error, F32View, F32ViewMut, PackedBf16, linear_bf16, round_to_bf16,
};

fn main() -> Result<(), Bf16Error> {
    let (rows, inputs, outputs) = (64, 256, 96);
    let value = |i: usize, seed: usize| (((i * 7919 + seed * 104_729) % 1000) as f32 / 500.0) - 1.0;
    let x: Vec<f32> = (0..rows * inputs).map(|i| value(i, 1)).collect();
    let w: Vec<f32> = (0..outputs * inputs).map(|i| value(i, 2) / 16.0).collect();
    let packed = PackedBf16::from_f32(&w, outputs, inputs)?;
    println!(
        "x {rows}x{inputs}, W {outputs}x{inputs} (out, in); fastest backend here: {}",
        Backend::detect()
    );
    for backend in Backend::ALL {
        if let Err(e) = backend.check() {
            println!("{backend}: not on this CPU ({e})");
            continue;
        }
        let mut y = vec![0.0f32; rows * outputs];
        linear_bf16(
            F32View::new(&x, rows, inputs)?,
            &packed,
            None,
            F32ViewMut::new(&mut y, rows, outputs)?,
            false,
            backend,
        )?;
        let (mut vs_rounded, mut vs_f32, mut scale) = (0.0f64, 0.0f64, 0.0f64);
        for r in 0..rows {
            for o in 0..outputs {
                let (mut exact_rounded, mut exact) = (0.0f64, 0.0f64);
                for k in 0..inputs {
                    let (a, b) = (x[r * inputs + k], w[o * inputs + k]);
                    exact_rounded += f64::from(round_to_bf16(a)) * f64::from(round_to_bf16(b));
                    exact += f64::from(a) * f64::from(b);
                    scale = scale.max(exact.abs());
                }
                let got = f64::from(y[r * outputs + o]);
                vs_rounded = vs_rounded.max((got - exact_rounded).abs());
                vs_f32 = vs_f32.max((got - exact).abs());
            }
        }
        println!(
            "{backend}: max error {vs_rounded:.2e} against the bf16-rounded inputs, \
             {vs_f32:.2e} against f32 (outputs up to {scale:.2})"
        );
    }
    Ok(())
}
