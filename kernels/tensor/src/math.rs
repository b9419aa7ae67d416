//! The one shim for transcendental functions.
//!
//! Every kernel calls these instead of `f32::exp` & co., so the crate builds without `std`
//! (through `libm`) and uses the platform's faster implementations when `std` is on.
//! `erf` has no `std` counterpart and always comes from `libm`.

/// `e^x`.
#[inline]
pub fn exp(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.exp()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::expf(x)
    }
}

/// Natural logarithm.
#[inline]
pub fn ln(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.ln()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::logf(x)
    }
}

/// Square root.
#[inline]
pub fn sqrt(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrtf(x)
    }
}

/// Square root in f64 (used by the pseudo-inverse and other small solvers).
#[inline]
pub fn sqrt_f64(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrt(x)
    }
}

/// `x^y`.
#[inline]
pub fn powf(x: f32, y: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.powf(y)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::powf(x, y)
    }
}

/// Sine and cosine of the same angle, `(sin x, cos x)`.
#[inline]
pub fn sin_cos(x: f32) -> (f32, f32) {
    #[cfg(feature = "std")]
    {
        x.sin_cos()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sincosf(x)
    }
}

/// Largest integer not greater than `x`.
#[inline]
pub fn floor(x: f32) -> f32 {
    #[cfg(feature = "std")]
    {
        x.floor()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::floorf(x)
    }
}

/// The error function (exact GELU needs it; `std` has none).
#[inline]
pub fn erf(x: f32) -> f32 {
    libm::erff(x)
}

/// `e^x` for every element, in a branch-free loop the compiler vectorises (a Cephes-style
/// degree-6 polynomial after range reduction by `ln 2`; within 2 ulp of `expf`). With `std`
/// on an AVX2+FMA CPU the loop runs 8 lanes wide with fused multiply-adds (dispatched at run
/// time through pulp); elsewhere it is compiled for the baseline target.
///
/// Results below the smallest normal f32 are flushed to exactly 0 (`x < −87.33`), so no
/// subnormal number — which costs a micro-code assist per operation on x86 — ever leaves
/// it; `x > 88.72` saturates to about `f32::MAX`. NaN input gives an unspecified finite
/// value: callers validate their inputs.
pub fn exp_inplace(values: &mut [f32]) {
    vectorized(values, exp_slice::<true>, exp_slice::<false>);
}

/// One online-softmax step over a row, in one pass: `v ← e^(v − max)` for every element
/// (`max` at least every value), with differences below `flush_below` giving exactly 0, and
/// returns the sum of the new values (added in 16 lanes, then pairwise). `flush_below` is
/// taken within `[−87, 0]` (see [`exp_shifted`]). Vectorised as [`exp_inplace`].
pub fn exp_shifted_sum(values: &mut [f32], max: f32, flush_below: f32) -> f32 {
    vectorized(
        (values, max, flush_below),
        |(v, m, f)| exp_shifted_sum_in::<true>(v, m, f),
        |(v, m, f)| exp_shifted_sum_in::<false>(v, m, f),
    )
}

/// Lanes of the sums of [`exp_shifted_sum`]: one AVX-512 register of f32.
const SUM_LANES: usize = 16;

/// [`exp_shifted_sum`] for a loop that [`vectorize`] already runs (pass it the loop's `FMA`).
#[inline(always)]
pub fn exp_shifted_sum_in<const FMA: bool>(values: &mut [f32], max: f32, flush_below: f32) -> f32 {
    let flush_below = flush_below.clamp(-87.0, 0.0);
    let mut lanes = [0.0f32; SUM_LANES];
    let (body, tail) = values.as_chunks_mut::<SUM_LANES>();
    for chunk in body.iter_mut() {
        for (v, s) in chunk.iter_mut().zip(&mut lanes) {
            *v = exp_shifted::<FMA>(*v, max, flush_below);
            *s += *v;
        }
    }
    let mut tail_sum = 0.0f32;
    for v in tail.iter_mut() {
        *v = exp_shifted::<FMA>(*v, max, flush_below);
        tail_sum += *v;
    }
    let mut width = SUM_LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            lanes[l] += lanes[l + width];
        }
    }
    lanes[0] + tail_sum
}

#[inline(always)]
fn exp_slice<const FMA: bool>(values: &mut [f32]) {
    for v in values {
        *v = exp_fast::<FMA>(*v);
    }
}

/// Runs `fused(args)` compiled for AVX-512 (with FMA) or else for AVX2 + FMA (pulp's `V3`)
/// when the CPU has them (detected at run time: the crate is built for baseline x86-64 and
/// must never need `target-cpu=native`), else `plain(args)`, compiled for the baseline target. Callers pass
/// the same kernel twice, with [`mul_add`]'s `FMA` flag set for `fused` where it uses it, so
/// the two agree to rounding.
///
/// The kernels are plain scalar loops over slices: inside `fused` the compiler vectorises
/// them 8 f32 lanes wide. `pulp`'s safe dispatch keeps the crate free of `unsafe`.
#[inline(always)]
pub(crate) fn vectorized<A, R>(
    args: A,
    fused: impl FnOnce(A) -> R,
    plain: impl FnOnce(A) -> R,
) -> R {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    let (args, fused) = match crate::simd::try_avx512(args, fused) {
        Ok(done) => return done,
        Err(back) => back,
    };
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if let Some(simd) = pulp::x86::V3::try_new() {
        return simd.vectorize(move || fused(args));
    }
    #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
    drop(fused);
    plain(args)
}

/// A loop for [`vectorize`] to compile for the widest SIMD the CPU has.
///
/// Implement [`run`](Self::run) with `#[inline(always)]`, and keep the functions it calls
/// `#[inline(always)]` or `#[inline]`: its body must be inlined into the dispatched
/// function to be compiled with that function's target features. (A closure would not do:
/// the compiler may keep a large closure out of line, compiled for the baseline target.)
pub trait SimdLoop {
    /// What the loop returns.
    type Output;
    /// The loop itself. `FMA` says whether it is compiled with fused multiply-add (AVX-512
    /// or AVX2 + FMA): pass it on to [`exp_shifted`] and the like.
    fn run<const FMA: bool>(self) -> Self::Output;
}

/// Runs `lp` compiled for AVX-512, else AVX2 + FMA, else the baseline, whichever the CPU
/// has (detected at run time), for element-wise work in other crates: the compiler
/// vectorises plain slice loops inside it (reductions only where they are written lane by
/// lane, since it may not reorder floating-point sums).
#[inline(always)]
pub fn vectorize<L: SimdLoop>(lp: L) -> L::Output {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    {
        crate::simd::run_loop(lp)
    }
    #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
    {
        lp.run::<false>()
    }
}

/// `e^(v − max)` for `v ≤ max`, or exactly 0 where `v − max < flush_below`: one lane of an
/// online-softmax loop run by [`vectorize`] (pass it the loop's `FMA`). Equal, bit for bit,
/// to [`exp_inplace`] of `v − max` wherever it does not flush (same polynomial, same
/// roundings). `flush_below` must lie in `[−87, 0]`: the exponential then needs neither its
/// range clamps nor its overflow step, which makes it a third cheaper than
/// [`exp_inplace`]'s.
#[inline(always)]
pub fn exp_shifted<const FMA: bool>(v: f32, max: f32, flush_below: f32) -> f32 {
    debug_assert!((-87.0..=0.0).contains(&flush_below));
    let d = v - max;
    if d < flush_below {
        0.0
    } else {
        exp_nonpositive::<FMA>(d)
    }
}

/// [`exp_fast`] for `x ∈ [−87, 0]`, where its clamps and its overflow step do nothing.
#[inline(always)]
fn exp_nonpositive<const FMA: bool>(x: f32) -> f32 {
    let t = x * EXP_LOG2E + EXP_ROUND;
    let n = t - EXP_ROUND;
    let r = (x - n * EXP_LN2_HI) - n * EXP_LN2_LO;
    let e = exp_polynomial::<FMA>(r);
    // n ∈ [−126, 0]: 2^n is a normal number, built from its exponent bits.
    let n = t.to_bits() as i32 - EXP_ROUND.to_bits() as i32;
    e * f32::from_bits(((n + 127) as u32) << 23)
}

const EXP_LOG2E: f32 = core::f32::consts::LOG2_E;
const EXP_LN2_HI: f32 = 0.693_359_4;
const EXP_LN2_LO: f32 = -2.121_944_4e-4;
/// Adding 1.5·2²³ rounds to the nearest integer without a libm call (|x·log2 e| < 2²²).
const EXP_ROUND: f32 = 12_582_912.0;

/// `e^r` for the reduced argument `|r| ≤ ln2 / 2`.
#[inline(always)]
fn exp_polynomial<const FMA: bool>(r: f32) -> f32 {
    let mut p = 1.987_569_1e-4f32;
    p = mul_add::<FMA>(p, r, 1.398_199_9e-3);
    p = mul_add::<FMA>(p, r, 8.333_452e-3);
    p = mul_add::<FMA>(p, r, 4.166_579_6e-2);
    p = mul_add::<FMA>(p, r, 1.666_666_5e-1);
    p = mul_add::<FMA>(p, r, 0.5);
    mul_add::<FMA>(p * r, r, r) + 1.0
}

/// `a·b + c`, fused into one instruction (one rounding) when `FMA`: only kernels run by
/// [`vectorized`]'s `fused` branch set it, since elsewhere `mul_add` is a slow library call.
#[inline(always)]
pub(crate) fn mul_add<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(feature = "std")]
    if FMA {
        return a.mul_add(b, c);
    }
    a * b + c
}

/// One lane of [`exp_inplace`]; the GELU kernel reuses it for `e^(−z²)`.
#[inline(always)]
pub(crate) fn exp_fast<const FMA: bool>(x: f32) -> f32 {
    const MIN_X: f32 = -87.336_55;
    const MAX_X: f32 = 88.722_83;
    let c = x.clamp(MIN_X, MAX_X);
    let t = c * EXP_LOG2E + EXP_ROUND;
    let n = t - EXP_ROUND;
    let r = (c - n * EXP_LN2_HI) - n * EXP_LN2_LO;
    let e = exp_polynomial::<FMA>(r);
    // 2^n by building the exponent bits; n ∈ [−126, 128] after the clamp. The integer n
    // sits in the low mantissa bits of `t` (it is ROUND + n exactly): reading it there
    // instead of `n as i32` (which saturates, one lane at a time) keeps the loop vectorised.
    let n = t.to_bits() as i32 - EXP_ROUND.to_bits() as i32;
    let scale = f32::from_bits(((n.min(127) + 127) as u32) << 23);
    let y = e * scale * if n > 127 { 2.0 } else { 1.0 };
    if x < MIN_X { 0.0 } else { y }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_exponential_is_the_full_one_on_its_range() {
        // Every difference from 0 down past the flush point, in both instantiations: equal,
        // bit for bit, to the clamped exponential, and exactly 0 below the flush point.
        let max = 3.5f32;
        let values: alloc::vec::Vec<f32> = (0..=7000).map(|i| max - i as f32 / 100.0).collect();
        for (v, d) in values.iter().map(|&v| (v, v - max)) {
            let (plain, fused) = (
                exp_shifted::<false>(v, max, -64.0),
                exp_shifted::<true>(v, max, -64.0),
            );
            if d < -64.0 {
                assert_eq!((plain.to_bits(), fused.to_bits()), (0, 0), "{d}");
            } else {
                assert_eq!(plain.to_bits(), exp_fast::<false>(d).to_bits(), "{d}");
                assert_eq!(fused.to_bits(), exp_fast::<true>(d).to_bits(), "{d}");
            }
        }
        // The row sum: the same weights, summed in 16 lanes then pairwise.
        let mut row = values.clone();
        let sum = exp_shifted_sum(&mut row, max, -64.0);
        let expected: f32 = row.iter().sum();
        assert!(
            (sum - expected).abs() <= 1e-5 * expected,
            "{sum} {expected}"
        );
        assert!(
            row.iter()
                .zip(&values)
                .all(|(w, v)| *w == 0.0 || v - max >= -64.0)
        );
    }

    #[test]
    fn exp_inplace_agrees_with_expf() {
        let mut xs: alloc::vec::Vec<f32> = (-8800..=8800).map(|i| i as f32 / 100.0).collect();
        xs.extend([-87.3, -87.4, -100.0, -1e30, 0.0, 1e-8, -1e-8, 88.7]);
        // The dispatched path, and both instantiations explicitly (so the one this CPU does
        // not pick is tested too).
        let mut ys = xs.clone();
        exp_inplace(&mut ys);
        let mut plain = xs.clone();
        exp_slice::<false>(&mut plain);
        let mut fused = xs.clone();
        exp_slice::<true>(&mut fused);
        let lanes = ys.iter().chain(&plain).chain(&fused);
        for (x, y) in xs.iter().cycle().zip(lanes) {
            let e = libm::expf(*x);
            if *x < -87.336_55 {
                assert_eq!(*y, 0.0, "exp({x})");
            } else {
                let ulp = (e.to_bits() as i64 - y.to_bits() as i64).abs();
                assert!(
                    ulp <= 2 || (y - e).abs() <= f32::MIN_POSITIVE,
                    "exp({x}) = {y}, expf = {e} ({ulp} ulp)"
                );
            }
        }
    }
}
