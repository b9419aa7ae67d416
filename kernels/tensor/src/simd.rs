//! Plain loops compiled for AVX-512 when the CPU has it, picked at run time.
//!
//! The crate is built for baseline x86-64 (never `target-cpu=native`); [`math::vectorized`]
//! (crate::math) hands its loops here first, and pulp's AVX2 dispatch second.
#![allow(
    unsafe_code,
    reason = "calling a target-feature function after checking the CPU"
)]

/// Whether the CPU runs [`run_avx512`]'s features (AVX-512 F/VL/DQ/BW with AVX2 and FMA).
pub(crate) fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static HAS: OnceLock<bool> = OnceLock::new();
        *HAS.get_or_init(|| {
            std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512vl")
                && std::is_x86_feature_detected!("avx512dq")
                && std::is_x86_feature_detected!("avx512bw")
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `f(args)` compiled with AVX-512 (its body is inlined here, so the compiler vectorises its
/// loops 16 lanes wide), or `None` when the CPU lacks it.
#[inline(always)]
pub(crate) fn try_avx512<A, R>(
    args: A,
    f: impl FnOnce(A) -> R,
) -> Result<R, (A, impl FnOnce(A) -> R)> {
    #[cfg(target_arch = "x86_64")]
    if has_avx512() {
        // SAFETY: the CPU has every feature `run_avx512` enables (checked just above).
        return Ok(unsafe { run_avx512(args, f) });
    }
    Err((args, f))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
unsafe fn run_avx512<A, R>(args: A, f: impl FnOnce(A) -> R) -> R {
    f(args)
}

/// `lp.run()` compiled with AVX-512, else AVX2 + FMA, else for the baseline: its body is
/// `#[inline(always)]` (see [`SimdLoop`](crate::math::SimdLoop)), so it takes on the
/// features of the function it is inlined into.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(crate) fn run_loop<L: crate::math::SimdLoop>(lp: L) -> L::Output {
    if has_avx512() {
        // SAFETY: the CPU has every feature `run_loop_avx512` enables (checked just above).
        return unsafe { run_loop_avx512(lp) };
    }
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (checked just above).
        return unsafe { run_loop_avx2(lp) };
    }
    lp.run::<false>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx512bw,avx2,fma")]
unsafe fn run_loop_avx512<L: crate::math::SimdLoop>(lp: L) -> L::Output {
    lp.run::<true>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_loop_avx2<L: crate::math::SimdLoop>(lp: L) -> L::Output {
    lp.run::<true>()
}
